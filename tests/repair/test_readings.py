"""The loss over a damaged cloud's readings (``repair_loss(either_reading_deg=)``)."""

import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import geometry, repair
from repair_jax.repair.loss import whole_motion_readings
from repair_jax.repair.prepare import RepairBatch

RNG = np.random.default_rng(0)
N = 32


class _FixedPoses:
    def __init__(self, t, q):
        self.t, self.q = t, q

    def apply(self, params, *args):
        return self.t, self.q


def _two_parts(motion_q, motion_t, moved=0, pad=1):
    """A body and a handle (one padded slot after them), part ``moved`` moved by
    ``(motion_t, motion_q)`` about its centroid: a ``RepairBatch`` of one object."""
    body = RNG.normal(size=(N, 3)).astype(np.float32) * [0.3, 0.3, 0.5]
    handle = (RNG.normal(size=(N, 3)) * 0.1 + [0.5, 0.0, 0.1]).astype(np.float32)
    target = np.stack([body, handle] + [np.zeros((N, 3), np.float32)] * pad)
    points = target.copy()
    c = target[moved].mean(0)
    points[moved] = np.asarray(
        geometry.apply_pose_about(target[moved], c, jnp.asarray(motion_t), jnp.asarray(motion_q))
    )
    p = target.shape[0]
    part_mask = np.arange(p) < 2
    point_mask = np.repeat(part_mask[:, None], N, 1)
    centers = points.mean(1)
    adj = np.zeros((p, p), bool)
    adj[0, 1] = adj[1, 0] = True
    return RepairBatch(points, target, point_mask, part_mask, centers, adj)


def _batch(*examples):
    return RepairBatch(*(np.stack(f) for f in zip(*examples, strict=True)))


def _quat(axis, deg):
    a = np.radians(deg) / 2
    return np.array([np.cos(a), *(np.sin(a) * np.asarray(axis, float))], np.float32)


def _identity(batch):
    t = jnp.zeros(batch.centers.shape)
    return t, jnp.tile(jnp.array([1.0, 0, 0, 0]), (*t.shape[:-1], 1))


def test_a_translated_part_gives_the_whole_moved_as_a_reading():
    translated = _two_parts(_quat([0, 0, 1], 0), [0.2, 0.0, 0.1])
    tilted = _two_parts(_quat([1, 0, 0], 20), [0.0, 0.0, 0.0])
    yawed = _two_parts(_quat([0, 0, 1], 30), [0.1, 0.0, 0.0], moved=1)
    batch = _batch(translated, tilted, yawed)
    targets, valid = whole_motion_readings(batch, 3.0)
    assert targets.shape == (2, *batch.target.shape)
    # Reading 0 is the segment displaced most: the damaged one. Its targets are its points.
    np.testing.assert_array_equal(np.asarray(valid[0]), [True, False, True])
    assert not np.asarray(valid[1]).any()  # the other segment is not damaged
    for i, k in ((0, 0), (2, 1)):
        np.testing.assert_allclose(targets[0, i, k], batch.points[i, k], atol=1e-5)
        # Every other segment moves with the damage: the same shape up to a rigid motion.
        other = 1 - k
        d = np.linalg.norm(np.asarray(targets[0, i, other]) - batch.target[i, other], axis=-1)
        assert d.min() > 0.05


def test_the_loss_takes_the_least_reading_where_the_up_axis_stays():
    # The body translated: leaving it and moving the handle with it is as good a repair.
    batch = _batch(_two_parts(_quat([0, 0, 1], 0), [0.2, 0.0, 0.1]))
    targets, _ = whole_motion_readings(batch, 3.0)
    pm = batch.point_mask & batch.part_mask[..., None]
    t, q = geometry.kabsch(batch.points, targets[0], pm)  # the handle moved, the body left
    t = jnp.where(batch.part_mask[..., None], t, 0.0)
    # The object term takes the example's reading too (a loss against the undamaged object
    # alone would still ask for the hedge).
    plain = repair.repair_loss("chamfer", object_weight=1.0)
    either = repair.repair_loss("chamfer", object_weight=1.0, either_reading_deg=3.0)
    loss_plain, _ = plain(_FixedPoses(t, q), None, batch, None)
    loss_either, metrics = either(_FixedPoses(t, q), None, batch, None)
    assert float(loss_plain) > 1e-3
    assert float(loss_either) < 1e-6 and float(metrics["object_loss"]) < 1e-6
    assert float(metrics["other_reading"]) == 1.0
    # At identity the undamaged reading and the other are both off: the least is taken, and
    # never more than the plain loss.
    ident = _identity(batch)
    a, _ = plain(_FixedPoses(*ident), None, batch, None)
    b, _ = either(_FixedPoses(*ident), None, batch, None)
    assert 0 < float(b) <= float(a)


