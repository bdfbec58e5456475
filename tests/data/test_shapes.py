"""Procedural objects: part structure, validity, determinism, variety, OOD variants, errors."""

import functools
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


def test_validate_mesh_errors():
    box = trimesh.creation.box()
    assert objects.validate_mesh(box, where="box") is box
    with pytest.raises(ValueError, match=r"thing.*empty mesh"):
        objects.validate_mesh(trimesh.Trimesh(), where="thing")
    nan = box.copy()
    nan.vertices[0, 1] = np.nan
    with pytest.raises(ValueError, match=r"nan-box.*not finite"):
        objects.validate_mesh(nan, where="nan-box")
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match=r"flat.*zero surface area"):
        objects.validate_mesh(flat, where="flat")
    with pytest.raises(ValueError, match="not a triangle mesh"):
        objects.validate_mesh(trimesh.PointCloud([[0, 0, 0]]), where="cloud")
    with pytest.raises(ValueError, match="2 part names for 1 meshes"):
        objects.PartedObject("x", ("a", "b"), (box,))


def test_mesh_problems_flags_open_and_degenerate_meshes():
    box = trimesh.creation.box()
    assert objects.mesh_problems(box) == []
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    assert "not watertight" in objects.mesh_problems(open_box)
    v = np.concatenate([box.vertices, [[0.5, 0.5, 0.5]]])
    f = np.concatenate([box.faces, [[0, 0, 8]]])  # a zero-area face
    assert any(
        "degenerate" in p for p in objects.mesh_problems(trimesh.Trimesh(v, f, process=False))
    )


def test_normalize():
    box = trimesh.creation.box(extents=(2.0, 1.0, 4.0))
    box.apply_translation((5, 5, 5))
    obj = objects.normalize(objects.PartedObject("x", ("a",), (box,)))
    np.testing.assert_allclose(obj.meshes[0].bounds, [[-0.25, -0.125, 0], [0.25, 0.125, 1]])


def test_solid_bodies_counts_separate_solids():
    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation((3, 0, 0))
    assert objects.solid_bodies(a) == 1
    assert objects.solid_bodies(trimesh.util.concatenate([a, b])) == 2
