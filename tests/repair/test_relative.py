"""The one-motion prior relative to the rest (``relative_to_rest``, ``one_motion="relative"``).

Tolerances: every check compares float32 point clouds of coordinates at most about 12 in size.
The rest's motion is recovered by an SVD of a 3x3 cross-covariance of well-spread points (its
relative error a few float32 epsilons, 1e-7, over the matrix's condition number, here under 10),
so a recovered point is off by well under 1e-4; a wrong composition is off by the motions
themselves, 0.2 or more. ``atol=1e-3`` separates the two on any x86-64 machine. Padded against
unpadded and jit against no jit compute the same terms (masked slots weigh exactly 0), in
another summation order at most: float32 rounding, 1e-7 relative on values under 12, so 1e-5.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import checkpoint as ckpt
from repair_jax import geometry, repair
from repair_jax.parts import Budgets
from repair_jax.repair import inference
from repair_jax.repair.evaluate import relative_to_rest

ATOL = 1e-3
IDENTITY = np.float32([1, 0, 0, 0])


def _apply(points, center, t, q):
    return np.asarray(
        geometry.apply_pose_about(
            jnp.asarray(points), jnp.asarray(center), jnp.asarray(t), jnp.asarray(q)
        )
    )


def _world_pose(center, rotation_q, translation, pivot):
    """The pose about ``center`` of the world map ``x -> R (x - pivot) + pivot + translation``."""
    moved = _apply(center[None], pivot, translation, rotation_q)[0]
    return (moved - center).astype(np.float32), rotation_q


@pytest.fixture(scope="module")
def scene():
    """Five segments of 40 points (segment 4 padding), their centres, and a common motion ``G``
    of the rest."""
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 40, 3)).astype(np.float32) + np.arange(5)[:, None, None] * 2.0
    part_mask = np.array([1, 1, 1, 1, 0], bool)
    point_mask = np.ones((5, 40), bool)
    centers = pts.mean(1)
    g_q = np.asarray(geometry.quat_normalize(jnp.float32([0.98, 0.05, -0.1, 0.15])))
    g_t = np.float32([0.2, -0.1, 0.3])
    return pts, point_mask, part_mask, centers, (g_q, g_t, pts[:4].reshape(-1, 3).mean(0))


def test_the_kept_motion_is_taken_relative_to_the_rest(scene):
    pts, pm, km, c, (g_q, g_t, pivot) = scene
    t = np.zeros((5, 3), np.float32)
    q = np.tile(IDENTITY, (5, 1))
    for i in (0, 2, 3):  # the rest moves as one rigid body by G
        t[i], q[i] = _world_pose(c[i], g_q, g_t, pivot)
    # Segment 1 (the one moved most) by its own, larger motion P.
    p_q = np.asarray(geometry.quat_normalize(jnp.float32([0.8, 0.4, 0.3, -0.3])))
    t[1], q[1] = np.float32([1.5, 0.5, -0.8]), p_q
    rt, rq = jax.jit(relative_to_rest)(pts, pm, km, c, t, q)
    rt, rq = np.asarray(rt), np.asarray(rq)
    # The rest is left where it is; segment 1 moved by G^-1 P.
    for i in (0, 2, 3):
        np.testing.assert_allclose(_apply(pts[i], c[i], rt[i], rq[i]), pts[i], atol=ATOL)
    p_of_x = _apply(pts[1], c[1], t[1], q[1])
    g_inv = np.asarray(geometry.quat_conjugate(jnp.asarray(g_q)))
    want = _apply(p_of_x - pivot - g_t, np.zeros(3, np.float32), np.zeros(3), g_inv) + pivot
    np.testing.assert_allclose(_apply(pts[1], c[1], rt[1], rq[1]), want, atol=ATOL)
    assert np.abs(want - p_of_x).max() > 0.2  # the test can tell the two apart
    assert np.all(np.isfinite(rt)) and np.all(np.isfinite(rq))
    np.testing.assert_allclose(np.linalg.norm(rq, axis=-1), 1.0, atol=1e-5)


def test_a_repair_spread_over_two_parts_goes_to_the_kept_one():
    """A two-part object whose model moved each part half way, in opposite directions: the
    prior alone keeps half the repair; relative to the rest it keeps all of it."""
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(2, 60, 3)).astype(np.float32) * np.float32([0.3, 0.3, 0.5])
    pts[1] *= 0.3
    pts[1] += np.float32([0.6, 0.0, 0.2])
    pm, km, c = np.ones((2, 60), bool), np.ones(2, bool), pts.mean(1)
    d = np.float32([0.0, 0.4, -0.2])  # the true repair: the body (segment 0) by d
    t = np.stack([d * 0.6, -d * 0.4]).astype(np.float32)  # spread, the body's share larger
    q = np.tile(IDENTITY, (2, 1))
    own_t, _ = repair.keep_one_motion(pts, pm, km, c, t, q)
    np.testing.assert_allclose(np.asarray(own_t)[0], 0.6 * d, atol=1e-6)
    rel = relative_to_rest(pts, pm, km, c, t, q)
    kt, kq = (np.asarray(x) for x in repair.keep_one_motion(pts, pm, km, c, *rel))
    np.testing.assert_allclose(kt[0], d, atol=ATOL)
    np.testing.assert_allclose(kt[1], 0.0, atol=0.0)
    np.testing.assert_allclose(kq, np.tile(IDENTITY, (2, 1)), atol=ATOL)


def test_an_object_with_no_rest_keeps_its_poses(scene):
    pts, pm, _, c, _ = scene
    km = np.array([0, 1, 0, 0, 0], bool)  # one real segment: nothing to be relative to
    t = np.tile(np.float32([0.3, 0.0, 0.0]), (5, 1))
    q = np.tile(IDENTITY, (5, 1))
    rt, rq = relative_to_rest(pts, pm, km, c, t, q)
    np.testing.assert_array_equal(np.asarray(rt), t)
    np.testing.assert_array_equal(np.asarray(rq), q)


def test_batched_like_one_by_one(scene):
    pts, pm, km, c, _ = scene
    rng = np.random.default_rng(2)
    t = rng.normal(size=(3, 5, 3)).astype(np.float32) * 0.2
    q = np.asarray(geometry.quat_normalize(jnp.asarray(rng.normal(size=(3, 5, 4)), jnp.float32)))
    stack = lambda a: np.broadcast_to(a, (3, *a.shape))  # noqa: E731
    bt, bq = relative_to_rest(stack(pts), stack(pm), stack(km), stack(c), t, q)
    for b in range(3):
        ot, oq = relative_to_rest(pts, pm, km, c, t[b], q[b])
        np.testing.assert_allclose(np.asarray(bt)[b], np.asarray(ot), atol=1e-5)
        np.testing.assert_allclose(np.asarray(bq)[b], np.asarray(oq), atol=1e-5)


def _poses(seed):
    rng = np.random.default_rng(seed)
    t = rng.normal(size=(5, 3)).astype(np.float32) * 0.2
    t[1] += np.float32([1.0, 0.5, 0.0])  # segment 1 moved most: the kept one
    q = np.asarray(geometry.quat_normalize(jnp.asarray(rng.normal(size=(5, 4)), jnp.float32)))
    return t, q


def test_padding_changes_nothing(scene):
    """More point slots and part slots, filled with garbage and masked out, give the same poses
    of the real segments."""
    pts, pm, km, c, _ = scene
    t, q = _poses(3)
    rng = np.random.default_rng(4)
    big = rng.normal(size=(7, 56, 3)).astype(np.float32) * 50.0
    big[:5, :40] = pts
    big_pm = np.zeros((7, 56), bool)
    big_pm[:5, :40] = pm
    big_km = np.zeros(7, bool)
    big_km[:5] = km
    big_c = np.concatenate([c, rng.normal(size=(2, 3)).astype(np.float32)])
    big_t = np.concatenate([t, rng.normal(size=(2, 3)).astype(np.float32) * 9.0])
    big_q = np.concatenate([q, np.tile(np.float32([0.0, 1.0, 0.0, 0.0]), (2, 1))])
    rt, rq = relative_to_rest(pts, pm, km, c, t, q)
    bt, bq = relative_to_rest(big, big_pm, big_km, big_c, big_t, big_q)
    real = np.flatnonzero(km)
    np.testing.assert_allclose(np.asarray(bt)[real], np.asarray(rt)[real], atol=1e-5)
    np.testing.assert_allclose(np.asarray(bq)[real], np.asarray(rq)[real], atol=1e-5)


def test_jit_matches_no_jit(scene):
    pts, pm, km, c, _ = scene
    t, q = _poses(5)
    jt, jq = relative_to_rest(pts, pm, km, c, t, q)
    with jax.disable_jit():
        nt, nq = relative_to_rest(pts, pm, km, c, t, q)
    np.testing.assert_allclose(np.asarray(jt), np.asarray(nt), atol=1e-5)
    np.testing.assert_allclose(np.asarray(jq), np.asarray(nq), atol=1e-5)


BUDGETS = Budgets(num_points=256, max_parts=8, points_per_part=32)
SPEC = {
    "class": "PartGraphPose",
    "kwargs": {"feature_dim": 8, "backbone": [8], "node_dim": 8, "hidden": [8]},
}


def test_the_repairer_resolves_and_checks_the_choice():
    model = ckpt.build_model(SPEC)
    params = jax.jit(model.init)(jax.random.key(0), *ckpt.example_inputs(BUDGETS))
    make = lambda **kw: inference.Repairer(model, params, BUDGETS, **kw)  # noqa: E731
    assert make().one_motion == "own"
    recorded = {"inference": {"one_motion": "relative"}}
    assert make(config=recorded).one_motion == "relative"
    assert make(config=recorded, one_motion="own").one_motion == "own"
    with pytest.raises(ValueError, match="one_motion"):
        make(one_motion="rest")
    with pytest.raises(ValueError, match="one_motion"):
        make(config={"inference": {"one_motion": 3}})
