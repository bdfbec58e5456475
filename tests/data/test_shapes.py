"""Procedural objects: part structure, validity, determinism, variety, OOD variants, errors."""

import functools
import hashlib
import re

import numpy as np
import pytest
import trimesh

from repair_jax import objects
from repair_jax.data import shapes

SEEDS = range(20)


@functools.cache
def _obj(label, seed, extra=0):
    return shapes.generate(label, seed, extra_parts=extra)


def _count(names, prefix):
    return sum(1 for n in names if re.fullmatch(rf"{prefix}_\d+", n))


@pytest.mark.parametrize("label", shapes.CLASSES)
def test_part_names_and_counts(label):
    for seed in SEEDS:
        obj = _obj(label, seed)
        names = obj.part_names
        assert obj.label == label and obj.name == f"{label}-{seed:05d}"
        assert len(set(names)) == len(names) == obj.num_parts == len(obj.meshes)
        if label == "chair":
            assert names.count("seat") == 1 and names.count("back") == 1
            assert 3 <= _count(names, "leg") <= 6
            assert _count(names, "arm") in (0, 2)
            assert _count(names, "stretcher") <= _count(names, "leg")
            known = {"seat", "back"} | {
                n for n in names if re.fullmatch(r"(leg|arm|stretcher)_\d+", n)
            }
        elif label == "table":
            assert names.count("top") == 1
            if "pedestal" in names:
                assert "base" in names and _count(names, "leg") == 0
            else:
                assert 3 <= _count(names, "leg") <= 4
            known = {"top", "pedestal", "base", "shelf"} | {
                n for n in names if re.fullmatch(r"(leg|apron)_\d+", n)
            }
        else:
            assert names == ("body", "handle_0")
            known = set(names)
        assert set(names) <= known


def _assert_clean_solid(obj):
    for name, mesh in zip(obj.part_names, obj.meshes, strict=True):
        assert objects.mesh_problems(mesh) == [], (obj.name, name)
    union = trimesh.boolean.union(list(obj.meshes), engine="manifold")
    assert union.is_watertight and objects.solid_bodies(union) == 1, obj.name


@pytest.mark.parametrize("label", shapes.CLASSES)
def test_parts_watertight_and_union_is_one_solid(label):
    for seed in SEEDS:
        _assert_clean_solid(_obj(label, seed))
    for seed, extra in ((0, 1), (1, 3), (2, 6)):
        _assert_clean_solid(_obj(label, seed, extra))


@pytest.mark.parametrize("label", shapes.CLASSES)
def test_units_z_up_on_floor_centred(label):
    for seed in range(8):
        bounds = _obj(label, seed).combined().bounds
        assert bounds[0, 2] == pytest.approx(0.0, abs=1e-9)
        assert np.max(bounds[1] - bounds[0]) == pytest.approx(1.0)
        np.testing.assert_allclose((bounds[0, :2] + bounds[1, :2]) / 2, 0.0, atol=1e-9)


def test_chair_seat_below_back_and_legs_under_seat():
    for seed in range(10):
        obj = _obj("chair", seed)
        parts = dict(zip(obj.part_names, obj.meshes, strict=True))
        seat = parts["seat"].bounds
        assert parts["back"].bounds[1, 2] > seat[1, 2]  # back rises above the seat
        for name, mesh in parts.items():
            if name.startswith("leg_"):
                assert mesh.bounds[0, 2] < 0.02 and seat[0, 2] < mesh.bounds[1, 2] < seat[1, 2]


def test_deterministic_by_seed():
    for label in shapes.CLASSES:
        a, b = shapes.generate(label, 7), shapes.generate(label, 7)
        assert a.part_names == b.part_names
        for ma, mb in zip(a.meshes, b.meshes, strict=True):
            np.testing.assert_array_equal(ma.vertices, mb.vertices)
            np.testing.assert_array_equal(ma.faces, mb.faces)
        c = shapes.generate(label, 8)
        assert a.combined().area != pytest.approx(c.combined().area)


def _solidity(mesh):
    return mesh.volume / mesh.bounding_box.volume


