"""repair_jax.objects: PartedObject, validate_mesh, mesh_problems, solid_bodies, normalize."""

import numpy as np
import pytest
import trimesh

from repair_jax import objects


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


def test_parted_object_combined_and_num_parts():
    a = trimesh.creation.box()
    b = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    obj = objects.PartedObject("x", ("a", "b"), (a, b), "pair")
    assert obj.num_parts == 2
    combined = obj.combined()
    assert len(combined.faces) == len(a.faces) + len(b.faces)
    assert combined.area == pytest.approx(a.area + b.area)  # a soup: nothing is merged
    with pytest.raises(ValueError, match="at least one part"):
        objects.PartedObject("x", (), ())


def test_normalize_matches_the_transform_written_out():
    # Independent reference: the transform written out by hand for a box from lo to hi.
    lo, hi = np.array([1.0, -2.0, 3.0]), np.array([4.0, 0.0, 3.5])
    box = trimesh.creation.box(
        extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )
    before = box.vertices.copy()
    out = objects.normalize(objects.PartedObject("x", ("a",), (box,))).meshes[0]
    scale = 1 / 3.0  # the largest extent is x: 3
    expected = (before - [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]) * scale
    np.testing.assert_allclose(out.vertices, expected, atol=1e-12)
    np.testing.assert_array_equal(box.vertices, before)  # the input is not modified
