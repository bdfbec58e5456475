"""The "real" generator variety (``shapes.generate(..., variety="real")``): every variant of
``repair_jax.data.variety`` appears, each object is clean and one solid, base stays base."""

import functools
import re

import numpy as np
import pytest
import trimesh

from repair_jax import objects
from repair_jax.data import mugs, shapes, variety

SEEDS = range(60)


@functools.cache
def _real(label, seed, extra=0):
    return shapes.generate(label, seed, extra_parts=extra, variety="real")


def _names(label):
    return [_real(label, s).part_names for s in SEEDS]


def _any(names_list, pattern):
    """How many objects have a part name (or a piece of a merged name) matching ``pattern``."""
    rx = re.compile(pattern)
    return sum(any(rx.fullmatch(p) for n in names for p in n.split("+")) for names in names_list)


def test_chair_variants_appear():
    names = _names("chair")
    assert _any(names, r"back_slat_\d+") >= 2 and _any(names, r"back_rail") >= 3
    assert _any(names, r"back_post_\d+") >= 3
    assert _any(names, r"column|base") >= 2  # office chairs
    assert (
        _any(names, r"foot_ring") + sum(not any("back" in n for n in ns) for ns in names) >= 3
    )  # stools (no back part)
    assert _any(names, r".*\+.*") or any("+" in n for ns in names for n in ns)
    assert _any(names, r".*\.\d") >= 1  # splits
    assert _any(names, r"back") >= 20 and _any(names, r"arm_\d+") >= 1
    # Rear posts that run down to the floor: a back_post part reaching z ~ 0.
    floor_posts = 0
    for s in SEEDS:
        obj = _real("chair", s)
        for n, m in zip(obj.part_names, obj.meshes, strict=True):
            if n.startswith("back_post_") and m.bounds[0, 2] < 0.01:
                floor_posts += 1
    assert floor_posts >= 4


def test_table_variants_appear():
    names = _names("table")
    assert _any(names, r"stretcher_\d+") >= 3
    assert _any(names, r"top\.\d+") >= 3  # tops of several boards
    assert _any(names, r"pedestal") >= 1 and _any(names, r"apron_\d+(\.\d)?") >= 3
    assert sum(any("+" in n for n in ns) for ns in names) >= 2  # merges
    assert _any(names, r"(leg|apron|stretcher)_\d+\.\d") >= 2  # splits


def test_mug_variants_appear():
    seeds = range(30)  # mugs are the slowest class (each handle is united with the body)
    objs = [_real("mug", s) for s in seeds]
    names = [o.part_names for o in objs]
    assert _any(names, r"bottom") >= 2
    assert _any(names, r"handle_0\.\d") >= 2
    # Bottomless tubes: an unmerged body of genus 1 (a closed body has genus 0).
    genus = [_genus(o.meshes[0]) for o in objs if o.part_names[0] == "body"]
    assert genus.count(1) >= 2 and genus.count(0) >= 15
    styles = [mugs.real_mug(np.random.default_rng([s, 99]))[1]["style"] for s in range(20)]
    assert set(styles) == {"arc", "bar", *mugs.SHAPED_HANDLES}
    assert all(len(ns) >= 2 for ns in names)  # a repair needs two parts


def _genus(mesh):
    return (2 - mesh.euler_number) // 2


def _assert_clean_and_one_body(obj) -> None:
    """Every part a clean solid, their union one watertight body (the generator check)."""
    for name, mesh in zip(obj.part_names, obj.meshes, strict=True):
        assert objects.mesh_problems(mesh) == [], (obj.name, name)
    union = trimesh.boolean.union(list(obj.meshes), engine="manifold")
    assert union.is_watertight and objects.solid_bodies(union) == 1, obj.name


@pytest.mark.parametrize("label", shapes.CLASSES)
def test_real_objects_are_clean_one_solid_and_normalised(label):
    cases = [(s, 0) for s in range(0, 60, 5)] + [(1, 2), (2, 5), (6, 3)]
    for seed, extra in cases:
        obj = _real(label, seed, extra)
        assert obj.name.endswith("-real") and len(set(obj.part_names)) == obj.num_parts
        _assert_clean_and_one_body(obj)
        if extra == 0:
            bounds = obj.combined().bounds
            assert bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
            assert np.max(bounds[1] - bounds[0]) == pytest.approx(1.0)
            np.testing.assert_allclose((bounds[0, :2] + bounds[1, :2]) / 2, 0.0, atol=1e-9)


def test_real_ood_appends_extra_parts_to_the_real_object():
    for label in shapes.CLASSES:
        for seed in (0, 3, 4):
            base, ood = _real(label, seed), _real(label, seed, 3)
            assert ood.part_names[: base.num_parts] == base.part_names
            assert ood.num_parts == base.num_parts + 3
            prefix = "handle" if label == "mug" else "leg"
            assert all(re.fullmatch(rf"{prefix}_\d+", n) for n in ood.part_names[base.num_parts :])