def test_variety_over_seeds():
    chairs = [_obj("chair", s) for s in range(30)]
    seat_tops = {
        round(float(dict(zip(c.part_names, c.meshes, strict=True))["seat"].bounds[1, 2]), 2)
        for c in chairs
    }
    assert len(seat_tops) >= 10
    assert len({_count(c.part_names, "leg") for c in chairs}) >= 3
    backs = [_solidity(dict(zip(c.part_names, c.meshes, strict=True))["back"]) for c in chairs]
    assert max(backs) > 0.85 and min(backs) < 0.6  # solid slabs and open frames/slats
    arms = [_count(c.part_names, "arm") for c in chairs]
    assert 0 in arms and 2 in arms
    assert any(_count(c.part_names, "stretcher") for c in chairs)
    seat_faces = {len(dict(zip(c.part_names, c.meshes, strict=True))["seat"].faces) for c in chairs}
    assert len(seat_faces) >= 3  # box, rounded and round seats

    tables = [_obj("table", s) for s in range(30)]
    assert any("pedestal" in t.part_names for t in tables)
    assert any(_count(t.part_names, "leg") == 4 for t in tables)
    assert any(_count(t.part_names, "leg") == 3 for t in tables)
    assert any("shelf" in t.part_names for t in tables)
    assert any(_count(t.part_names, "apron") for t in tables)
    aspects = [np.ptp(t.combined().bounds[:, 2]) for t in tables]
    assert max(aspects) / min(aspects) > 2.0  # low wide tables and tall narrow ones

    mugs = [_obj("mug", s) for s in range(20)]
    body_aspect = [
        np.ptp(m.meshes[0].bounds[:, 2]) / np.ptp(m.meshes[0].bounds[:, 0]) for m in mugs
    ]
    assert max(body_aspect) / min(body_aspect) > 1.5
    handle_solidity = [_solidity(m.meshes[1]) for m in mugs]
    assert max(handle_solidity) / min(handle_solidity) > 1.5


@pytest.mark.parametrize("label", shapes.CLASSES)
@pytest.mark.parametrize("extra", [1, 4])
def test_ood_adds_exactly_extra_parts_and_keeps_base(label, extra):
    seed = 3
    base, ood = _obj(label, seed), _obj(label, seed, extra)
    assert ood.label == label and ood.num_parts == base.num_parts + extra
    assert ood.part_names[: base.num_parts] == base.part_names
    for ma, mb in zip(base.meshes, ood.meshes, strict=False):
        np.testing.assert_allclose(ma.vertices, mb.vertices)
    prefix = "handle" if label == "mug" else "leg"
    assert _count(ood.part_names, prefix) == _count(base.part_names, prefix) + extra
    new = ood.meshes[base.num_parts :]
    anchor = ood.meshes[
        ood.part_names.index({"chair": "seat", "table": "top", "mug": "body"}[label])
    ]
    same_kind = [
        m for n, m in zip(ood.part_names, ood.meshes, strict=True) if n.startswith(prefix + "_")
    ]
    for mesh in new:
        # Touches the seat/top/body ...
        assert trimesh.boolean.intersection([mesh, anchor], engine="manifold").volume > 0
        # ... and collides with no other leg/handle.
        for other in same_kind:
            if other is not mesh:
                inter = trimesh.boolean.intersection([mesh, other], engine="manifold")
                assert inter.is_empty or inter.volume < 1e-12


def test_generate_many():
    objs = shapes.generate_many("table", 4, seed=5)
    assert [o.name for o in objs] == [f"table-{shapes.object_seed(5, i):05d}" for i in range(4)]
    again = shapes.generate_many("table", 4, seed=5)
    assert [o.combined().area for o in objs] == [o.combined().area for o in again]
    ood = shapes.generate_many("mug", 6, seed=1, ood=True)
    extras = [o.num_parts - 2 for o in ood]
    assert extras == [shapes.ood_extra_parts(1, i) for i in range(6)]
    assert all(1 <= e <= 6 for e in extras) and len(set(extras)) > 1
    assert all(o.label == "mug" for o in ood)


def test_bad_generator_arguments():
    with pytest.raises(ValueError, match="unknown class 'sofa'"):
        shapes.generate("sofa", 0)
    with pytest.raises(ValueError, match="seed"):
        shapes.generate("chair", -1)
    with pytest.raises(ValueError, match="extra_parts"):
        shapes.generate("chair", 0, extra_parts=-2)
    with pytest.raises(ValueError, match="count"):
        shapes.generate_many("chair", -1, seed=0)


