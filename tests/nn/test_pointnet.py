"""Tests of repair_jax.models: shapes, identity at init, masks, jit, permutation invariance."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax.geometry import (
    apply_pose,
    box_symmetries,
    quat_to_matrix,
    random_quaternion,
    symmetric_quat_angle,
)
from repair_jax.nn.pointnet import (
    HYPOTHESIS_ROTATIONS,
    PointNet,
    PointNetPose,
    dense_max_pool,
    masked_centroid,
)

SMALL = dict(feature_dim=32, backbone=(8, 16), hidden=(16,))


def _points(shape, seed=0):
    """``[*shape, 3] float32`` normal draws (numpy: no random-number kernel to compile)."""
    return jnp.asarray(np.random.default_rng(seed).standard_normal((*shape, 3), np.float32))


# Every init goes through one input shape (the weights do not depend on the batch or point
# counts), so each model setting compiles its init once for the whole module.
X0 = np.random.default_rng(0).standard_normal((2, 9, 3), np.float32)  # numpy: no backend at import


@pytest.mark.parametrize("rotation", ["quat", "6d"])
@pytest.mark.parametrize("mode", ["absolute", "centroid"])
def test_shapes_and_unit_quaternion(jit_apply, init_params, rotation, mode):
    x = _points((2, 3, 7))  # [B, P, N, 3]: arbitrary leading dims
    model = PointNetPose(rotation=rotation, translation_mode=mode, **SMALL)
    params = init_params(model, X0)
    t, q = jit_apply(model)(params, x)
    assert t.shape == (2, 3, 3) and q.shape == (2, 3, 4)
    np.testing.assert_allclose(jnp.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
    feat = PointNet(features=(8, 16))
    f = jit_apply(feat)(init_params(feat, X0), x)
    assert f.shape == (2, 3, 16)


@pytest.mark.parametrize("rotation", ["quat", "6d"])
def test_identity_at_init_for_any_input(jit_apply, init_params, rotation):
    model = PointNetPose(rotation=rotation, **SMALL)
    params = init_params(model, X0)
    for seed in range(3):
        t, q = jit_apply(model)(params, 5.0 * _points((4, 9), seed))
        np.testing.assert_allclose(t, 0.0, atol=1e-7)
        np.testing.assert_allclose(q, jnp.tile(jnp.array([1.0, 0, 0, 0]), (4, 1)), atol=1e-6)


def test_centroid_mode_at_init_is_centroid_minus_rotated_reference_centroid(jit_apply, init_params):
    model = PointNetPose(rotation="6d", translation_mode="centroid", **SMALL)
    x = _points((3, 10)) + jnp.array([1.0, -2.0, 0.5])
    mask = jnp.arange(10)[None, :] < jnp.array([[10], [4], [7]])
    params = init_params(model, X0)
    ref_c = jnp.array([0.1, 0.2, -0.3])
    t, q = jit_apply(model)(params, x, mask, ref_c)
    expected = masked_centroid(x, mask) - ref_c  # R = identity at init
    np.testing.assert_allclose(t, expected, atol=1e-6)
    # Padded points are excluded from the centroid.
    np.testing.assert_allclose(t[1], x[1, :4].mean(0) - ref_c, atol=1e-6)


def test_padded_equals_unpadded_even_with_nan_garbage(jit_apply, init_params):
    net = PointNet(features=(8, 16, 32))
    x = _points((2, 12))
    params = init_params(net, X0, seed=1)
    garbage = jnp.concatenate([x, jnp.full((2, 5, 3), jnp.nan)], axis=1)
    garbage = garbage.at[1, 12:].set(1e6)
    mask = jnp.arange(17)[None] < 12
    mask = jnp.broadcast_to(mask, (2, 17))
    np.testing.assert_allclose(
        jit_apply(net)(params, garbage, mask), jit_apply(net)(params, x), atol=1e-6
    )

    # Gradients with respect to the parameters are finite and equal too.
    def loss(p, pts, m):
        return jnp.sum(net.apply(p, pts, m) ** 2)

    grad = jax.jit(jax.grad(loss))  # as in training: one compilation per shape
    g1 = grad(params, garbage, mask)
    g2 = grad(params, x, None)
    for a, b in zip(jax.tree.leaves(g1), jax.tree.leaves(g2), strict=True):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_fully_masked_row_gives_zero_feature_and_finite_grad(jit_apply, init_params):
    net = PointNet(features=(8, 16))
    x = _points((2, 6))
    mask = jnp.array([[True] * 6, [False] * 6])
    params = init_params(net, X0)
    f = jit_apply(net)(params, x, mask)
    np.testing.assert_array_equal(f[1], 0.0)
    assert np.all(np.isfinite(f))
    g = jax.grad(lambda p: jnp.sum(jit_apply(net)(p, x, mask)))(params)
    assert all(np.all(np.isfinite(v)) for v in jax.tree.leaves(g))


def test_jit_equals_no_jit_and_permutation_invariance(jit_apply, init_params):
    model = PointNetPose(rotation="6d", translation_mode="centroid", **SMALL)
    x = _points((3, 20))
    params = init_params(model, X0)
    # Move the output away from the identity so the test is not trivially satisfied.
    params = jax.tree.map(  # numpy: no kernel to compile per weight shape
        lambda v: (
            v + np.float32(0.1) * np.cos(np.arange(v.size, dtype=np.float32)).reshape(v.shape)
        ),
        params,
    )
    eager = model.apply(params, x)
    jitted = jax.jit(model.apply)(params, x)
    for a, b in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert float(jnp.abs(eager[0]).max()) > 1e-3  # non-trivial output
    perm = np.random.default_rng(3).permutation(20)
    permuted = jit_apply(model)(params, x[:, perm])
    for a, b in zip(eager, permuted, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_dense_max_pool_matches_dense_reference_value_and_gradient():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.standard_normal((3, 9, 4), np.float32))
    w = jnp.asarray(rng.standard_normal((4, 5), np.float32))
    mask = jnp.array([[1] * 5 + [0] * 4, [1] * 9, [0] * 9], bool)
    g = jnp.asarray(rng.standard_normal((3, 5), np.float32))
    valid = mask.any(1)[:, None]

    def ref(x, w):
        y = jnp.where(mask[..., None], x @ w, -jnp.inf).max(1)
        return jnp.sum(jnp.where(valid, y, 0.0) * g)

    def ours(x, w):
        return jnp.sum(jnp.where(valid, dense_max_pool(x, w, mask), 0.0) * g)

    np.testing.assert_allclose(jax.jit(ours)(x, w), jax.jit(ref)(x, w), rtol=1e-6)
    grads = [jax.jit(jax.grad(f, (0, 1)))(x, w) for f in (ours, ref)]
    for a, b in zip(*grads, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_dense_max_pool_several_rows_per_step_equals_one_row_per_step(monkeypatch):
    """Rows of 256 points go 4 per loop step (7 rows: a remainder step too, one row empty);
    values and gradients are bit-identical to one row per step, with and without jit."""
    from repair_jax.nn import pointnet as models

    rng = np.random.default_rng(0)
    x = jnp.asarray(np.maximum(rng.standard_normal((7, 256, 16), np.float32), 0))  # relu'd
    w = jnp.asarray(rng.standard_normal((16, 32), np.float32))
    mask = jnp.asarray(rng.random((7, 256)) > 0.3)
    mask = mask.at[3].set(False)
    valid = mask.any(1)[:, None]

    def loss(x, w):
        return jnp.sum(jnp.where(valid, dense_max_pool(x, w, mask), 0.0) ** 2)

    def run(points_per_step, jit):
        monkeypatch.setattr(models, "POOL_POINTS_PER_STEP", points_per_step)
        f = jax.jit(dense_max_pool) if jit else dense_max_pool
        g = jax.jit(jax.grad(loss, (0, 1))) if jit else jax.grad(loss, (0, 1))
        return [np.asarray(a) for a in (f(x, w, mask), *g(x, w))]

    default = models.POOL_POINTS_PER_STEP
    assert default // 256 > 1  # the default does take several rows per step here
    one = run(1, jit=False)
    assert np.all(np.isneginf(one[0][3])) and np.all(np.isfinite(one[0][valid[:, 0]]))
    for jit in (False, True):
        for a, b in zip(run(default, jit), one, strict=True):
            np.testing.assert_array_equal(a, b)


def test_rotation_6d_head_can_represent_a_given_pose(jit_apply, init_params):
    # Setting the 6D head's bias to a rotation's first two columns outputs that rotation.
    model = PointNetPose(rotation="6d", **SMALL)
    x = _points((1, 8))
    params = init_params(model, X0)
    q_true = random_quaternion(jax.random.PRNGKey(5))
    r = quat_to_matrix(q_true)
    bias = jnp.concatenate([r[:, 0], r[:, 1]])
    params = jax.tree_util.tree_map_with_path(
        lambda path, v: (
            bias
            if "rotation_head" in str(path) and "out" in str(path) and "bias" in str(path)
            else v
        ),
        params,
    )
    _, q = jit_apply(model)(params, x)
    p = _points((5,), 9)
    np.testing.assert_allclose(apply_pose(p, jnp.zeros(3), q[0]), p @ r.T, atol=1e-5)


def test_bad_shapes_raise_clear_errors():
    net = PointNet(features=(8,))
    with pytest.raises(ValueError, match=r"\[\.\.\., N, 3\]"):
        net.init(jax.random.PRNGKey(0), jnp.zeros((4, 2)))
    with pytest.raises(ValueError, match="mask must have shape"):
        net.init(jax.random.PRNGKey(0), jnp.zeros((2, 4, 3)), jnp.ones((2, 5), bool))
    with pytest.raises(ValueError, match="rotation"):
        PointNetPose(rotation="euler").init(jax.random.PRNGKey(0), jnp.zeros((1, 4, 3)))


@pytest.mark.parametrize("rotation", ["quat", "6d"])
def test_multi_hypothesis_head_starts_at_distinct_box_cosets(jit_apply, init_params, rotation):
    k = len(HYPOTHESIS_ROTATIONS)
    model = PointNetPose(rotation=rotation, translation_mode="centroid", hypotheses=k, **SMALL)
    x = _points((2, 3, 9)) + 1.0  # [B, P, N, 3]
    mask = jnp.arange(9) < 6
    mask = jnp.broadcast_to(mask, (2, 3, 9))
    params = init_params(model, X0)
    t, q = jit_apply(model)(params, x, mask)
    assert t.shape == (2, 3, k, 3) and q.shape == (2, 3, k, 4)
    # At init: the listed rotations (up to sign) and the input's masked centroid.
    expected = jnp.asarray(HYPOTHESIS_ROTATIONS)
    dots = jnp.abs(jnp.sum(q * expected, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-5)
    np.testing.assert_allclose(
        t, jnp.broadcast_to(masked_centroid(x, mask)[..., None, :], t.shape), atol=1e-6
    )
    # Spread out: no two initial hypotheses coincide modulo the box's symmetries.
    h = expected
    ang = symmetric_quat_angle(h[:, None, :], h[None, :, :], box_symmetries())
    off = ang[~np.eye(k, dtype=bool)]
    assert float(jnp.min(off)) > 1.0  # radians; distinct cosets are >= 90 deg apart


def test_multi_hypothesis_centroid_mode_uses_each_hypothesis_rotation(jit_apply, init_params):
    model = PointNetPose(rotation="6d", translation_mode="centroid", hypotheses=3, **SMALL)
    x = _points((2, 8))
    params = init_params(model, X0)
    ref_c = jnp.array([0.3, -0.1, 0.2])
    t, q = jit_apply(model)(params, x, None, ref_c)
    r = quat_to_matrix(q)  # [2, 3, 3, 3]
    expected = x.mean(-2)[:, None, :] - jnp.einsum("bkij,j->bki", r, ref_c)
    np.testing.assert_allclose(t, expected, atol=1e-5)


@pytest.mark.parametrize("k", [0, 7, 2.0])
def test_bad_hypothesis_count_raises(k):
    model = PointNetPose(hypotheses=k, **SMALL)
    with pytest.raises(ValueError, match="hypotheses must be"):
        model.init(jax.random.PRNGKey(0), _points((1, 4)))
