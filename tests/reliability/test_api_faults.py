"""Fault injection on the public API (issue 12, Deliver 5): bad inputs to ``Repairer`` are
clear, early ``ValueError``s naming the object (and part or segment), a segment too small to
pose is left where it is and reported, and a non-finite real point makes a loss NaN under jit.

Every test here failed on the code before the fix (checked by running this file against the
old tree). Only names that both trees export are used: ``repair_jax.Repairer``,
``repair_jax.PartedObject``, ``repair_jax.losses``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import repair_jax
from repair_jax import losses


@pytest.fixture(scope="module")
def repairer():
    # The shipped model through every stage of its any-frame path (yaw hypotheses, snapping,
    # refinement), with fewer hypotheses and passes than its defaults: the faults are handled
    # before and around the model, and the defaults' extra work adds only run time here.
    return repair_jax.Repairer.from_pretrained("tables", batch_size=1, yaw_hypotheses=4, refine=1)


def _two_box_cloud(seed: int = 0, m: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """``points [m, 3] float32``, ``ids [m]``: two unit-ish boxes side by side, ids 0 and 1."""
    rng = np.random.default_rng(seed)
    ids = np.arange(m) % 2
    points = rng.uniform(-0.2, 0.2, (m, 3)) + np.where(ids[:, None] == 0, -0.25, 0.25)
    return points.astype(np.float32), ids


@pytest.mark.parametrize("batch_size", [0, -3])
def test_batch_size_below_one_is_refused_at_construction(repairer, batch_size):
    """`Repairer(batch_size=0)`"""
    with pytest.raises(ValueError, match=f"batch_size must be an integer >= 1, got {batch_size}"):
        repair_jax.Repairer(
            repairer.model, repairer.params, repairer.budgets, batch_size=batch_size
        )
    with pytest.raises(ValueError, match="batch_size"):
        repair_jax.Repairer.from_pretrained("tables", batch_size=batch_size)


def test_empty_list_is_refused(repairer):
    """an empty list to `Repairer.repair`"""
    with pytest.raises(ValueError, match="no objects"):
        repairer.repair([])


def test_bare_pair_is_refused_with_a_hint(repairer):
    """`(points, ids)` passed without a list"""
    with pytest.raises(ValueError, match=r"bare \(points, part_ids\).*repair\(\[\(points"):
        repairer.repair(_two_box_cloud())


def test_empty_cloud_names_the_object_and_says_empty(repairer):
    """empty cloud to `Repairer.repair`"""
    empty = (np.zeros((0, 3), np.float32), np.zeros(0, np.int64))
    with pytest.raises(ValueError, match=r"object 1\b.*empty \(0 points\)"):
        repairer.repair([_two_box_cloud(), empty])


@pytest.mark.parametrize("where", ["all", "one"])
def test_nonfinite_cloud_names_the_object(repairer, where):
    """an all-NaN cloud (or one NaN/inf point) to `Repairer.repair`"""
    points, ids = _two_box_cloud()
    if where == "all":
        points[:] = np.nan
    else:
        points[17, 2] = np.inf
    count = len(points) if where == "all" else 1
    with pytest.raises(ValueError, match=rf"object 1\b.*NaN or inf \({count} of 4096"):
        repairer.repair([_two_box_cloud(1), (points, ids)])


def test_one_point_segment_is_left_in_place_and_reported(repairer):
    """a part with 1 point"""
    points, ids = _two_box_cloud()
    ids = ids.copy()
    ids[5] = 7  # a third segment of one point (and one of two points)
    ids[6:8] = 9
    with pytest.warns(UserWarning, match=r"object 0: segment\(s\) \[2, 3\].*fewer than 3"):
        (result,) = repairer.repair([(points, ids)])
    np.testing.assert_array_equal(result.points_after[5:8], points[5:8])  # not moved
    np.testing.assert_array_equal(result.held, [False, False, True, True])
    np.testing.assert_array_equal(result.quaternions[2:], [[1, 0, 0, 0]] * 2)


def test_open_mesh_is_segmented_without_a_union_and_repaired(repairer):
    """non-watertight mesh to `repair`"""
    seat = trimesh.creation.box((0.6, 0.6, 0.1))
    seat.faces = seat.faces[2:]  # two triangles missing: an open mesh (no boolean union)
    leg = trimesh.creation.box((0.1, 0.1, 0.5))
    leg.apply_translation((0, 0, -0.35))  # z in [-0.6, -0.1], clear of the seat: two pieces
    obj = repair_jax.PartedObject("table", ("top", "leg_0"), (seat, leg), name="open-table")
    (result,) = repairer.repair([obj], segmentation="crease")
    # The two pieces are the two segments: the points above z = -0.075 are the seat's.
    top = result.points_before[:, 2] > -0.075
    assert len(np.unique(result.part_ids)) == 2
    assert len(np.unique(result.part_ids[top])) == 1 and len(np.unique(result.part_ids[~top])) == 1
    assert result.part_ids[top][0] != result.part_ids[~top][0]
    assert np.all(np.isfinite(result.points_after))


def test_nonfinite_real_point_makes_the_loss_nan_under_jit():
    """all-NaN cloud under jit in the losses"""
    rng = np.random.default_rng(0)
    y = rng.normal(size=(32, 3)).astype(np.float32)
    nan = np.full((32, 3), np.nan, np.float32)
    one_inf = y.copy()
    one_inf[3, 1] = np.inf
    for x in (nan, one_inf):
        assert np.isnan(float(jax.jit(losses.chamfer_distance)(x, y)))
        assert np.isnan(float(jax.jit(losses.sinkhorn_emd)(x, y)))
    both = np.stack([nan, y])
    assert np.isnan(jax.jit(losses.chamfer_distance_batched)(both, np.stack([y, y])))[0]
    batched = jax.jit(losses.sinkhorn_emd_batched)(both, np.stack([y, y + 0.1]))
    assert np.isnan(batched[0]) and np.isfinite(batched[1])
    # Masked padding may hold NaN: it never reaches the value or the gradient.
    mask = np.arange(32) < 28
    padded = np.where(mask[:, None], y, np.nan).astype(np.float32)
    for fn in (losses.chamfer_distance, losses.sinkhorn_emd):
        value, grad = jax.jit(jax.value_and_grad(lambda a, f=fn: f(a, y + 0.1, mask)))(padded)
        assert np.isfinite(float(value)) and bool(jnp.all(jnp.isfinite(grad)))
