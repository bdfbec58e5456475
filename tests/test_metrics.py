"""Repair metrics: perfect repair, identity prediction, padding, jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import geometry, metrics
from repair_jax.data.damage import DamageConfig, damage_points

P, N = 4, 32


@pytest.fixture(scope="module")
def example():
    """Three real parts (one damaged) padded to P=4 parts, 24 of N=32 points real."""
    rng = np.random.default_rng(0)
    offsets = np.array([[0, 0, 0], [0.6, 0, 0], [0, 0.6, 0]], np.float32)
    undamaged = np.concatenate([rng.uniform(-0.2, 0.2, (24, 3)) + o for o in offsets])
    ids = np.repeat(np.arange(3), 24)
    cfg = DamageConfig(mode="both", min_angle_deg=30, max_angle_deg=40, min_translation=0.2)
    damaged, dmg = damage_points(undamaged, ids, rng, cfg, part=1)
    pts = np.zeros((P, N, 3), np.float32)
    tgt = np.zeros((P, N, 3), np.float32)
    pmask = np.zeros((P, N), bool)
    for k in range(3):
        pts[k, :24] = damaged[ids == k]
        tgt[k, :24] = undamaged[ids == k]
        pmask[k, :24] = True
    pts[:, 24:] = 99.0  # garbage padding that must not count
    pts[3] = -50.0
    part_mask = np.array([True, True, True, False])
    centers = np.where(pmask[..., None], pts, 0).sum(1) / np.maximum(pmask.sum(1), 1)[:, None]
    return dict(
        points=pts,
        target=tgt,
        point_mask=pmask,
        part_mask=part_mask,
        centers=centers.astype(np.float32),
        damage=dmg,
    )


# Jitted once for the module (every call has one shape); test_batched_and_jit_agree compares
# the jitted batch with the eager single-object call.
_kabsch = jax.jit(geometry.kabsch)
_repair_metrics = jax.jit(metrics.repair_metrics)


def _true_pose(ex):
    t, q = _kabsch(
        jnp.asarray(ex["points"]), jnp.asarray(ex["target"]), jnp.asarray(ex["point_mask"])
    )
    return t, q


def _call(ex, t, q, fn=_repair_metrics):
    return fn(ex["points"], ex["target"], ex["point_mask"], ex["part_mask"], ex["centers"], t, q)


def test_perfect_repair(example):
    t, q = _true_pose(example)
    m = _call(example, t, q)
    assert float(m["cd_before"]) > 0.01
    assert float(m["cd_after"]) < 1e-6
    for key in ("part_accuracy", "shape_success", "moved_success", "untouched_success", "detected"):
        assert float(m[key]) == 1.0, key
    assert float(m["rotation_error_deg"]) < 0.5
    assert float(m["translation_error"]) < 1e-4
    assert float(m["untouched_displacement"]) < 1e-5
    # The true inverse of the damage agrees with Kabsch: rotation by the conjugate, -t.
    np.testing.assert_allclose(t[1], -example["damage"].translation, atol=1e-4)


def test_identity_prediction_repairs_nothing(example):
    t = jnp.zeros((P, 3))
    q = jnp.tile(jnp.array([1.0, 0, 0, 0]), (P, 1))
    m = _call(example, t, q)
    np.testing.assert_allclose(m["cd_after"], m["cd_before"], rtol=1e-6)
    assert float(m["moved_success"]) == 0.0
    assert float(m["untouched_success"]) == 1.0
    assert abs(float(m["part_accuracy"]) - 2 / 3) < 1e-6
    assert float(m["rotation_error_deg"]) > 25


def test_moving_an_untouched_part_is_counted(example):
    t, q = _true_pose(example)
    t = t.at[0].add(jnp.array([0.3, 0, 0]))
    m = _call(example, t, q)
    assert abs(float(m["untouched_success"]) - 0.5) < 1e-6
    assert abs(float(m["untouched_displacement"]) - 0.15) < 1e-4  # 0.3 on one of two parts
    assert float(m["shape_success"]) == 0.0


def test_batched_and_jit_agree(example):
    t, q = _true_pose(example)
    t = t + 0.01
    single = _call(example, t, q, fn=metrics.repair_metrics)  # eager
    stack = lambda a: jnp.stack([jnp.asarray(a)] * 2)  # noqa: E731
    args = [stack(example[k]) for k in ("points", "target", "point_mask", "part_mask", "centers")]
    batched = jax.jit(metrics.repair_metrics_batched)(*args, stack(t), stack(q))
    for key, value in single.items():
        # The true rotation error here is 0 (only t is off): what is left is the float32 rounding
        # of two Kabsch rotations (an SVD each) and of their relative quaternion, a few ulp of 1
        # (1.2e-7) per component amplified by the cross-covariance's conditioning (under 100
        # here): under 1e-5 rad, 6e-4 degrees, that eager, jit and XLA's emitters split
        # differently. Any batching or masking error is degrees.
        atol = 1e-3 if key == "rotation_error_deg" else 1e-6
        np.testing.assert_allclose(batched[key], [value, value], rtol=1e-5, atol=atol)


def test_a_rate_an_object_lacks_is_nan_and_skipped_in_the_mean(example):
    from repair_jax.repair.evaluate import _nanmean

    t = jnp.zeros((P, 3))
    q = jnp.tile(jnp.array([1.0, 0, 0, 0]), (P, 1))
    only_damaged = dict(example, part_mask=np.array([False, True, False, False]))
    m = _call(only_damaged, t, q)
    assert np.isnan(float(m["untouched_success"])) and np.isnan(float(m["untouched_displacement"]))
    assert float(m["moved_success"]) == 0.0
    # An object without untouched segments must not count as "0% of untouched parts kept".
    full = _call(example, t, q)
    assert _nanmean([float(m["untouched_success"]), float(full["untouched_success"])]) == 1.0
    assert np.isnan(_nanmean([np.nan]))


def test_shape_success_rigid_is_the_repair_up_to_a_motion_of_the_whole(example):
    """Moving the untouched parts by the damage instead of undoing it on the damaged part gives
    the undamaged object moved as a whole: not placed, but ``shape_success_rigid``; no repair
    is neither; the true repair is both."""
    pts, tgt, pm = (jnp.asarray(example[k]) for k in ("points", "target", "point_mask"))
    # The damage as one rigid map D (undamaged part 1 -> damaged part 1), about its centroid.
    c1 = jnp.sum(tgt[1] * pm[1][:, None], 0) / pm[1].sum()
    t_d, q_d = _kabsch(tgt[1], pts[1], pm[1])
    t = np.zeros((P, 3), np.float32)
    q = np.tile(np.array([1.0, 0, 0, 0], np.float32), (P, 1))
    for k in (0, 2):  # every untouched part moved to D(its undamaged points)
        dest = geometry.apply_pose_about(tgt[k], c1, t_d, q_d)
        t_k, q_k = _kabsch(pts[k], dest, pm[k])
        t[k], q[k] = np.asarray(t_k), np.asarray(q_k)
    m = _call(example, jnp.asarray(t), jnp.asarray(q))
    assert float(m["shape_success"]) == 0.0 and float(m["moved_success"]) == 0.0
    assert float(m["shape_success_rigid"]) == 1.0
    ident = _call(example, jnp.zeros((P, 3)), jnp.tile(jnp.array([1.0, 0, 0, 0]), (P, 1)))
    assert float(ident["shape_success_rigid"]) == 0.0
    m = _call(example, *_true_pose(example))
    assert float(m["shape_success"]) == 1.0 and float(m["shape_success_rigid"]) == 1.0


def test_rigid_part_chamfer_padded_equals_unpadded_and_jit_equals_eager(example):
    """Padding (garbage points, a padded part) changes nothing; jit matches eager. Tolerance:
    float32 (u = 2**-24) sums of at most 96 terms and a 3x3 SVD, reassociated by jit or by the
    padded length: relative error of order 100 u = 6e-6; rtol 1e-4 leaves room, and the
    values differ from any wrong alignment by orders of magnitude (checked below)."""
    pts, tgt, pm = (jnp.asarray(example[k]) for k in ("points", "target", "point_mask"))
    real = example["part_mask"]
    padded = np.asarray(metrics.rigid_part_chamfer(pts, tgt, pm & jnp.asarray(real)[:, None]))
    unpadded = np.asarray(
        metrics.rigid_part_chamfer(pts[:3, :24], tgt[:3, :24], jnp.ones((3, 24), bool))
    )
    np.testing.assert_allclose(padded[:3], unpadded, rtol=1e-4, atol=1e-9)
    jitted = np.asarray(
        jax.jit(metrics.rigid_part_chamfer)(pts[:3, :24], tgt[:3, :24], pm[:3, :24])
    )
    np.testing.assert_allclose(jitted, unpadded, rtol=1e-4, atol=1e-9)
    # The damaged part stays off after the best whole-object alignment; aligning the target
    # onto itself is exact.
    assert unpadded.max() > 1e-3
    np.testing.assert_allclose(
        metrics.rigid_part_chamfer(tgt[:3, :24], tgt[:3, :24], pm[:3, :24]), 0.0, atol=1e-9
    )