def test_conventions_back_at_minus_y_handle_along_plus_x():
    for s in SEEDS:
        chair = _real("chair", s)
        parts = dict(zip(chair.part_names, chair.meshes, strict=True))
        back = [m for n, m in parts.items() if n.startswith("back") and "+" not in n]
        if back and "seat" in parts:
            y_back = np.mean([m.centroid[1] for m in back])
            assert y_back < parts["seat"].centroid[1], chair.name
        mug = _real("mug", s)
        if "+" in mug.part_names[0]:
            continue  # the body merged with a handle or its bottom
        handle = [m for n, m in zip(mug.part_names, mug.meshes, strict=True) if "handle_0" in n]
        body = mug.meshes[0]
        assert np.mean([m.centroid[0] for m in handle]) > body.centroid[0], mug.name


def test_about_half_of_real_objects_are_base():
    """The base half draws nothing but its coin from the variant stream: the object equals the
    base object, vertex for vertex."""
    same = 0
    for s in range(20):
        real, base = _real("table", s), shapes.generate("table", s)
        if real.part_names == base.part_names and all(
            np.array_equal(a.vertices, b.vertices)
            for a, b in zip(real.meshes, base.meshes, strict=True)
        ):
            same += 1
    assert 5 <= same <= 15


def test_unknown_variety_is_refused():
    with pytest.raises(ValueError, match=r"unknown variety .fancy.*.base., .real., .real2."):
        shapes.generate("chair", 0, variety="fancy")
    with pytest.raises(ValueError, match="variety"):
        shapes.generate_many("chair", 1, 0, variety="Real")
    with pytest.raises(ValueError, match="variety"):
        shapes.check_generators(("mug",), range(1), variety="")


def test_split_part_pieces_overlap_and_cover_the_part():
    leg = variety.strut((0, 0, 0), (0.01, 0, 0.5), 0.02, 0.02, sides=12)
    a, b = variety.split_part(np.random.default_rng(0), leg)
    for piece in (a, b):
        assert objects.mesh_problems(piece) == []
    inter = trimesh.boolean.intersection([a, b], engine="manifold")
    # The overlap is a slab 2 * 2% of the 0.5 extent thick, across the whole cross-section.
    assert inter.volume == pytest.approx(0.04 * 0.5 / 0.5 * leg.volume, rel=0.05)
    union = trimesh.boolean.union([a, b], engine="manifold")
    assert union.volume == pytest.approx(leg.volume, rel=1e-6)


def _real2_kind(label, seed):
    """The kind ``shapes.generate(label, seed, variety="real2")`` drew (same draws as there)."""
    rng = np.random.default_rng([seed, shapes.CLASSES.index(label), 2])
    if rng.random() < variety.P_BASE:
        return "base"
    return variety.choice(rng, variety.KINDS_BY_VARIETY["real2"][label])


def test_real2_adds_squat_stools_and_floor_plates_and_keeps_the_other_kinds():
    """``"real2"`` draws its kinds from a longer list: the new kinds appear and are what they
    say (a squat stool about as wide as high, with no back; a thin plate on the floor under the
    feet), and an object of an old kind is the ``"real"`` object of its seed whenever the two
    varieties drew the same kind with the same draws (so ``"real"`` itself is untouched)."""
    seen = {"squat_stool": 0, "floor_plate": 0}
    for label, kind in (("chair", "squat_stool"), ("table", "floor_plate")):
        seeds = [s for s in range(400) if _real2_kind(label, s) == kind][:4]
        assert len(seeds) == 4, (label, kind)
        for s in seeds:
            obj = shapes.generate(label, s, variety="real2")
            assert obj.name.endswith("-real2")
            for name, mesh in zip(obj.part_names, obj.meshes, strict=True):
                assert objects.mesh_problems(mesh) == [], (obj.name, name)
            union = trimesh.boolean.union(list(obj.meshes), engine="manifold")
            assert union.is_watertight and objects.solid_bodies(union) == 1, obj.name
            lo, hi = obj.combined().bounds
            names = [p for n in obj.part_names for p in n.split("+")]
            if kind == "squat_stool":
                assert not any("back" in n for n in names), obj.name
                width = max(hi[:2] - lo[:2])
                assert 0.55 <= width / (hi[2] - lo[2]) <= 2.0, obj.name
            else:
                plates = [
                    m
                    for n, m in zip(obj.part_names, obj.meshes, strict=True)
                    if "floor_plate" in n.split("+") and "+" not in n
                ]
                for plate in plates:
                    assert plate.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
                    assert plate.bounds[1, 2] < 0.05 * (hi[2] - lo[2])
                    assert min(plate.extents[:2]) > 0.4 * min(hi[:2] - lo[:2])
            seen[kind] += 1
    assert seen == {"squat_stool": 4, "floor_plate": 4}
    # "real" is untouched: variant objects of "real" as the commit before "real2" made them
    # (parts, vertices, sum of |vertex coordinates|). The sums are of float64 vertices from a
    # few dozen float64 operations (rounding ~1e-16 relative each, so a machine's FMA or libm
    # may move them by ~1e-13): 1e-9 relative is far above that and far below any change of a
    # draw (a changed draw moves a sum by 1e-3 or more).
    for label, seed, num_parts, num_vertices, abs_sum in REAL_VARIANTS_BEFORE_REAL2:
        obj = _real(label, seed)
        assert obj.num_parts == num_parts and sum(len(m.vertices) for m in obj.meshes) == (
            num_vertices
        ), obj.name
        got = float(sum(np.abs(m.vertices).sum() for m in obj.meshes))
        assert got == pytest.approx(abs_sum, rel=1e-9), obj.name


