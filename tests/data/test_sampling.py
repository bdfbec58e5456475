"""Area-weighted surface sampling with part ids and face normals (the one sampler)."""

import numpy as np
import pytest
import trimesh

from repair_jax import objects
from repair_jax.data import shapes
from repair_jax.data.sampling import sample_surface_points


def _two_boxes():
    small = trimesh.creation.box(extents=(1.0, 1.0, 1.0))  # area 6
    big = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    big.apply_scale(np.sqrt(2.0))  # area 12
    big.apply_translation((3.0, 0, 0))
    return objects.PartedObject("boxes", ("small", "big"), (small, big), "two-boxes")


def test_shapes_dtypes_and_determinism():
    obj = shapes.generate("chair", 4)
    pts, ids = sample_surface_points(obj, 500, seed=3)
    assert pts.shape == (500, 3) and pts.dtype == np.float32
    assert ids.shape == (500,) and ids.dtype == np.int32
    assert ids.min() >= 0 and ids.max() < obj.num_parts
    pts2, ids2 = sample_surface_points(obj, 500, seed=3)
    np.testing.assert_array_equal(pts, pts2)
    np.testing.assert_array_equal(ids, ids2)
    pts3, _ = sample_surface_points(obj, 500, seed=4)
    assert not np.array_equal(pts, pts3)


def test_area_weighting():
    pts, ids = sample_surface_points(_two_boxes(), 30000, seed=0)
    frac_big = np.mean(ids == 1)
    assert frac_big == pytest.approx(2 / 3, abs=0.015)  # twice the area, twice the points
    # Points of each box lie on its surface: max-norm distance to the centre is the half size.
    half = np.abs(pts[ids == 0]).max(axis=1)
    np.testing.assert_allclose(half, 0.5, atol=1e-6)
    half_big = np.abs(pts[ids == 1] - np.array([3.0, 0, 0], np.float32)).max(axis=1)
    np.testing.assert_allclose(half_big, np.sqrt(2.0) / 2, atol=1e-5)
    # Uniform over a face: the mean of the small box's points is its centre.
    np.testing.assert_allclose(pts[ids == 0].mean(0), 0.0, atol=0.02)


def test_every_part_gets_points_in_proportion_to_area():
    obj = shapes.generate("table", 2)
    _, ids = sample_surface_points(obj, 20000, seed=1)
    areas = np.array([m.area for m in obj.meshes])
    expected = areas / areas.sum()
    counts = np.bincount(ids, minlength=obj.num_parts) / len(ids)
    np.testing.assert_allclose(counts, expected, atol=0.01)


def test_points_lie_on_their_part():
    obj = shapes.generate("mug", 5)
    pts, ids = sample_surface_points(obj, 150, seed=2)
    for i, mesh in enumerate(obj.meshes):
        p = pts[ids == i].astype(np.float64)
        tri = mesh.triangles
        # Distance from each point to the nearest triangle of its part (brute force).
        d = np.full(len(p), np.inf)
        for k in range(len(p)):
            closest = trimesh.triangles.closest_point(tri, np.repeat(p[k : k + 1], len(tri), 0))
            d[k] = np.linalg.norm(closest - p[k], axis=1).min()
        assert d.max() < 1e-6


def test_bad_inputs():
    obj = _two_boxes()
    with pytest.raises(ValueError, match="two-boxes: num_points must be a positive integer"):
        sample_surface_points(obj, 0, seed=0)
    with pytest.raises(ValueError, match="positive integer"):
        sample_surface_points(obj, 2.5, seed=0)
    bad = obj.meshes[0].copy()
    bad.vertices[3] = np.inf
    broken = objects.PartedObject("x", ("a", "b"), (bad, obj.meshes[1]), "broken")
    with pytest.raises(ValueError, match="broken/a.*not finite"):
        sample_surface_points(broken, 10, seed=0)


def test_normals_lie_on_their_faces():
    extents = np.array([1.0, 0.5, 0.3])
    box = trimesh.creation.box(extents)
    pts, nrm, ids = sample_surface_points(box, 500, seed=5, with_normals=True)
    assert pts.shape == nrm.shape == (500, 3) and nrm.dtype == np.float32
    assert np.all(ids == 0)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, rtol=1e-6)
    # each normal is a +-axis of the centred box and its point lies on that face
    axis = np.argmax(np.abs(nrm), axis=1)
    offset = np.sum(pts * nrm, axis=1)
    np.testing.assert_allclose(offset, extents[axis] / 2, atol=1e-5)
    # the same stream with and without normals
    np.testing.assert_array_equal(sample_surface_points(box, 500, seed=5)[0], pts)


@pytest.mark.parametrize("seed", [0, 5])
def test_single_mesh_matches_trimesh_sampler(seed):
    """The independent reference: trimesh.sample.sample_surface draws the same two
    default_rng(seed).random streams (faces, then the folded square) on one mesh."""
    for mesh in (trimesh.creation.box((1.0, 0.5, 0.3)), trimesh.creation.icosphere(2)):
        ref, face = trimesh.sample.sample_surface(mesh, 700, seed=seed)
        pts, nrm, _ = sample_surface_points(mesh, 700, seed, with_normals=True)
        np.testing.assert_allclose(pts, ref, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(nrm, mesh.face_normals[face].astype(np.float32))
