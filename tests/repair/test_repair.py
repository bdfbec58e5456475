"""Repair batches, the on-the-fly damage sampler, the loss, and a short training run."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from repair_jax import geometry, losses, objects, repair
from repair_jax.data import datasets, shapes
from repair_jax.data.damage import DamageConfig
from repair_jax.nn.part_graph import PartGraphPose
from repair_jax.parts import Budgets
from repair_jax.train import create_train_state, make_train_step

BUDGETS = Budgets(num_points=1024, max_parts=16, points_per_part=64)
SMALL = dict(feature_dim=32, backbone=(32,), node_dim=32, hidden=(32,))


@pytest.fixture(scope="module")
def chair():
    return shapes.generate("chair", 3)


@pytest.fixture(scope="module")
def stored():
    """Four stored (undamaged, gt-segmented) chairs as a dataset would hold them."""
    b = Budgets(num_points=1024, max_parts=16, points_per_part=64, adjacency="contact")
    objs = [datasets.build_object("chairs", i, 0, "gt", b, False) for i in range(4)]
    return {k: np.stack([o[k] for o in objs]) for k in objs[0]}


def _moved_segments(ex):
    disp = np.linalg.norm(ex.points - ex.target, axis=-1)
    return np.flatnonzero((disp * ex.point_mask).max(-1) > 1e-5)


def test_example_damages_exactly_one_gt_part(chair):
    ex = repair.make_repair_example(chair, 11, budgets=BUDGETS)
    assert ex.points.shape == (16, 64, 3) and ex.target.shape == (16, 64, 3)
    assert ex.part_mask.sum() == chair.num_parts
    assert len(_moved_segments(ex)) == 1
    k = _moved_segments(ex)[0]
    # The moved segment is a rigid copy of its target: Kabsch explains it exactly.
    t, q = geometry.kabsch(ex.points[k], ex.target[k], ex.point_mask[k])
    rep = geometry.apply_pose_about(ex.points[k], ex.centers[k], t, q)
    np.testing.assert_allclose(
        np.asarray(rep)[ex.point_mask[k]], ex.target[k][ex.point_mask[k]], atol=1e-4
    )
    again = repair.make_repair_example(chair, 11, budgets=BUDGETS)
    np.testing.assert_array_equal(again.points, ex.points)


def test_one_part_object_is_an_error(chair):
    lone = objects.PartedObject("chair", ("seat",), (chair.meshes[0],), name="lone")
    with pytest.raises(ValueError, match="lone: one part"):
        repair.make_repair_example(lone, 0, budgets=BUDGETS)


def test_coacd_example_has_targets_for_every_point(chair):
    ex = repair.make_repair_example(chair, 5, budgets=BUDGETS, segmentation="coacd")
    assert ex.part_mask.sum() >= 2
    assert np.all(np.isfinite(ex.target))
    assert len(_moved_segments(ex)) >= 1


def test_sampler_is_a_function_of_the_step(stored):
    sampler = repair.DamageSampler(stored, batch_size=3, seed=1, damage=DamageConfig())
    a, b, c = sampler(5), sampler(5), sampler(6)
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)
    assert a.points.shape == (3, 16, 64, 3)
    for i in range(3):
        ex = repair.RepairBatch(*(f[i] for f in a))
        assert len(_moved_segments(ex)) == 1
        np.testing.assert_array_equal(ex.adjacency, ex.adjacency.T)
        assert not ex.adjacency.diagonal().any()


def test_sampler_extra_damage_moves_more_parts(stored):
    one = repair.DamageSampler(stored, 6, 2, DamageConfig(mode="translate"))(0)
    every = repair.DamageSampler(stored, 6, 2, DamageConfig(mode="translate"), extra_damage=1.0)(0)
    for i in range(6):
        ex = repair.RepairBatch(*(f[i] for f in every))
        # every ground-truth part moved: every real segment has displaced points
        assert len(_moved_segments(ex)) == int(ex.part_mask.sum())
        np.testing.assert_array_equal(ex.target, repair.RepairBatch(*(f[i] for f in one)).target)
    with pytest.raises(ValueError, match="extra_damage"):
        repair.DamageSampler(stored, 2, 0, DamageConfig(), extra_damage=1.5)


def _part_motion(x: np.ndarray, y: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    """``(angle in degrees, translation length)`` of the rigid motion ``x = R (y - c) + c + t``
    (``x``, ``y``: ``[N, 3]`` moved and undamaged points; ``c``: the rotation centre), by
    least squares (numpy SVD: an independent reference)."""
    xm, ym = x.mean(0), y.mean(0)
    u, _, vt = np.linalg.svd((x - xm).T @ (y - ym))
    r = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    t = xm - r @ (ym - c) - c
    angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
    return float(angle), float(np.linalg.norm(t))


def test_sampler_fine_damage_draws_residual_examples_within_their_bounds(stored):
    # Coarse damage is translation only (0.1-0.3, no turn); a fine example's parts are turned
    # 0-15 degrees and moved 0-0.075 about the part's cloud centroid, every damaged part alike.
    sampler = repair.DamageSampler(
        stored, 24, 4, DamageConfig(mode="translate"), extra_damage=0.5, fine_damage=0.5
    )
    batch = sampler(3)
    kinds = []
    for i in range(24):
        ex = repair.RepairBatch(*(f[i] for f in batch))
        k = int(np.flatnonzero((stored["points"] == ex.target).all(axis=(1, 2, 3)))[0])
        cloud, cloud_ids = stored["cloud"][k], stored["cloud_gt_ids"][k]
        motions = []
        for s in _moved_segments(ex):
            m = ex.point_mask[s]
            part = stored["part_gt_ids"][k][s][m][0]
            c = cloud[cloud_ids == part].mean(0)
            motions.append(_part_motion(ex.points[s][m], ex.target[s][m], c))
        fine = motions[0][1] < 0.1
        kinds.append(fine)
        for angle, length in motions:
            if fine:
                assert angle <= 15.0 + 0.05 and length <= 0.075 + 1e-4, (i, angle, length)
            else:
                assert angle < 0.05 and 0.1 - 1e-4 <= length <= 0.3 + 1e-4, (i, angle, length)
    assert 0 < sum(kinds) < 24  # both kinds are drawn
    with pytest.raises(ValueError, match="fine_damage"):
        repair.DamageSampler(stored, 2, 0, DamageConfig(), fine_damage=-0.1)


class _FixedPoses:
    """A stand-in model that returns given poses."""

    def __init__(self, t, q):
        self.t, self.q = t, q

    def apply(self, params, *args):
        return self.t, self.q


def test_loss_is_zero_at_the_true_poses_and_not_at_identity(stored):
    batch = repair.DamageSampler(stored, 2, 0, DamageConfig(min_translation=0.1))(0)
    pm = batch.point_mask & batch.part_mask[..., None]
    t, q = jax.jit(geometry.kabsch)(batch.points, batch.target, pm)
    t = jnp.where(batch.part_mask[..., None], t, 0.0)
    loss_fn = repair.repair_loss("chamfer", object_weight=1.0)
    # Jitted as in training; both pose sets have one shape: one compilation.
    loss_at = jax.jit(lambda t, q: loss_fn(_FixedPoses(t, q), None, batch, None))
    true_loss, _ = loss_at(t, q)
    ident = (jnp.zeros_like(t), jnp.tile(jnp.array([1.0, 0, 0, 0]), (*t.shape[:-1], 1)))
    id_loss, metrics = loss_at(*ident)
    assert float(true_loss) < 1e-6
    assert float(id_loss) > 1e-3
    assert set(metrics) == {"part_loss", "object_loss"}


def test_damaged_weight_weighs_the_damaged_segments(stored):
    """``damaged_weight`` finds the damaged segments from the pair itself (points against
    targets) and weighs their per-segment losses ``1 + damaged_weight`` in the mean."""
    from repair_jax.repair.loss import damaged_segments

    batch = repair.DamageSampler(stored, 2, 0, DamageConfig(), extra_damage=0.3)(0)
    found = np.asarray(damaged_segments(batch))
    moved = np.zeros_like(found)
    for b in range(2):
        ex = repair.RepairBatch(*(np.asarray(f)[b] for f in batch))
        moved[b, _moved_segments(ex)] = True
    np.testing.assert_array_equal(found, moved)
    assert found.sum() >= 2 and (batch.part_mask & ~found).sum() >= 2
    t = jnp.zeros(batch.centers.shape)
    q = jnp.tile(jnp.array([1.0, 0, 0, 0]), (*t.shape[:-1], 1))
    pm = batch.point_mask & batch.part_mask[..., None]
    per_part = np.nan_to_num(
        np.asarray(losses.chamfer_distance_batched(batch.points, batch.target, pm, pm))
    )
    real = np.asarray(batch.part_mask)
    for w in (0.0, 3.0):
        loss_fn = repair.repair_loss("chamfer", damaged_weight=w)
        loss, _ = loss_fn(_FixedPoses(t, q), None, batch, None)
        weights = real * (1.0 + w * found)
        expected = (per_part * weights).sum() / weights.sum()
        np.testing.assert_allclose(float(loss), expected, rtol=1e-5)
    # Undamaged segments have zero loss at identity: weighting the damaged ones raises the mean.
    plain, _ = repair.repair_loss("chamfer")(_FixedPoses(t, q), None, batch, None)
    assert float(loss) > 1.5 * float(plain)


@pytest.mark.slow
def test_short_training_lowers_the_loss(stored):
    sampler = repair.DamageSampler(stored, 4, 0, DamageConfig(mode="translate"))
    model = PartGraphPose(**SMALL)
    params = model.init(jax.random.key(0), *repair.model_inputs(sampler(0)))
    opt = optax.adam(3e-3)
    step = make_train_step(model, repair.repair_loss("chamfer"), opt)
    state = create_train_state(params, opt)
    fixed = sampler(0)
    losses = []
    for _ in range(30):
        state, m = step(state, fixed, jax.random.key(0))
        losses.append(float(m["loss"]))
    assert losses[-1] < 0.5 * losses[0], losses


def test_evaluate_identity_baseline(stored):
    from repair_jax.nn.part_graph import identity_poses

    batch = repair.DamageSampler(stored, 5, 0, DamageConfig())(0)
    seen = []

    def predict(chunk):
        seen.append(chunk.points.shape[0])
        return identity_poses(jnp.asarray(chunk.part_mask))

    out = repair.evaluate(predict, batch, 2)
    assert out["count"] == 5 and seen == [2, 2, 2]  # the last chunk is padded, not shorter
    np.testing.assert_allclose(out["cd_after"], out["cd_before"], rtol=1e-6)
    assert out["untouched_success"] == 1.0 and out["untouched_displacement"] < 1e-6


def _rigid(points, center, t, q):
    from repair_jax import geometry

    return geometry.apply_pose_about(jnp.asarray(points), jnp.asarray(center), t, q)


def test_keep_one_motion_keeps_the_largest_rigid_motion_only():
    from repair_jax import geometry

    rng = np.random.default_rng(0)
    p, n = 5, 20
    pts = rng.normal(size=(p, n, 3)).astype(np.float32) + np.arange(p)[:, None, None] * 2.0
    pmask = np.ones((p, n), bool)
    part_mask = np.array([1, 1, 1, 1, 0], bool)
    centers = pts.mean(1)
    t = np.zeros((p, 3), np.float32)
    q = np.tile(np.float32([1, 0, 0, 0]), (p, 1))
    # Part 1 is moved by a big rigid motion; part 2 is a second segment of the same rigid body
    # (its pose about its own centre expresses the same world motion); parts 0 and 3 jitter.
    q_big = np.asarray(geometry.quat_normalize(jnp.float32([0.9, 0.3, -0.2, 0.1])))
    t_big = np.float32([0.4, -0.3, 0.2])
    q[1], t[1] = q_big, t_big
    world = lambda x: _rigid(x, centers[1], t_big, q_big)  # noqa: E731
    q[2] = q_big
    t[2] = np.asarray(world(centers[2][None])[0]) - centers[2]
    t[0], t[3] = 0.01, -0.02
    keep_one = jax.jit(repair.keep_one_motion)  # as the predictor runs it: one compilation
    t_out, q_out = keep_one(
        jnp.asarray(pts), pmask, part_mask, jnp.asarray(centers), jnp.asarray(t), jnp.asarray(q)
    )
    t_out, q_out = np.asarray(t_out), np.asarray(q_out)
    np.testing.assert_allclose(t_out[[1, 2]], t[[1, 2]], atol=1e-6)
    np.testing.assert_allclose(q_out[[1, 2]], q[[1, 2]], atol=1e-6)
    np.testing.assert_array_equal(t_out[[0, 3, 4]], 0.0)
    np.testing.assert_array_equal(q_out[[0, 3, 4]], np.tile([1, 0, 0, 0], (3, 1)))
    # A padded part that the model (wrongly) moves a lot is never the "top" motion.
    t_pad = t.copy()
    t_pad[4] = 10.0
    t2, _ = keep_one(
        jnp.asarray(pts), pmask, part_mask, jnp.asarray(centers), jnp.asarray(t_pad), jnp.asarray(q)
    )
    np.testing.assert_allclose(np.asarray(t2)[1], t_big, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(t2)[4], 0.0)