#: (class, seed, parts, vertices, sum |vertices|) of "real" variant objects (the first three
#: non-base seeds per class), recorded at commit 93ddff3, before "real2" existed.
REAL_VARIANTS_BEFORE_REAL2 = (
    ("chair", 0, 11, 98, 94.85025526755221),
    ("chair", 2, 2, 223, 132.9682386098035),
    ("chair", 3, 8, 104, 104.31697941082099),
    ("table", 0, 5, 224, 276.90315126532465),
    ("table", 1, 8, 376, 425.78499507465824),
    ("table", 4, 8, 152, 134.90018478648423),
    ("mug", 1, 2, 1412, 1175.8902326584787),
    ("mug", 3, 2, 498, 441.6098688519417),
    ("mug", 4, 3, 788, 461.95484846273723),
)


def _real3_seeds(kind: str, count: int) -> list[int]:
    """The first ``count`` chair seeds whose ``"real3"`` object is of ``kind``."""
    out = []
    for seed in range(2000):
        rng = np.random.default_rng([seed, shapes.CLASSES.index("chair"), 2])
        if rng.random() >= variety.P_BASE:
            if variety.choice(rng, variety.KINDS_BY_VARIETY["real3"]["chair"]) == kind:
                out.append(seed)
        if len(out) == count:
            return out
    raise AssertionError(kind)


def _whole_parts(obj, prefix: str) -> list:
    """Meshes of ``obj``'s parts named ``prefix...`` that were neither merged nor split."""
    return [
        m
        for n, m in zip(obj.part_names, obj.meshes, strict=True)
        if n.startswith(prefix) and "+" not in n and "." not in n
    ]


def test_real3_seat_rails_join_the_legs_just_under_the_seat():
    """A ``seat_rails`` chair: clean solids, one body, and rails between the legs' upper half
    and the seat (under its top, over half the leg height), where stretchers sit low."""
    for seed in _real3_seeds("seat_rails", 3):
        obj = shapes.generate("chair", seed, variety="real3")
        _assert_clean_and_one_body(obj)
        names = [p for n in obj.part_names for p in n.split("+")]
        assert sum(n.split(".")[0].startswith("rail_") for n in names) >= 2, obj.name
        seats, rails = _whole_parts(obj, "seat"), _whole_parts(obj, "rail_")
        assert seats and rails, obj.name  # the three seeds merged neither
        for rail in rails:
            assert rail.bounds[1, 2] <= seats[0].bounds[1, 2], obj.name
            assert rail.bounds[0, 2] > 0.5 * seats[0].bounds[0, 2], obj.name


def test_real3_club_chair_is_a_shell_with_cushions_inside_on_feet():
    """An upholstered ``club`` chair: the seat cushion between the shell's arms, the back
    cushion on the back (-y) side above it, the base under the cushion, four short feet."""
    for seed in _real3_seeds("club", 3):
        obj = shapes.generate("chair", seed, variety="real3")
        _assert_clean_and_one_body(obj)
        names = {p.split(".")[0] for n in obj.part_names for p in n.split("+")}
        assert {"shell", "seat_cushion", "back_cushion", "base"} <= names, obj.name
        assert sum(n.startswith("leg_") for n in names) == 4, obj.name
        lo, hi = obj.combined().bounds
        seat = _whole_parts(obj, "seat_cushion")
        back = _whole_parts(obj, "back_cushion")
        base = _whole_parts(obj, "base")
        for s in seat:
            assert hi[0] - s.bounds[1, 0] > 0.03 * (hi[0] - lo[0]), obj.name  # inside the arms
            assert s.bounds[0, 0] - lo[0] > 0.03 * (hi[0] - lo[0]), obj.name
            for b in back:
                assert b.centroid[1] < s.centroid[1] and b.centroid[2] > s.centroid[2], obj.name
            for b in base:
                assert b.centroid[2] < s.centroid[2], obj.name
        for leg in _whole_parts(obj, "leg_"):
            assert leg.bounds[0, 2] == pytest.approx(lo[2], abs=1e-6), obj.name
            assert leg.extents[2] < 0.25 * (hi[2] - lo[2]), obj.name
