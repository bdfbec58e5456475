"""Every checkpoint shipped in the package loads and still reaches its recorded check metrics.

Root cause of the earlier failure on another machine (cd_after 0.000228 measured, 0.000249
recorded, chairs and chairs_coacd): not the CPU but the check *data*. The chair check objects
were generated afresh, and a chair's back and arms are boolean unions whose triangulation is the
boolean engine's (a fresh venv got manifold3d 4.0, the metrics were recorded with 3.5: same
surface, other triangles); surface sampling picks faces by index, so chairs 9001 and 9003 got
other points (cd_before 0.0010593 vs 0.0011046). With manifold3d 3.5.5 the old check passes
unchanged. The check set is now frozen (``repair_jax/repair/check_sets``), so the data are the
same bytes everywhere and only floating-point reassociation is left to differ.

Tolerance (derived, float32 unit roundoff u = 2**-24 = 6.0e-8). A reassociated sum of n terms
differs by at most n u sum|terms| (Higham, Accuracy and Stability, 2nd ed., eq. 3.5). The forward
pass has about L = 10 accumulation stages in sequence (PointNet 3 layers + pooling, 2 graph
layers, 3 head layers, the pose map), the widest n = 256 terms (features, hidden widths,
N = 256 points pooled), activations of order 1 and layers of Lipschitz order 1; the metrics then
sum over at most 4096 points (whole-object Chamfer). So relative error <= (L * 256 + 4096) u
= 6656 u = 4.0e-4 =: RTOL, and ATOL = 2 u for values that are 0 up to one rounding of an
order-1 quantity. The rates (part accuracy, success, detected) are decisions, compared exactly:
the test asserts that no decision lies within RTOL of its threshold, so a reassociation cannot
flip one (a failure there means the check set is fragile, not the checkpoint wrong).
"""

import jax
import numpy as np
import pytest

from repair_jax import geometry, losses, metrics
from repair_jax.checkpoint import available_checkpoints
from repair_jax.repair import shipped
from repair_jax.repair.inference import Repairer

U = 2.0**-24
RTOL = (10 * 256 + 4096) * U
ATOL = 2 * U
RATES = (
    "part_accuracy",
    "shape_success",
    "shape_success_rigid",
    "moved_success",
    "untouched_success",
    "detected",
)
SHIPPED = available_checkpoints()
# Every shipped model over its frozen check set, as a user loads it: the recorded results
# reproduced end to end (CI runs them; `pytest -m "not slow"` skips them).
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=SHIPPED)
def shipped_check(request):
    repairer = Repairer.from_pretrained(request.param)
    check = repairer.config["check"]
    batch = shipped.check_set(check["label"], repairer.budgets)
    t, q = repairer.predict_poses(batch)
    return repairer, check, batch, t, q


@pytest.mark.skipif(not SHIPPED, reason="no checkpoints shipped yet")
def test_shipped_checkpoint_matches_its_recorded_metrics(shipped_check):
    repairer, check, _, _, _ = shipped_check
    assert tuple(check["seeds"]) == shipped.CHECK_SEEDS
    measured = shipped.check_metrics(repairer, check["label"])
    for key, value in check["metrics"].items():
        if key in RATES:
            assert measured[key] == value, key
        else:
            assert measured[key] == pytest.approx(value, rel=RTOL, abs=ATOL), key


def _closest_pair_gaps(batch) -> np.ndarray:
    """Per real edge: second-smallest minus smallest squared slot distance of the model's
    closest-pair edge feature (``edge_geometry``'s argmin; slots as it sees them)."""
    k = 32
    sub = np.asarray(batch.points[..., :k, :], np.float64)
    m = batch.point_mask[..., :k] & batch.part_mask[..., None]
    d2 = np.sum((sub[:, :, None, :, None] - sub[:, None, :, None, :]) ** 2, -1)
    valid = m[:, :, None, :, None] & m[:, None, :, None, :]
    d2 = np.where(valid, d2, np.inf).reshape(*d2.shape[:3], -1)
    two = np.sort(d2, axis=-1)[..., :2]
    edge = batch.part_mask[:, :, None] & batch.part_mask[:, None, :]
    edge &= ~np.eye(edge.shape[-1], dtype=bool)
    with np.errstate(invalid="ignore"):  # inf - inf off the real edges
        return (two[..., 1] - two[..., 0])[edge]


@pytest.mark.skipif(not SHIPPED, reason="no checkpoints shipped yet")
def test_no_decision_of_the_check_lies_within_the_tolerance(shipped_check):
    """The margins that make exact comparison of the rates (and a continuous model) safe."""
    _, _, batch, t, q = shipped_check
    # 1. The model's closest-pair edge feature (an argmin): the smallest squared distance must
    #    win by more than its rounding. d2 = sum of 3 squared differences of coordinates of
    #    magnitude <= 1 (objects about unit size): error <= 5 u (|a| + |b|)**2 <= 20 u.
    gaps = _closest_pair_gaps(batch)
    assert gaps.min() > 20 * U, gaps.min()
    # 2. Part placement: every part's Chamfer is farther than RTOL (relative) from the threshold.
    repaired = geometry.apply_pose_about(batch.points, batch.centers, t, q)
    pmask = batch.point_mask & batch.part_mask[..., None]
    part_cd = np.asarray(
        jax.vmap(losses.chamfer_distance_batched)(repaired, batch.target, pmask, pmask)
    )
    real = part_cd[batch.part_mask]
    margin = np.abs(real - metrics.PART_CD_THRESHOLD) / metrics.PART_CD_THRESHOLD
    assert margin.min() > RTOL, margin.min()
    # 2b. The same after the whole object's rigid alignment (``shape_success_rigid``).
    rigid_cd = np.asarray(jax.vmap(metrics.rigid_part_chamfer)(repaired, batch.target, pmask))
    margin = np.abs(rigid_cd[batch.part_mask] - metrics.PART_CD_THRESHOLD)
    assert (margin / metrics.PART_CD_THRESHOLD).min() > RTOL, margin.min()
    # 3. Moved segments: a segment's true displacement is 0 or far above MOVED_TOLERANCE.
    disp = np.linalg.norm(batch.target - batch.points, axis=-1)
    seg_max = np.where(pmask, disp, 0.0).max(-1)[batch.part_mask]
    assert np.all((seg_max == 0) | (seg_max > (1 + RTOL) * metrics.MOVED_TOLERANCE))
    # 4. "Detected": the most-moved segment wins by more than RTOL (relative).
    pred = np.linalg.norm(np.asarray(repaired) - batch.points, axis=-1)
    per_part = np.sum(pred * pmask, -1) / np.maximum(pmask.sum(-1), 1)
    top2 = np.sort(np.where(batch.part_mask, per_part, -np.inf), axis=-1)[:, -2:]
    assert np.all(top2[:, 1] - top2[:, 0] > RTOL * top2[:, 1])


def test_frozen_check_set_is_the_protocol_on_its_clouds():
    """The frozen clouds go through the test protocol unchanged: with the cloud the sampler
    gives, ``check_set`` equals ``make_repair_example`` (a table: no boolean union involved)."""
    from repair_jax.data import shapes
    from repair_jax.parts import Budgets
    from repair_jax.repair import make_repair_example

    budgets = Budgets()
    frozen = shipped.check_set("table", budgets)
    for i, seed in enumerate(shipped.CHECK_SEEDS[:2]):
        fresh = make_repair_example(shapes.generate("table", seed), seed, budgets=budgets)
        for name, a, b in zip(fresh._fields, fresh, frozen, strict=True):
            np.testing.assert_array_equal(a, b[i], err_msg=name)