def test_a_tilting_damage_keeps_one_reading():
    # The body turned 20 degrees about x: the other reading's mug would stand tilted.
    batch = _batch(_two_parts(_quat([1, 0, 0], 20), [0.0, 0.0, 0.0]))
    targets, valid = whole_motion_readings(batch, 3.0)
    assert not np.asarray(valid).any()
    pm = batch.point_mask & batch.part_mask[..., None]
    t, q = geometry.kabsch(batch.points, targets[0], pm)
    t = jnp.where(batch.part_mask[..., None], t, 0.0)
    plain, _ = repair.repair_loss("chamfer")(_FixedPoses(t, q), None, batch, None)
    either, _ = repair.repair_loss("chamfer", either_reading_deg=3.0)(
        _FixedPoses(t, q), None, batch, None
    )
    np.testing.assert_allclose(float(either), float(plain), rtol=1e-6)
    # With a wider threshold the tilt is allowed and the reading taken.
    wide, _ = repair.repair_loss("chamfer", either_reading_deg=30.0)(
        _FixedPoses(t, q), None, batch, None
    )
    assert float(wide) < 1e-6 < float(plain)


def test_either_reading_is_checked():
    with pytest.raises(ValueError, match="either_reading_deg must be in"):
        repair.repair_loss("chamfer", either_reading_deg=95.0)
    with pytest.raises(ValueError, match="exclude each other"):
        repair.repair_loss("chamfer", either_reading_deg=3.0, damaged_weight=1.0)


def test_each_example_takes_its_own_reading():
    """Per example, not over the batch: of two translated-body mugs, one repaired by the other
    reading and one at the true poses, both have zero loss; a non-rigid damage (the body's
    points jittered) offers no reading."""
    a = _two_parts(_quat([0, 0, 1], 0), [0.2, 0.0, 0.1])
    b = _two_parts(_quat([0, 0, 1], 0), [-0.1, 0.15, 0.0])
    batch = _batch(a, b)
    targets, valid = whole_motion_readings(batch, 3.0)
    np.testing.assert_array_equal(np.asarray(valid[0]), [True, True])
    pm = batch.point_mask & batch.part_mask[..., None]
    other = geometry.kabsch(batch.points[:1], targets[0, :1], pm[:1])
    true = geometry.kabsch(batch.points[1:], batch.target[1:], pm[1:])
    t = jnp.where(batch.part_mask[..., None], jnp.concatenate([other[0], true[0]]), 0.0)
    q = jnp.concatenate([other[1], true[1]])
    either = repair.repair_loss("chamfer", object_weight=1.0, either_reading_deg=3.0)
    loss, metrics = either(_FixedPoses(t, q), None, batch, None)
    assert float(loss) < 1e-6 and float(metrics["other_reading"]) == 0.5
    plain, _ = repair.repair_loss("chamfer", object_weight=1.0)(
        _FixedPoses(t, q), None, batch, None
    )
    assert float(plain) > 1e-3  # the first example is off by the plain reading
    jittered = _two_parts(_quat([0, 0, 1], 0), [0.2, 0.0, 0.1])
    jittered.points[0] += RNG.normal(0, 0.01, jittered.points[0].shape).astype(np.float32)
    _, valid = whole_motion_readings(_batch(jittered), 3.0)
    assert not np.asarray(valid).any()


def test_padding_and_jit_change_nothing():
    """The readings and the loss over them are the same with one or three padded segments
    (pad slots hold zeros and are masked), and jitted as training runs them."""
    import jax

    motion = (_quat([0, 0, 1], 10), [0.2, 0.0, 0.1])
    state = RNG.bit_generator.state
    small = _batch(_two_parts(*motion, pad=1))
    RNG.bit_generator.state = state  # the same random mug again, with more padding
    large = _batch(_two_parts(*motion, pad=3))
    np.testing.assert_array_equal(small.points[:, :2], large.points[:, :2])
    (ts, vs), (tl, vl) = whole_motion_readings(small, 3.0), whole_motion_readings(large, 3.0)
    np.testing.assert_array_equal(np.asarray(vs), np.asarray(vl))
    np.testing.assert_allclose(ts[:, :, :2], tl[:, :, :2], atol=1e-6)
    jt, jv = jax.jit(whole_motion_readings, static_argnums=1)(small, 3.0)
    np.testing.assert_array_equal(np.asarray(jv), np.asarray(vs))
    np.testing.assert_allclose(jt, ts, atol=1e-6)
    either = repair.repair_loss("chamfer", object_weight=1.0, either_reading_deg=3.0)
    values = []
    for batch in (small, large):
        ident = _FixedPoses(*_identity(batch))
        values.append(float(either(ident, None, batch, None)[0]))
        jitted = jax.jit(lambda b, m=ident: either(m, None, b, None)[0])
        np.testing.assert_allclose(float(jitted(batch)), values[-1], rtol=1e-6)
    np.testing.assert_allclose(values[0], values[1], rtol=1e-6)
