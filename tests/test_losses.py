"""Tests of repair_jax.losses: Chamfer and Sinkhorn EMD against brute-force references."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax import losses
from repair_jax.geometry import apply_pose, random_quaternion
from repair_jax.losses import SinkhornSettings


def _cloud(rng, n, offset=0.0, scale=1.0):
    return (rng.random((n, 3)) * scale + offset).astype(np.float32)


def _chamfer_ref(x, y):
    """Brute-force float64 Chamfer value and gradient (NN pairs fixed)."""
    x = x.astype(np.float64)
    y = y.astype(np.float64)
    d = ((x[:, None] - y[None]) ** 2).sum(-1)
    ix, iy = d.argmin(1), d.argmin(0)
    value = d.min(1).mean() + d.min(0).mean()
    gx = 2 * (x - y[ix]) / len(x)
    gy = 2 * (y - x[iy]) / len(y)
    np.add.at(gx, iy, -2 * (y - x[iy]) / len(y))
    np.add.at(gy, ix, -2 * (x - y[ix]) / len(x))
    return value, gx, gy


def _chamfer_l1_ref(x, y):
    """Brute-force float64 ``squared=False`` Chamfer value and gradient (NN pairs fixed)."""
    x = x.astype(np.float64)
    y = y.astype(np.float64)
    d = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1))
    ix, iy = d.argmin(1), d.argmin(0)
    value = d.min(1).mean() + d.min(0).mean()
    ux = (x - y[ix]) / d.min(1)[:, None]  # unit vectors from each point's neighbour
    uy = (y - x[iy]) / d.min(0)[:, None]
    gx, gy = ux / len(x), uy / len(y)
    np.add.at(gx, iy, -uy / len(y))
    np.add.at(gy, ix, -ux / len(x))
    return value, gx, gy


def _emd_ref_grad(x, y):
    """Gradient of the exact EMD (unique optimal assignment): unit vectors of matched pairs / N."""
    from scipy.optimize import linear_sum_assignment

    x = x.astype(np.float64)
    y = y.astype(np.float64)
    c = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1))
    r, k = linear_sum_assignment(c)
    diff = x[r] - y[k]
    unit = diff / np.linalg.norm(diff, axis=-1, keepdims=True)
    gx = np.zeros_like(x)
    gx[r] = unit / len(x)
    return gx


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="module")
def box_pair():
    import trimesh

    mesh = trimesh.creation.box(extents=[0.2, 0.4, 1.0])
    p, _ = trimesh.sample.sample_surface(mesh, 256, seed=0)
    p = jnp.asarray(p, jnp.float32)
    q = random_quaternion(jax.random.PRNGKey(1))
    moved = apply_pose(p, jnp.array([0.3, -0.2, 0.1]), q)
    return np.asarray(p), np.asarray(moved)


# ------------------------------------------------------------------------------- Chamfer


@pytest.mark.parametrize("n,m", [(1000, 777), (5, 3)])
def test_chamfer_matches_bruteforce(rng, n, m):
    # Offset far from the origin: the centring inside the NN search must keep selection exact.
    x, y = _cloud(rng, n, offset=50.0), _cloud(rng, m, offset=50.0)
    value, gx, gy = _chamfer_ref(x, y)
    ours = losses.chamfer_distance(x, y)
    assert ours.shape == ()
    np.testing.assert_allclose(float(ours), value, rtol=1e-4)
    g = jax.grad(losses.chamfer_distance, argnums=(0, 1))(x, y)
    np.testing.assert_allclose(np.asarray(g[0]), gx, atol=1e-6 * np.abs(gx).max() + 1e-7)
    np.testing.assert_allclose(np.asarray(g[1]), gy, atol=1e-6 * np.abs(gy).max() + 1e-7)


@pytest.mark.parametrize("n,m", [(1000, 777), (5, 3)])
def test_chamfer_l1_matches_bruteforce(n, m):
    rng = np.random.default_rng(11)  # its own draws: the module's rng feeds later tests
    x, y = _cloud(rng, n, offset=50.0), _cloud(rng, m, offset=50.0)
    value, gx, gy = _chamfer_l1_ref(x, y)
    f = lambda a, b: losses.chamfer_distance(a, b, squared=False)  # noqa: E731
    np.testing.assert_allclose(float(f(x, y)), value, rtol=1e-4)
    g = jax.grad(f, argnums=(0, 1))(x, y)
    np.testing.assert_allclose(np.asarray(g[0]), gx, atol=1e-4 * np.abs(gx).max())
    np.testing.assert_allclose(np.asarray(g[1]), gy, atol=1e-4 * np.abs(gy).max())
    # Linear in an offset, where the squared Chamfer is quadratic: a point and its copy shifted
    # by s cost 2 s (2 s^2 squared).
    s = 3.0
    shifted = x[:1] + np.float32([s, 0.0, 0.0])
    np.testing.assert_allclose(float(f(x[:1], shifted)), 2 * s, rtol=1e-5)
    sq = float(losses.chamfer_distance(x[:1], shifted))
    np.testing.assert_allclose(sq, 2 * s * s, rtol=1e-5)


def test_chamfer_l1_coincident_points_and_batched():
    rng = np.random.default_rng(12)
    x = _cloud(rng, 40)
    f = jax.value_and_grad(lambda a, b: losses.chamfer_distance(a, b, squared=False), (0, 1))
    v, (gx, gy) = f(x, x.copy())  # every pair at distance 0: the sqrt's gradient is guarded
    assert float(v) == 0.0 and np.all(np.isfinite(gx)) and np.all(np.isfinite(gy))
    xb = rng.random((3, 2, 30, 3), dtype=np.float32)
    yb = rng.random((3, 2, 20, 3), dtype=np.float32)
    xm, ym = rng.random((3, 2, 30)) < 0.8, rng.random((3, 2, 20)) < 0.8
    batched = jax.jit(losses.distance_fn("chamfer_l1"))(xb, yb, xm, ym)
    loop = [
        [
            losses.chamfer_distance(xb[b, p], yb[b, p], xm[b, p], ym[b, p], squared=False)
            for p in range(2)
        ]
        for b in range(3)
    ]
    np.testing.assert_allclose(np.asarray(batched), np.array(loop), rtol=1e-6)


def _check_padded_equals_unpadded(x, y, dist):
    """``dist`` (value and gradients) of ``x``, ``y`` equals that of the two padded with masked
    garbage (NaN included), and the padding gets a zero gradient."""
    garbage = np.full((37, 3), 1e6, np.float32)
    garbage[::2] = np.nan  # masked NaN padding must not leak
    xp, yp = np.concatenate([x, garbage]), np.concatenate([y, garbage[:20]])
    xm = np.arange(137) < 100
    ym = np.arange(100) < 80
    f = jax.value_and_grad(dist, argnums=(0, 1))
    (v, (gx, gy)), (vp, (gxp, gyp)) = f(x, y), f(xp, yp, xm, ym)
    np.testing.assert_allclose(float(vp), float(v), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(gxp[:100]), np.asarray(gx), rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(np.asarray(gyp[:80]), np.asarray(gy), rtol=1e-5, atol=1e-9)
    assert np.all(np.asarray(gxp[100:]) == 0) and np.all(np.asarray(gyp[80:]) == 0)


def test_chamfer_padded_equals_unpadded(rng):
    _check_padded_equals_unpadded(_cloud(rng, 100), _cloud(rng, 80), losses.chamfer_distance)


def test_chamfer_l1_padded_equals_unpadded():
    rng = np.random.default_rng(13)  # its own draws: the module's rng feeds later tests
    dist = functools.partial(losses.chamfer_distance, squared=False)
    _check_padded_equals_unpadded(_cloud(rng, 100), _cloud(rng, 80), dist)


def test_chamfer_central_difference():
    rng = np.random.default_rng(5)  # fixed draw: no NN pair switches within +-h
    x, y = _cloud(rng, 24), _cloud(rng, 17)
    v = rng.standard_normal(x.shape).astype(np.float32)
    g = np.asarray(jax.grad(losses.chamfer_distance)(x, y))
    h = 1e-3  # piecewise quadratic: central differences are exact while the NN pairs hold
    fd = (losses.chamfer_distance(x + h * v, y) - losses.chamfer_distance(x - h * v, y)) / (2 * h)
    np.testing.assert_allclose(float(fd), float(np.sum(g * v)), rtol=2e-3)


def test_chamfer_jit_batched_and_parts(rng):
    x = rng.random((3, 2, 64, 3), dtype=np.float32)
    y = rng.random((3, 2, 50, 3), dtype=np.float32)
    xm = rng.random((3, 2, 64)) < 0.8
    ym = rng.random((3, 2, 50)) < 0.8
    batched = jax.jit(losses.chamfer_distance_batched)(x, y, xm, ym)
    assert batched.shape == (3, 2)
    loop = np.array(
        [
            [losses.chamfer_distance(x[b, p], y[b, p], xm[b, p], ym[b, p]) for p in range(2)]
            for b in range(3)
        ]
    )
    np.testing.assert_allclose(np.asarray(batched), loop, rtol=1e-6)
    eager = losses.chamfer_distance_batched(x, y, xm, ym)
    np.testing.assert_allclose(np.asarray(eager), np.asarray(batched), rtol=1e-6)


def test_chamfer_fully_masked_is_zero(rng):
    x, y = _cloud(rng, 10), _cloud(rng, 12)
    none_x = np.zeros(10, bool)
    f = jax.value_and_grad(losses.chamfer_distance, argnums=(0, 1))
    v, (gx, gy) = f(x, y, none_x, None)
    assert float(v) == 0.0
    assert np.all(np.asarray(gx) == 0) and np.all(np.asarray(gy) == 0)


# ------------------------------------------------------------------------------- Sinkhorn


@pytest.mark.parametrize("kind", ["random", "box"])
def test_sinkhorn_close_to_exact(rng, box_pair, kind):
    x, y = (_cloud(rng, 256), _cloud(rng, 256)) if kind == "random" else box_pair
    exact = losses.exact_emd(x, y)
    value, info = jax.jit(losses.sinkhorn_emd_with_info)(x, y)
    assert abs(float(value) / exact - 1) < 0.01
    assert float(info["marginal_error"]) < 1e-2  # the plan is (nearly) feasible
    # An unconverged plan is reported as such.
    _, bad = losses.sinkhorn_emd_with_info(
        x, y, settings=SinkhornSettings(num_iters=3, num_stages=1, stage_iters=1)
    )
    assert float(bad["marginal_error"]) > 10 * float(info["marginal_error"])


def test_sinkhorn_gradient_is_exact_emd_gradient(rng):
    # Envelope theorem: the gradient of <P, C> with P fixed tends to the exact EMD gradient.
    x, y = _cloud(rng, 32), _cloud(rng, 32) + 0.3
    g = np.asarray(
        jax.grad(losses.sinkhorn_emd)(x, y, settings=SinkhornSettings(epsilon=1e-4, num_iters=400))
    )
    ref = _emd_ref_grad(x, y)
    assert np.linalg.norm(g - ref) < 0.05 * np.linalg.norm(ref)


def test_sinkhorn_gradient_matches_exact_emd_central_difference(rng):
    """The envelope-theorem gradient of the Sinkhorn EMD against central differences of the
    exact EMD, on a pair whose optimal bijection is unique and stable (each point's partner is
    its own shifted copy), where the exact EMD is differentiable."""
    x = _cloud(rng, 16)
    y = x + np.array([0.2, 0.0, 0.0], np.float32) + 0.01 * _cloud(rng, 16)
    g = np.asarray(jax.grad(losses.sinkhorn_emd)(x, y))
    h = 1e-4
    for _ in range(3):
        v = rng.standard_normal(x.shape)
        x64 = x.astype(np.float64)
        fd = (losses.exact_emd(x64 + h * v, y) - losses.exact_emd(x64 - h * v, y)) / (2 * h)
        np.testing.assert_allclose(float(np.sum(g * v)), fd, rtol=0.03)


def test_sinkhorn_padded_equals_unpadded(rng):
    x, y = _cloud(rng, 60), _cloud(rng, 60)
    xp = np.concatenate([x, np.full((20, 3), 1e4, np.float32)])
    yp = np.concatenate([y, np.full((4, 3), np.nan, np.float32)])
    xm, ym = np.arange(80) < 60, np.arange(64) < 60
    f = jax.value_and_grad(losses.sinkhorn_emd, argnums=(0, 1))
    (v, (gx, gy)), (vp, (gxp, gyp)) = f(x, y), f(xp, yp, xm, ym)
    np.testing.assert_allclose(float(vp), float(v), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(gxp[:60]), np.asarray(gx), atol=1e-4 / 60)
    np.testing.assert_allclose(np.asarray(gyp[:60]), np.asarray(gy), atol=1e-4 / 60)
    assert np.all(np.asarray(gxp[60:]) == 0) and np.all(np.asarray(gyp[60:]) == 0)


def test_sinkhorn_jit_equals_eager_and_batched(rng):
    x = rng.random((3, 40, 3), dtype=np.float32)
    y = rng.random((3, 40, 3), dtype=np.float32)
    batched = jax.jit(losses.sinkhorn_emd_batched)(x, y)
    assert batched.shape == (3,)
    loop = np.array([losses.sinkhorn_emd(x[i], y[i]) for i in range(3)])
    np.testing.assert_allclose(np.asarray(batched), loop, rtol=1e-5)


@pytest.mark.parametrize(
    "case", ["far_apart", "tiny_epsilon", "fully_masked", "identical", "huge_scale"]
)
def test_sinkhorn_finite(rng, case):
    x, y = _cloud(rng, 50), _cloud(rng, 50)
    settings, xm = SinkhornSettings(), None
    if case == "far_apart":
        y = y + 1e4
    elif case == "tiny_epsilon":
        settings = SinkhornSettings(epsilon=1e-7)
    elif case == "fully_masked":
        xm = np.zeros(50, bool)
    elif case == "identical":
        y = x.copy()
    elif case == "huge_scale":
        x, y = x * 1e6, y * 1e6
    (v, info), (gx, gy) = jax.value_and_grad(
        lambda a, b: losses.sinkhorn_emd_with_info(a, b, xm, settings=settings),
        argnums=(0, 1),
        has_aux=True,
    )(x, y)
    assert np.isfinite(float(v)) and np.isfinite(float(info["marginal_error"]))
    assert np.all(np.isfinite(np.asarray(gx))) and np.all(np.isfinite(np.asarray(gy)))
    if case == "fully_masked":
        assert float(v) == 0.0 and np.all(np.asarray(gx) == 0) and np.all(np.asarray(gy) == 0)
    if case == "far_apart":  # EMD ~ the offset's length
        assert abs(float(v) / losses.exact_emd(x, y) - 1) < 0.01


def test_sinkhorn_short_budget_is_flagged_not_nan_or_empty():
    """A budget too short for its epsilon leaves an unconverged plan. It must come out finite,
    with all its mass (the column marginal is exact) and a large marginal error that says so:
    the kernel-domain plan of an earlier version overflowed to NaN (1024 points) or underflowed
    to a plan of mass 0 and value 0 (128 points, epsilon 1e-4)."""
    for n, settings in (
        (1024, SinkhornSettings(epsilon=1e-3, num_iters=60, num_stages=8, stage_iters=5)),
        (128, SinkhornSettings(epsilon=1e-4, num_iters=30, num_stages=4, stage_iters=5)),
    ):
        r = np.random.default_rng(0)
        x, y = r.random((n, 3), dtype=np.float32), r.random((n, 3), dtype=np.float32)
        v, info = losses.sinkhorn_emd_with_info(x, y, settings=settings)
        assert np.isfinite(float(v)) and float(v) > 0.0
        # all the mass (float32 rounding of logits ~1e5 / epsilon leaves ~1%)
        np.testing.assert_allclose(float(info["plan_mass"]), 1.0, rtol=0.03)
        assert float(info["marginal_error"]) > 0.1  # unconverged, and reported as such


def _sinkhorn_numpy(x, y, s: SinkhornSettings, dtype=np.float32):
    """An independent numpy transcription of the solver's schedule: epsilon-scaling stages of
    over-relaxed scalings absorbed into the potentials, the final phase, the plan from an exact
    log-domain column update. No padding. Returns ``(value, L1 marginal error)``. In float32,
    as the solver: the kernel entries below ``exp(-103)`` underflow to 0 there (and not in
    float64), which over-relaxed, unconverged iterations turn into a different plan."""
    x, y = x.astype(dtype), y.astype(dtype)
    n, m = len(x), len(y)
    c = np.linalg.norm(x[:, None] - y[None], axis=-1)
    cn = c / c.max()
    log_a, log_b = np.full(n, np.log(1 / n), dtype), np.full(m, np.log(1 / m), dtype)

    def scalings(k, iters):
        lu, lv = np.zeros(n, dtype), np.zeros(m, dtype)
        for _ in range(iters):
            lu = np.clip(
                lu + s.omega * (log_a - np.log(np.maximum(k @ np.exp(lv), 1e-30)) - lu), -80, 80
            )
            lv = np.clip(
                lv + s.omega * (log_b - np.log(np.maximum(np.exp(lu) @ k, 1e-30)) - lv), -80, 80
            )
        return lu, lv

    kernel = lambda f, g, eps: np.exp(np.minimum((f[:, None] + g[None] - cn) / eps, 80))
    f, g = np.zeros(n, dtype), np.zeros(m, dtype)
    stages = max(s.num_stages, 1)
    if s.stage_iters > 0:
        for eps in np.geomspace(s.eps_start, s.epsilon, stages + 1)[:-1].astype(dtype):
            lu, lv = scalings(kernel(f, g, eps), s.stage_iters)
            f, g = f + eps * lu, g + eps * lv
    eps = dtype(s.epsilon)
    lu, _ = scalings(kernel(f, g, eps), max(s.num_iters - stages * s.stage_iters, 1))
    logit = ((f + eps * lu)[:, None] - cn) / eps
    top = logit.max(0)
    col = np.log(np.exp(logit - top).sum(0)) + top
    plan = np.exp(logit + (log_b - col)[None])
    err = np.abs(plan.sum(1) - 1 / n).sum() + np.abs(plan.sum(0) - 1 / m).sum()
    return float((plan * c).sum()), float(err)


@pytest.mark.parametrize(
    "settings",
    [
        SinkhornSettings(epsilon=1e-2, num_iters=40, num_stages=4, stage_iters=5),
        SinkhornSettings(epsilon=1e-2, num_iters=25, num_stages=1, stage_iters=0, omega=1.0),
        SinkhornSettings(epsilon=1e-3, num_iters=40, eps_start=0.5, num_stages=4, omega=1.0),
    ],
)
def test_sinkhorn_settings_match_a_numpy_transcription(settings):
    """Every field of the one settings object reaches the solver: value and marginal error
    follow a numpy float32 transcription (budgets short enough that the plan is unconverged,
    so a setting that did not arrive would change both).

    Tolerance: the two differ only in float32 summation order (~1e-6 relative per
    matrix-vector product), amplified by 1/epsilon (<= 1e3) in the kernel exponents, so up to
    ~1e-3 relative per plan entry; the value averages them (rtol 1e-3) and the marginal error
    is a sum of differences of them (rtol 5%). Measured over 4 draws: at most 1.8e-4 and 0.9%.
    """
    rng = np.random.default_rng(0)  # fixed draw: the tolerance was checked on it and 3 others
    x, y = _cloud(rng, 40), _cloud(rng, 30) + 0.2
    v, info = losses.sinkhorn_emd_with_info(x, y, settings=settings)
    ref_v, ref_err = _sinkhorn_numpy(x, y, settings)
    np.testing.assert_allclose(float(v), ref_v, rtol=1e-3)
    np.testing.assert_allclose(float(info["marginal_error"]), ref_err, rtol=0.05)
    assert ref_err > 1e-3  # unconverged: the settings matter


def test_sinkhorn_settings_are_one_static_argument(rng):
    x, y = _cloud(rng, 24), _cloud(rng, 24)
    s = SinkhornSettings(num_iters=20, num_stages=2, stage_iters=5)
    losses._sinkhorn_jit.clear_cache()
    first = losses.sinkhorn_emd(x, y, settings=s)
    # An equal object (not the same one) reuses the compiled program: hashed by value.
    equal = SinkhornSettings(num_iters=20, num_stages=2, stage_iters=5)
    again = losses.sinkhorn_emd(x + 0.1, y, settings=equal)
    assert losses._sinkhorn_jit._cache_size() == 1 and float(first) != float(again)
    other = SinkhornSettings(num_iters=21, num_stages=2, stage_iters=5)
    losses.sinkhorn_emd(x, y, settings=other)
    assert losses._sinkhorn_jit._cache_size() == 2  # another setting recompiles, by design
    # distance_fn("emd", s) is the batched solver with these settings, not the defaults.
    d = losses.distance_fn("emd", s)(x[None], y[None])
    batched = losses.sinkhorn_emd_batched(x[None], y[None], settings=s)
    np.testing.assert_array_equal(np.asarray(d), np.asarray(batched))
    default = losses.distance_fn("emd")(x[None], y[None])
    assert abs(float(default[0]) / float(d[0]) - 1) > 1e-3
    with pytest.raises(TypeError):
        losses.sinkhorn_emd(x, y, num_iters=20)  # the six loose settings are gone
    with pytest.raises(ValueError, match="epsilon"):
        SinkhornSettings(epsilon=0.0)


# ------------------------------------------------------------------------------- shared


def test_no_recompilation_across_batches(rng):
    traces = []

    @jax.jit
    def step(x, y, xm, ym):
        traces.append(1)  # Python side effect: runs once per trace
        c = losses.chamfer_distance_batched(x, y, xm, ym)
        settings = SinkhornSettings(num_iters=20, num_stages=2, stage_iters=5)
        e = losses.sinkhorn_emd_batched(x, y, xm, ym, settings=settings)
        return c, e

    for _ in range(2):  # two batches of the same budget, different contents and masks
        x, y = rng.random((2, 32, 3), dtype=np.float32), rng.random((2, 32, 3), dtype=np.float32)
        xm, ym = rng.random((2, 32)) < 0.9, rng.random((2, 32)) < 0.9
        jax.block_until_ready(step(x, y, xm, ym))
    assert len(traces) == 1


def test_bad_input_raises(rng):
    x = _cloud(rng, 8)
    with pytest.raises(ValueError, match="shape"):
        losses.chamfer_distance(x[:, :2], x)
    with pytest.raises(ValueError, match="one example"):
        losses.sinkhorn_emd(x[None], x[None])
    with pytest.raises(ValueError, match="empty"):
        losses.chamfer_distance(x[:0], x)
    with pytest.raises(ValueError, match="x_mask"):
        losses.chamfer_distance(x, x, np.ones(3, bool))
    bad = x.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        losses.sinkhorn_emd(bad, x)
    with pytest.raises(ValueError, match="NaN"):
        losses.exact_emd(bad, x)
    # Under jit a real NaN point cannot raise: the value is NaN (documented), never a finite
    # number that reads as a match; the same point masked as padding leaks nothing.
    assert np.isnan(float(jax.jit(losses.chamfer_distance)(bad, x)))
    assert np.isnan(float(jax.jit(losses.sinkhorn_emd)(bad, x)))
    mask = np.arange(8) != 2
    v = jax.jit(losses.chamfer_distance)(bad, x, mask)
    ref = losses.chamfer_distance(np.where(mask[:, None], x, 0), x, mask)
    np.testing.assert_allclose(float(v), float(ref), rtol=1e-6)


def test_exact_emd_permutation(rng):
    x = _cloud(rng, 30)
    perm = rng.permutation(30)
    assert losses.exact_emd(x, x[perm]) == pytest.approx(0.0, abs=1e-12)
    assert losses.exact_emd(x, x + np.float32(0.25)) == pytest.approx(0.25 * np.sqrt(3), rel=1e-6)
