"""Tests for repair_jax.parts: budgets, masks, determinism, part graph, errors."""

import numpy as np
import pytest
import trimesh

from repair_jax import parts


def _box_cloud(centers, extents, n_each, seed=0):
    """Points on the surface of axis-aligned boxes, one part id per box."""
    pts, ids = [], []
    for i, (c, e) in enumerate(zip(centers, extents, strict=True)):
        box = trimesh.creation.box(extents=e)
        box.apply_translation(c)
        p, _ = trimesh.sample.sample_surface(box, n_each[i], seed=seed + i)
        pts.append(p)
        ids.append(np.full(n_each[i], i))
    return np.concatenate(pts).astype(np.float32), np.concatenate(ids)


def test_shapes_and_masks():
    pts, ids = _box_cloud([[0, 0, 0], [0, 0, 1], [3, 0, 0]], [[1, 1, 1]] * 3, [100, 30, 50])
    b = parts.pad_parts(pts, ids, max_parts=5, points_per_part=40, seed=0)
    assert b.points.shape == (5, 40, 3) and b.points.dtype == np.float32
    assert b.point_mask.shape == (5, 40) and b.part_mask.shape == (5,)
    assert b.centers.shape == (5, 3) and b.adjacency.shape == (5, 5)
    assert b.point_index.shape == (5, 40)
    assert int(b.num_parts) == 3
    np.testing.assert_array_equal(b.part_mask, [True, True, True, False, False])
    # Part 1 has 30 < 40 points: 30 real, 10 masked copies of real points.
    assert b.point_mask[0].all() and b.point_mask[2].all()
    assert b.point_mask[1].sum() == 30
    copies = b.points[1][~b.point_mask[1]]
    real = b.points[1][b.point_mask[1]]
    assert all(np.any(np.all(real == c, axis=1)) for c in copies)
    # Real points are distinct and are the input points of that part.
    idx = b.point_index[0]
    assert len(np.unique(idx)) == 40 and np.all(ids[idx] == 0)
    np.testing.assert_array_equal(b.points[0], pts[idx])
    # Padding is zero and masked.
    assert (
        not b.point_mask[3:].any() and np.all(b.points[3:] == 0) and np.all(b.point_index[3:] == -1)
    )
    np.testing.assert_allclose(b.centers[1], pts[ids == 1].mean(0), atol=1e-5)


def test_deterministic_and_padding_does_not_change_parts():
    pts, ids = _box_cloud([[0, 0, 0], [0, 0, 1]], [[1, 1, 1]] * 2, [80, 60])
    a = parts.pad_parts(pts, ids, max_parts=2, points_per_part=32, seed=3)
    b = parts.pad_parts(pts, ids, max_parts=6, points_per_part=32, seed=3)
    for field in ("points", "point_mask", "centers", "point_index"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field)[:2])
    np.testing.assert_array_equal(a.adjacency, b.adjacency[:2, :2])
    c = parts.pad_parts(pts, ids, max_parts=2, points_per_part=32, seed=4)
    assert not np.array_equal(a.point_index, c.point_index)


def test_adjacency_contact_vs_separated_and_full():
    # Boxes 0 and 1 touch (stacked), box 2 is far away.
    pts, ids = _box_cloud([[0, 0, 0], [0, 0, 1], [3, 0, 0]], [[1, 1, 1]] * 3, [400, 400, 400])
    b = parts.pad_parts(pts, ids, max_parts=4, points_per_part=64, seed=0, contact_tol=0.1)
    expected = np.zeros((4, 4), bool)
    expected[0, 1] = expected[1, 0] = True
    np.testing.assert_array_equal(b.adjacency, expected)
    f = parts.pad_parts(pts, ids, max_parts=4, points_per_part=64, seed=0, adjacency="full")
    expected = np.zeros((4, 4), bool)
    expected[:3, :3] = ~np.eye(3, dtype=bool)
    np.testing.assert_array_equal(f.adjacency, expected)


def test_too_many_parts_error_and_merge():
    pts, ids = _box_cloud(
        [[0, 0, 0], [0, 0, 1], [0, 0, 1.6], [3, 0, 0]],
        [[1, 1, 1], [1, 1, 1], [0.2, 0.2, 0.2], [1, 1, 1]],
        [300, 300, 20, 300],
    )
    with pytest.raises(ValueError, match="4 parts.*max_parts=3"):
        parts.pad_parts(pts, ids, max_parts=3, points_per_part=16, seed=0)
    b = parts.pad_parts(pts, ids, max_parts=3, points_per_part=16, seed=0, merge_excess=True)
    assert int(b.num_parts) == 3
    # The small box (part 2, on top of box 1) went into box 1, now part 1.
    merged = parts.merge_smallest_parts(pts.astype(np.float64), ids, 3)
    assert np.all(merged[ids == 2] == merged[ids == 1][0])
    assert len(np.unique(merged)) == 3


def test_bad_inputs():
    pts, ids = _box_cloud([[0, 0, 0]], [[1, 1, 1]], [50])
    with pytest.raises(ValueError, match="50 points, fewer than the budget"):
        parts.pad_parts(pts, ids, max_parts=2, points_per_part=64, seed=0)
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        parts.pad_parts(bad, ids, max_parts=2, points_per_part=16, seed=0)
    with pytest.raises(ValueError, match="one per point"):
        parts.pad_parts(pts, ids[:-1], max_parts=2, points_per_part=16, seed=0)


def test_stack_batches():
    pts, ids = _box_cloud([[0, 0, 0], [0, 0, 1]], [[1, 1, 1]] * 2, [80, 60])
    one = parts.pad_parts(pts, ids, max_parts=3, points_per_part=16, seed=0)
    two = parts.pad_parts(pts[:90], ids[:90], max_parts=3, points_per_part=16, seed=1)
    s = parts.stack_batches([one, two])
    assert s.points.shape == (2, 3, 16, 3) and s.adjacency.shape == (2, 3, 3)
    assert s.num_parts.shape == (2,)
    np.testing.assert_array_equal(s.points[1], two.points)
    other = parts.pad_parts(pts, ids, max_parts=4, points_per_part=16, seed=0)
    with pytest.raises(ValueError, match="different budgets"):
        parts.stack_batches([one, other])
