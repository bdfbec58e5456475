"""The mirror-symmetry correction of one-motion repairs (repair_jax.repair.mirror)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import geometry, repair
from repair_jax.repair import mirror

# A small table symmetric about x = 0: a top and four legs, 64 points each. Slot 0 is the top.
_P, _N = 5, 64
# A smaller budget than the default keeps the tests quick; the table has 320 points.
_SETTINGS = mirror.MirrorSettings(points=256, steps=60, learning_rate=0.008)


def _table():
    rng = np.random.default_rng(0)
    top = rng.uniform([-0.5, -0.3, 0.7], [0.5, 0.3, 0.75], (_N, 3))
    top = np.concatenate([top[: _N // 2], top[: _N // 2] * [-1, 1, 1]])  # exactly symmetric
    legs = []
    for sx, sy in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
        leg = rng.uniform([0.4, 0.2, 0.0], [0.45, 0.25, 0.7], (_N, 3))
        legs.append(leg * [sx, sy, 1])
    legs[1] = legs[0] * [-1, 1, 1]  # mirror partners, point for point
    legs[3] = legs[2] * [-1, 1, 1]
    return np.stack([top, *legs]).astype(np.float32)  # [P, N, 3]


def _batch(points):
    b = points.shape[0]
    point_mask = np.ones(points.shape[:-1], bool)
    part_mask = np.ones((b, _P), bool)
    centers = points.mean(-2)
    return point_mask, part_mask, centers


def _off_by(points, part, shift):
    """A one-motion "repair" that puts ``part`` back ``shift`` off its place (identity
    elsewhere); the damaged input is the part displaced by 0.2 in x from there."""
    b = points.shape[0]
    damaged = points.copy()
    damaged[:, part] += np.asarray([0.2, 0.0, 0.0], np.float32)
    t = np.zeros((b, _P, 3), np.float32)
    q = np.tile(np.asarray([1, 0, 0, 0], np.float32), (b, _P, 1))
    t[:, part] = -np.asarray([0.2, 0.0, 0.0], np.float32) + np.asarray(shift, np.float32)
    return damaged, t, q


def test_reflect_is_an_involution_that_fixes_the_plane():
    x = jnp.asarray(np.random.default_rng(1).normal(size=(7, 3)), jnp.float32)
    yaw, d = jnp.asarray(0.3), jnp.asarray(0.2)
    twice = mirror.reflect(mirror.reflect(x, yaw, d), yaw, d)
    np.testing.assert_allclose(twice, x, atol=1e-6)
    n = np.asarray([np.cos(0.3), np.sin(0.3), 0.0])
    on_plane = np.asarray(x) - (np.asarray(x) @ n - 0.2)[:, None] * n
    np.testing.assert_allclose(mirror.reflect(jnp.asarray(on_plane), yaw, d), on_plane, atol=1e-6)


def test_mirror_cost_is_zero_only_for_a_symmetric_cloud():
    x = _table().reshape(-1, 3)
    every = jnp.ones(x.shape[0], bool)
    cost = lambda pts, a=0.0: mirror.mirror_cost(jnp.asarray(pts), every, every, a, 0.0, 0.15)  # noqa: E731
    assert float(cost(x)) == pytest.approx(0.0, abs=1e-12)
    moved = x.copy()
    moved[_N : 2 * _N] += [0.0, 0.05, 0.0]  # one leg 0.05 off its partner's reflection
    assert float(cost(moved)) > 1e-4
    assert float(cost(x, a=0.3)) > 1e-4  # the wrong plane


def test_mirror_repair_puts_a_misplaced_leg_on_its_partners_reflection():
    points = _table()[None]
    damaged, t, q = _off_by(points, part=1, shift=[0.03, 0.04, 0.02])
    fit = mirror.mirror_repair(damaged, *_batch(damaged), t, q, _SETTINGS)
    assert fit.applied.tolist() == [True]
    before = geometry.apply_pose_about(damaged, _batch(damaged)[2], t, q)
    after = geometry.apply_pose_about(damaged, _batch(damaged)[2], fit.translation, fit.quaternion)
    err = lambda r: float(np.sqrt(np.mean(np.sum((np.asarray(r)[0, 1] - points[0, 1]) ** 2, -1))))  # noqa: E731
    assert err(before) == pytest.approx(np.sqrt(0.03**2 + 0.04**2 + 0.02**2), rel=1e-4)
    assert err(after) < err(before) / 3
    assert fit.cost_after[0] < fit.cost_before[0]
    assert abs(fit.plane_yaw[0]) < np.deg2rad(1.0)
    # the still segments keep their poses exactly
    np.testing.assert_array_equal(np.delete(fit.translation, 1, 1), np.delete(t, 1, 1))
    np.testing.assert_array_equal(np.delete(fit.quaternion, 1, 1), np.delete(q, 1, 1))


def test_mirror_repair_leaves_objects_it_cannot_use():
    points = np.stack([_table(), _table()])
    _, part_mask, centers = _batch(points)
    t = np.zeros((2, _P, 3), np.float32)
    q = np.tile(np.asarray([1, 0, 0, 0], np.float32), (2, _P, 1))
    t[1] = 0.1  # every segment moved: nothing stays to fit a plane to
    fit = mirror.mirror_repair(
        points, np.ones(points.shape[:-1], bool), part_mask, centers, t, q, _SETTINGS
    )
    assert fit.applied.tolist() == [False, False]
    np.testing.assert_array_equal(fit.translation, t)
    np.testing.assert_array_equal(fit.quaternion, q)
    assert np.all(np.isnan(fit.plane_yaw))


def test_mirror_cost_padded_equals_unpadded_and_jit_equals_eager():
    """Padded points (garbage, masked out) change no term; the mean of M capped squared
    distances, each a sum of 3 products, rounds by at most (M + 3) float32 ulps relative
    whatever the order of the sums (jit may reorder them), so rtol = (M + 3) 2^-24."""
    x = jnp.asarray(_table().reshape(-1, 3))
    x = x.at[: _N // 2].add(jnp.asarray([0.0, 0.03, 0.0]))  # some asymmetry to measure
    m = x.shape[0]
    every = jnp.ones(m, bool)
    args = (0.1, 0.02, 0.15)
    cost = float(mirror.mirror_cost(x, every, every, *args))
    garbage = jnp.asarray(np.random.default_rng(2).normal(size=(37, 3)) * 50, jnp.float32)
    padded = jnp.concatenate([x, garbage])
    mask = jnp.concatenate([every, jnp.zeros(37, bool)])
    rtol = (m + 3) * 2.0**-24
    assert cost > 1e-4
    np.testing.assert_allclose(mirror.mirror_cost(padded, mask, mask, *args), cost, rtol=rtol)
    with jax.disable_jit():
        eager = float(mirror.mirror_cost(x, every, every, *args))
    jitted = float(jax.jit(mirror.mirror_cost, static_argnums=5)(x, every, every, *args))
    np.testing.assert_allclose(jitted, eager, rtol=rtol)


def test_mirror_repair_padded_equals_unpadded():
    """A padding segment slot and padding points (garbage, masked out) leave the sample, and so
    every descent, unchanged: the same poses bit for bit."""
    points = _table()[None]
    damaged, t, q = _off_by(points, part=1, shift=[0.03, 0.04, 0.02])
    one = mirror.mirror_repair(damaged, *_batch(damaged), t, q, _SETTINGS)
    rng = np.random.default_rng(3)
    big = rng.normal(size=(1, _P + 1, _N + 8, 3)).astype(np.float32) * 50
    big[:, :_P, :_N] = damaged
    point_mask = np.zeros(big.shape[:-1], bool)
    point_mask[:, :_P, :_N] = True
    part_mask = np.zeros((1, _P + 1), bool)
    part_mask[:, :_P] = True
    centers = np.concatenate([_batch(damaged)[2], rng.normal(size=(1, 1, 3))], 1)
    centers = centers.astype(np.float32)
    tp = np.concatenate([t, np.zeros((1, 1, 3), np.float32)], 1)
    qp = np.concatenate([q, np.asarray([[[1, 0, 0, 0]]], np.float32)], 1)
    two = mirror.mirror_repair(big, point_mask, part_mask, centers, tp, qp, _SETTINGS)
    assert one.applied.tolist() == two.applied.tolist() == [True]
    np.testing.assert_array_equal(two.translation[:, :_P], one.translation)
    np.testing.assert_array_equal(two.quaternion[:, :_P], one.quaternion)
    np.testing.assert_array_equal(two.cost_after, one.cost_after)


def test_mirror_repair_commutes_with_a_power_of_two_scale():
    """Scaling by 2 is exact in floating point and the solver works in units of the object's
    extent: the sample, every descent step and the correction are the same numbers, so the
    corrected translations are exactly twice: every product and sum of the composition has one
    factor scaled by 2, which changes no rounding."""
    points = _table()[None]
    damaged, t, q = _off_by(points, part=2, shift=[0.02, -0.03, 0.0])
    one = mirror.mirror_repair(damaged, *_batch(damaged), t, q, _SETTINGS)
    two = mirror.mirror_repair(2 * damaged, *_batch(2 * damaged), 2 * t, q, _SETTINGS)
    assert one.applied.tolist() == [True]
    np.testing.assert_array_equal(two.translation, 2 * one.translation)
    np.testing.assert_array_equal(two.quaternion, one.quaternion)


@pytest.mark.parametrize(
    "field,value", [("points", 1), ("steps", 0), ("truncation", 0.0), ("learning_rate", -1.0)]
)
def test_mirror_settings_are_checked(field, value):
    with pytest.raises(ValueError, match=f"MirrorSettings.{field}"):
        mirror.MirrorSettings(**{field: value})


def test_repair_package_exports_mirror_repair():
    assert repair.mirror_repair is mirror.mirror_repair


def test_predict_any_frame_mirror_moves_only_the_kept_segments():
    """``predict_any_frame(mirror=True)``: the same choice of frame, the segments outside the
    returned ``kept`` keep the poses of the plain prediction, and the kept ones carry
    :func:`mirror_repair`'s correction, made in the chosen frame."""
    from repair_jax.data import shapes
    from repair_jax.parts import Budgets
    from repair_jax.repair import frame as F

    budgets = Budgets(num_points=512, max_parts=8, points_per_part=32)
    table = repair.make_repair_example(shapes.generate("table", 4), 4, budgets=budgets)
    canon = F.bbox_frame(F.observed_points(table), 0.0)
    w = table.point_mask[..., None]
    ref = canon.apply((table.target * w).sum(-2) / np.maximum(w.sum(-2), 1)).astype(np.float32)

    def predict(stacked):  # right in the exact facing: every centre where the target has it
        t = np.where(stacked.part_mask[..., None], ref[None] - stacked.centers, 0.0)
        q = np.broadcast_to(np.array([1.0, 0, 0, 0], np.float32), (*t.shape[:-1], 4))
        return t.astype(np.float32), q.copy()

    fr = F.Frame(0.0, 1.5, np.array([0.0, 2.0, 0.0]))
    moved = repair.stack([F.to_frame(table, fr, budgets)])
    plain = F.predict_any_frame(predict, moved, budgets, hypotheses=4)
    fixed = F.predict_any_frame(predict, moved, budgets, hypotheses=4, mirror=True)
    assert fixed.frames[0].yaw == plain.frames[0].yaw
    kept = fixed.kept[0]
    assert 1 <= kept.sum() < table.part_mask.sum()
    np.testing.assert_array_equal(fixed.translations[0][~kept], plain.translations[0][~kept])
    np.testing.assert_array_equal(fixed.quaternions[0][~kept], plain.quaternions[0][~kept])
    assert not np.array_equal(fixed.translations[0][kept], plain.translations[0][kept])