# The generators' RNG streams, recorded before chairs/tables/mugs were split out of shapes.py.
# A reordered draw changes the part structure or moves the parts by ~1e-2; the tolerance 1e-9 is
# far above the ~1e-15 that libm / SIMD differences between CPUs can make in these coordinates.
_RECORDED_PARTS = {
    "chair": [
        "seat:1 leg:5 back:1",
        "seat:1 leg:4 back:1 arm:2",
        "seat:1 leg:4 back:1 stretcher:4",
        "seat:1 leg:4 back:1 arm:2 stretcher:4",
        "seat:1 leg:4 back:1 stretcher:4",
        "seat:1 leg:3 back:1 stretcher:2",
        "seat:1 leg:4 back:1",
        "seat:1 leg:5 back:1",
    ],
    "table": [
        "top:1 pedestal:1 base:1",
        "top:1 leg:4",
        "top:1 pedestal:1 base:1",
        "top:1 leg:4 apron:4 shelf:1",
        "top:1 pedestal:1 base:1",
        "top:1 pedestal:1 base:1",
        "top:1 leg:3 apron:3 shelf:1",
        "top:1 leg:3 apron:3 shelf:1",
    ],
}
# Bounds of part 0 (seat / top / body) of seed 0, and of the last part of seed 0 with 2 extras.
_RECORDED_BOUNDS = {
    "chair": (
        [
            [-0.180328061507, -0.113998784324, 0.567658228123],
            [0.180328061507, 0.164960197845, 0.638716928358],
        ],
        [[0.02267395462, -0.044240396422, 0.0], [0.086358413741, 0.019444062699, 0.603187578241]],
    ),
    "table": (
        [[-0.5, -0.490215608932, 0.537681000938], [0.5, 0.490215608932, 0.557570794484]],
        [[0.191627386203, 0.378340452063, 0.0], [0.223209651926, 0.409922717786, 0.547625897711]],
    ),
    "mug": (
        [[-0.5, -0.338196859823, 0.0], [0.176393719645, 0.338196859823, 0.570356412443]],
        [
            [0.020277721671, 0.112753929975, 0.143296381556],
            [0.288992686711, 0.358013722829, 0.478686956869],
        ],
    ),
}


def _part_summary(names):
    counts = {}
    for name in names:
        kind = re.sub(r"_\d+$", "", name)
        counts[kind] = counts.get(kind, 0) + 1
    return " ".join(f"{k}:{v}" for k, v in counts.items())


@pytest.mark.parametrize("label", ["chair", "table"])
def test_part_structure_matches_the_recorded_stream(label):
    found = [_part_summary(_obj(label, s).part_names) for s in range(8)]
    assert found == _RECORDED_PARTS[label]


@pytest.mark.parametrize("label", shapes.CLASSES)
def test_coordinates_match_the_recorded_stream(label):
    anchor, extra = _RECORDED_BOUNDS[label]
    np.testing.assert_allclose(_obj(label, 0).meshes[0].bounds, anchor, rtol=0, atol=1e-9)
    np.testing.assert_allclose(_obj(label, 0, 2).meshes[-1].bounds, extra, rtol=0, atol=1e-9)


def _base_digest(**kwargs) -> str:
    """sha256 over classes x seeds 0..9 x extra_parts (0, 2) of the part names, the faces and
    the vertices rounded to 1e-6 (``+ 0.0`` maps -0.0 to 0.0): CPU-to-CPU libm differences
    (~1e-15) cannot change it, a changed draw (~1e-2) always does."""
    digest = hashlib.sha256()
    for label in shapes.CLASSES:
        for seed in range(10):
            for extra in (0, 2):
                obj = shapes.generate(label, seed, extra_parts=extra, **kwargs)
                digest.update("|".join(obj.part_names).encode())
                for mesh in obj.meshes:
                    vertices = np.round(np.asarray(mesh.vertices, np.float64), 6) + 0.0
                    digest.update(vertices.tobytes())
                    digest.update(np.asarray(mesh.faces, np.int64).tobytes())
    return digest.hexdigest()


# Computed with _base_digest() on the code from before the "real" variety was added (the
# generators of shapes/chairs/tables/mugs as they were; the same script also gave an identical
# digest of the unrounded vertex bytes before and after the change).
_BASE_DIGEST = "7d758ce8de8da2c3d5efdd22721cbcca998644e345309efec403c4cc76aceabf"


def test_base_variety_is_the_recorded_objects():
    assert _base_digest() == _BASE_DIGEST


def test_base_variety_never_draws_from_the_variant_stream(monkeypatch):
    streams = []
    real_default_rng = np.random.default_rng

    def recording(seed=None):
        streams.append(list(np.atleast_1d(seed)) if seed is not None else None)
        return real_default_rng(seed)

    monkeypatch.setattr(np.random, "default_rng", recording)
    for label in shapes.CLASSES:
        for seed in range(3):
            shapes.generate(label, seed, extra_parts=1)
            shapes.generate(label, seed, variety="base")
    assert streams and all(s is not None and len(s) <= 2 or s[2] != 2 for s in streams)
    streams.clear()
    shapes.generate("chair", 0, variety="real")
    assert [0, 0, 2] in streams
