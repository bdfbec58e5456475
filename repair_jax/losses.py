"""Point-cloud losses: Chamfer distance and Sinkhorn EMD, with masks for padded points.

Conventions
-----------
* ``chamfer_distance``: squared nearest-neighbour distances, a masked mean in each direction,
  the two directions summed (PyTorch3D / DGL part-assembly convention).
* ``sinkhorn_emd``: the seed's eq. 6.1, the mean matched *euclidean* (not squared) distance of
  the optimal bijection, approximated by Sinkhorn with epsilon scaling and a fixed iteration
  budget: log-domain potentials absorbed once per stage (stabilised kernel), over-relaxed
  kernel-domain scaling iterations inside a stage. Gradient by the envelope theorem (the final
  plan is a constant). The value is ``<P, C>`` of the final plan; ``sinkhorn_emd_with_info``
  also returns its marginal error (a small value with a large marginal error is not converged).
* ``exact_emd``: scipy's optimal assignment, the reference (host only, not jittable).

Masks are ``[N]`` / ``[M]`` bool, ``True`` for a real point. A fully masked side gives 0 (and a
zero gradient). Padded points may hold anything (NaN included): they never reach a value or a
gradient. A real point with a NaN/inf coordinate: eager calls raise ``ValueError``; under
``jit`` that example's value is NaN (and so is its gradient), never a finite number.

Batching: ``*_batched`` take ``x: [..., N, 3]``, ``y: [..., M, 3]`` with any leading dims (e.g.
``[B, P, N, 3]`` part tensors with ``[B, P, N]`` masks) and return ``[...]``. They run the
examples one after another with ``lax.map`` (the benchmark shows this faster than ``vmap`` on
CPU: a vmapped dense matrix becomes ``B x N x M``). A fully padded part gives 0 and zero
gradient, so a per-object mean over parts is ``sum(loss * part_mask) / sum(part_mask)``.

Chamfer's neighbour is within a relative ``2**-(23 - ceil(log2 M))`` (1.2e-4 for 1024 points)
of the nearest in squared distance (packed keys, ``_nn_indices``); value and gradient are then
exact for the chosen pairs.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "SinkhornSettings",
    "chamfer_distance",
    "chamfer_distance_batched",
    "distance_fn",
    "exact_emd",
    "sinkhorn_emd",
    "sinkhorn_emd_batched",
    "sinkhorn_emd_with_info",
]


# --- Input checking -------------------------------------------------------------------------


def _check_cloud(name: str, p, batch_ndim: int | None = 0) -> None:
    if p.ndim < 2 or p.shape[-1] != 3:
        raise ValueError(f"{name} must have shape [..., N, 3], got {tuple(p.shape)}")
    if batch_ndim is not None and p.ndim != 2 + batch_ndim:
        raise ValueError(f"{name} must have shape [N, 3] (one example), got {tuple(p.shape)}")
    if p.shape[-2] == 0:
        raise ValueError(f"{name} is empty (0 points); pad it and pass a mask instead")


def _prepare(x, y, x_mask, y_mask, batched: bool):
    """Validate shapes (and, eagerly, finiteness of real points); default masks all True."""
    x, y = jnp.asarray(x), jnp.asarray(y)
    bnd = None if batched else 0
    _check_cloud("x", x, bnd)
    _check_cloud("y", y, bnd)
    if x.shape[:-2] != y.shape[:-2]:
        raise ValueError(f"x and y leading dims differ: {x.shape[:-2]} vs {y.shape[:-2]}")
    x, y = (p if jnp.issubdtype(p.dtype, jnp.floating) else p.astype(jnp.float32) for p in (x, y))

    def mask_of(name, p, m):
        if m is None:
            m = np.ones(p.shape[:-1], bool)
        if tuple(np.shape(m)) != p.shape[:-1]:
            raise ValueError(f"{name} must have shape {p.shape[:-1]}, got {tuple(np.shape(m))}")
        # Eager: a real (unmasked) NaN/inf point raises. Under jit: a NaN loss (_clean).
        if not isinstance(p, jax.core.Tracer) and not isinstance(m, jax.core.Tracer):
            finite = np.all(np.isfinite(np.asarray(p)), axis=-1)
            if not np.all(finite | ~np.asarray(m, bool)):
                raise ValueError(f"{name[0]} contains NaN or inf coordinates at real points")
        return jnp.asarray(m).astype(bool)

    return x, y, mask_of("x_mask", x, x_mask), mask_of("y_mask", y, y_mask)


def _clean(x, y, xm, ym):
    """Zero padded points (no NaN through grad); a real non-finite point is set aside. Returns
    the cleaned ``(x, y, xm, ym)`` and ``poison [...]``: 1, or NaN for an example with a real
    non-finite point (callers multiply the value by it: exact for 1, else NaN value and grad)."""
    fx, fy = jnp.all(jnp.isfinite(x), axis=-1), jnp.all(jnp.isfinite(y), axis=-1)
    bad = jnp.any(xm & ~fx, axis=-1) | jnp.any(ym & ~fy, axis=-1)
    xm, ym = xm & fx, ym & fy
    cleaned = (jnp.where(xm[..., None], x, 0.0), jnp.where(ym[..., None], y, 0.0), xm, ym)
    return cleaned, jnp.where(bad, jnp.nan, 1.0).astype(x.dtype)


def _joint_centre(x, y, xm, ym):
    """The centroid ``[3]`` of the real points of both clouds (no gradient): both losses centre
    on it (translation invariant) to limit cancellation in ``|x|^2 - 2 x.y + |y|^2``."""
    cnt = jnp.maximum(jnp.sum(xm) + jnp.sum(ym), 1).astype(x.dtype)
    total = jnp.sum(jnp.where(xm[:, None], x, 0.0), 0) + jnp.sum(jnp.where(ym[:, None], y, 0.0), 0)
    return jax.lax.stop_gradient(total / cnt)


def _flatten_batch(x, y, xm, ym):
    """``[..., N, 3], [..., M, 3], [..., N], [..., M]`` -> ``lead`` and the four as ``[B, ...]``."""
    n, m = x.shape[-2], y.shape[-2]
    flat = (x.reshape(-1, n, 3), y.reshape(-1, m, 3), xm.reshape(-1, n), ym.reshape(-1, m))
    return (x.shape[:-2], *flat)


# --- Chamfer --------------------------------------------------------------------------------


_CHAMFER_BLOCK = 128  # rows of x per block: [128, M] f32 blocks stay in L2 for M <= ~4096


def _index_bits(n: int) -> int:
    return max(int(np.ceil(np.log2(max(n, 2)))), 1)


def _nn_keys(a, b, aa, bits: int):
    """For each ``b_j`` the packed key of its nearest ``a_i``: a column min. [R, 3], [M, 3] -> [M].

    ``|a_i - b_j|^2 = |a_i|^2 - 2 a_i.b_j + |b_j|^2``; ``|b_j|^2`` is constant along the
    reduction and dropped. The squared distance (clamped >= 0, its float32 bits ordered as
    int32) has its low ``bits`` bits replaced by the row index ``i``, so one int32 ``min``
    gives distance and index together (the matrix is never written out in full and no
    variadic argmin reduction is needed). ``aa`` is ``|a|^2``, ``+inf`` for padded rows.
    """
    bb = jnp.sum(b * b, axis=-1)
    d = jnp.maximum(aa[:, None] - 2.0 * jnp.dot(a, b.T) + bb[None, :], 0.0)
    key = jax.lax.bitcast_convert_type(d, jnp.int32) & ~((1 << bits) - 1)
    key = key | jnp.arange(a.shape[0], dtype=jnp.int32)[:, None]
    return jnp.min(key, axis=0)


def _nn_indices(x, y, xm, ym):
    """Nearest neighbour indices both ways, without gradient. -> ``[N] int32, [M] int32``.

    Blocked over rows of ``x`` (``lax.scan``): for each block ``X_k`` the product with ``y``
    is formed twice, as ``[M, R]`` (column min -> the NN in ``y`` of each row of the block) and
    as ``[R, M]`` (column min -> the best row of this block for each ``y_j``, merged into a
    running min). Both reductions run along the major axis, which XLA:CPU vectorises well.
    Selection uses keys with the low ``ceil(log2 M)`` (resp. ``log2 R``) mantissa bits replaced
    by indices, so the neighbour picked is within a relative ``2**-(23 - bits)`` of the nearest
    one; the loss itself is recomputed exactly from the gathered pairs.
    """
    x, y = jax.lax.stop_gradient(x), jax.lax.stop_gradient(y)
    n, m = x.shape[0], y.shape[0]
    centre = _joint_centre(x, y, xm, ym)
    x = jnp.where(xm[:, None], x - centre, 0.0)
    y = jnp.where(ym[:, None], y - centre, 0.0)
    inf = jnp.asarray(jnp.inf, x.dtype)
    r = min(_CHAMFER_BLOCK, 1 << _index_bits(n))
    nb = -(-n // r)
    pad = nb * r - n
    xp = jnp.pad(x, ((0, pad), (0, 0)))
    xmp = jnp.pad(xm, (0, pad))
    xx = jnp.where(xmp, jnp.sum(xp * xp, axis=-1), inf)
    yy = jnp.where(ym, jnp.sum(y * y, axis=-1), inf)
    bits_m, bits_r = _index_bits(m), _index_bits(r)

    def body(carry, blk):
        best_key, best_blk = carry
        xk, xxk, k = blk
        rows = _nn_keys(y, xk, yy, bits_m) & ((1 << bits_m) - 1)  # [R] index into y
        key = _nn_keys(xk, y, xxk, bits_r)  # [M] packed (distance, row in block)
        better = key < best_key
        return (jnp.where(better, key, best_key), jnp.where(better, k, best_blk)), rows

    init = (jnp.full((m,), jnp.iinfo(jnp.int32).max, jnp.int32), jnp.zeros((m,), jnp.int32))
    blocks = (xp.reshape(nb, r, 3), xx.reshape(nb, r), jnp.arange(nb, dtype=jnp.int32))
    (best_key, best_blk), rows = jax.lax.scan(body, init, blocks)
    ix = rows.reshape(-1)[:n]
    iy = jnp.minimum(best_blk * r + (best_key & ((1 << bits_r) - 1)), n - 1)
    return ix, iy


def _masked_mean(v, m):
    return jnp.sum(jnp.where(m, v, 0.0)) / jnp.maximum(jnp.sum(m), 1).astype(v.dtype)


def _guarded_sqrt(d2):
    """``sqrt(d2)`` with gradient 0 (not NaN) where ``d2`` is (nearly) 0: coincident points."""
    ok = d2 > 1e-14
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, d2, 1.0)), 0.0)


def _chamfer_from_indices(x, y, xm, ym, ix, iy, squared=True):
    """Differentiable part: squared (or, ``squared=False``, euclidean) distances of the gathered
    pairs, masked means."""
    dx = jnp.sum((x - y[ix]) ** 2, axis=-1)  # [N]
    dy = jnp.sum((y - x[iy]) ** 2, axis=-1)  # [M]
    if not squared:
        dx, dy = _guarded_sqrt(dx), _guarded_sqrt(dy)
    # A direction whose target is empty contributes 0 (no neighbour to match).
    dx = jnp.where(jnp.any(ym), _masked_mean(dx, xm), 0.0)
    dy = jnp.where(jnp.any(xm), _masked_mean(dy, ym), 0.0)
    return dx + dy


def chamfer_distance(x, y, x_mask=None, y_mask=None, *, squared: bool = True) -> jax.Array:
    """Chamfer distance of one pair of clouds (scalar).

    ``mean_{i: x_mask} min_{j: y_mask} |x_i - y_j|^2 + mean_{j: y_mask} min_{i: x_mask} |..|^2``;
    ``squared=False``: the same with ``|x_i - y_j|`` (the point-completion literature's
    "CD-L1"; same neighbours, a loss linear in a part's offset instead of quadratic).

    Args:
      x: [N, 3] float32.  y: [M, 3] float32.
      x_mask: [N] bool or None (True = real point).  y_mask: [M] bool or None.

    Returns:
      [] float32. Nearest neighbours are found without gradient; the gradient flows only
      through the gathered pairs.
    """
    return _chamfer_jit(*_prepare(x, y, x_mask, y_mask, batched=False), squared=bool(squared))


def chamfer_distance_batched(x, y, x_mask=None, y_mask=None, *, squared: bool = True) -> jax.Array:
    """Chamfer distance per example. ``x: [..., N, 3]``, ``y: [..., M, 3]``, masks
    ``[..., N]`` / ``[..., M]`` bool -> ``[...]``. Any leading dims (e.g. ``[B, P]`` parts).
    ``squared=False``: euclidean instead of squared distances (see :func:`chamfer_distance`)."""
    args = _prepare(x, y, x_mask, y_mask, batched=True)
    return _chamfer_batched_jit(*args, squared=bool(squared))


@functools.partial(jax.jit, static_argnames="squared")
def _chamfer_jit(x, y, xm, ym, squared=True):
    (x, y, xm, ym), poison = _clean(x, y, xm, ym)
    nn = _nn_indices(x, y, xm, ym)
    return _chamfer_from_indices(x, y, xm, ym, *nn, squared=squared) * poison


@functools.partial(jax.jit, static_argnames="squared")
def _chamfer_batched_jit(x, y, xm, ym, squared=True):
    cleaned, poison = _clean(x, y, xm, ym)
    lead, xf, yf, xmf, ymf = _flatten_batch(*cleaned)
    # Neighbour search one example at a time (lax.map keeps each example's blocks in cache;
    # vmap would batch the [R, M] blocks into [B, R, M]), the cheap gathered loss vectorised.
    ix, iy = jax.lax.map(lambda a: _nn_indices(*a), (xf, yf, xmf, ymf))
    loss = functools.partial(_chamfer_from_indices, squared=squared)
    return jax.vmap(loss)(xf, yf, xmf, ymf, ix, iy).reshape(lead) * poison


# --- Sinkhorn EMD ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SinkhornSettings:
    """The static settings of :func:`sinkhorn_emd` (hashable: a change recompiles, by design).

    Attributes:
      epsilon: final entropic regularisation, relative to the cost scale.
      num_iters: total scaling iterations (split over the stages).
      eps_start: first stage's epsilon (relative).
      num_stages: epsilon-scaling stages from ``eps_start`` down to ``epsilon``.
      stage_iters: iterations per stage (0: no stages, every iteration at ``epsilon``).
      omega: over-relaxation of the matrix-vector iterations (1: plain Sinkhorn).
    """

    epsilon: float = 1e-3
    num_iters: int = 220
    eps_start: float = 1.0
    num_stages: int = 12
    stage_iters: int = 10
    omega: float = 1.8

    def __post_init__(self):
        if not (self.epsilon > 0 and self.eps_start > 0):
            raise ValueError(f"epsilon, eps_start must be > 0: {self.epsilon}, {self.eps_start}")


_LOG_CLAMP = 80.0  # |log| of scalings and kernel exponents stay inside float32 range


class _Problem(NamedTuple):
    """One masked problem for the iterations. ``xm [N]``, ``ym [M]``, ``pair [N, M]``: bool
    masks of real points and pairs. ``a [N]``, ``b [M]``: uniform weights, ``log_a``, ``log_b``
    their logs (both 0 on padding). ``cost [N, M]``: euclidean (differentiable); ``cn``: it
    without gradient over ``scale []``, its max over real pairs (the unit of epsilon).
    ``valid []``: both sides have a real point."""

    xm: jax.Array
    ym: jax.Array
    pair: jax.Array
    a: jax.Array
    b: jax.Array
    log_a: jax.Array
    log_b: jax.Array
    cost: jax.Array
    cn: jax.Array
    scale: jax.Array
    valid: jax.Array


def _problem(x, y, xm, ym) -> _Problem:
    """Weights, centred euclidean cost and its scale. ``x: [N, 3]``, ``y: [M, 3]``."""
    nx, ny = jnp.sum(xm), jnp.sum(ym)
    a = jnp.where(xm, 1.0 / jnp.maximum(nx, 1).astype(x.dtype), 0.0)
    b = jnp.where(ym, 1.0 / jnp.maximum(ny, 1).astype(x.dtype), 0.0)
    centre = _joint_centre(x, y, xm, ym)
    xc, yc = x - centre, y - centre
    # |x_i - y_j| via a matmul; the sqrt is guarded so that coincident points get a gradient 0.
    d2 = jnp.maximum(
        jnp.sum(xc * xc, -1)[:, None] + jnp.sum(yc * yc, -1)[None, :] - 2.0 * jnp.dot(xc, yc.T), 0.0
    )
    cost = _guarded_sqrt(d2)
    pair = xm[:, None] & ym[None, :]
    c = jax.lax.stop_gradient(cost)
    # Cost scale (max over real pairs): epsilon is relative to it, so far-apart clouds are fine.
    scale = jnp.maximum(jnp.max(jnp.where(pair, c, 0.0)), 1e-30)
    log_a, log_b = jnp.log(jnp.where(xm, a, 1.0)), jnp.log(jnp.where(ym, b, 1.0))
    cn = jnp.where(pair, c / scale, 0.0)
    valid = (nx > 0) & (ny > 0)
    return _Problem(xm, ym, pair, a, b, log_a, log_b, cost, cn, scale, valid)


def _kernel(pb: _Problem, f, g, eps):
    """The stabilised kernel ``exp((f_i + g_j - C_ij) / eps)`` (clamped), ``[N, M]``."""
    z = (f[:, None] + g[None, :] - pb.cn) / eps
    return jnp.where(pb.pair, jnp.exp(jnp.minimum(z, _LOG_CLAMP)), 0.0)


def _scalings(pb: _Problem, k, n_iter: int, w: float):
    """``n_iter`` over-relaxed updates of ``log u [N], log v [M]`` from 0 (``w = 1``: Sinkhorn)."""

    def step(_, luv):
        lu, lv = luv
        kv = jnp.dot(k, jnp.exp(lv))
        lu = lu + w * (pb.log_a - jnp.log(jnp.maximum(kv, 1e-30)) - lu)
        lu = jnp.where(pb.xm, jnp.clip(lu, -_LOG_CLAMP, _LOG_CLAMP), 0.0)
        ku = jnp.dot(jnp.exp(lu), k)
        lv = lv + w * (pb.log_b - jnp.log(jnp.maximum(ku, 1e-30)) - lv)
        lv = jnp.where(pb.ym, jnp.clip(lv, -_LOG_CLAMP, _LOG_CLAMP), 0.0)
        return lu, lv

    zeros = (jnp.zeros(pb.xm.shape[0], pb.a.dtype), jnp.zeros(pb.ym.shape[0], pb.a.dtype))
    return jax.lax.fori_loop(0, n_iter, step, zeros)


def _staged_potentials(pb: _Problem, settings: SinkhornSettings):
    """The potentials ``(f [N], g [M])`` after the epsilon-scaling stages (zeros if none)."""
    f, g = jnp.zeros(pb.xm.shape[0], pb.a.dtype), jnp.zeros(pb.ym.shape[0], pb.a.dtype)
    if int(settings.stage_iters) <= 0:
        return f, g

    def stage(fg, eps):
        f, g = fg
        lu, lv = _scalings(pb, _kernel(pb, f, g, eps), int(settings.stage_iters), settings.omega)
        return (f + eps * lu, g + eps * lv), None

    # max(num_stages, 1) epsilons, geometric from eps_start down to (not including) epsilon.
    stages = max(int(settings.num_stages), 1)
    eps_list = np.geomspace(settings.eps_start, settings.epsilon, stages + 1)[:-1]
    (f, g), _ = jax.lax.scan(stage, (f, g), jnp.asarray(eps_list.astype(np.float32)))
    return f, g


def _final_plan(pb: _Problem, f0, g0, settings: SinkhornSettings):
    """The final phase at ``epsilon``, then the plan ``[N, M]`` (no gradient) in the log domain
    from the absorbed row potential and one exact column update: no entry can overflow or
    underflow to a spurious 0 / inf (the iterations' kernel is clamped, the plan is not) and
    the column marginal is exact, so a short budget shows as a row-marginal error, never as
    NaN or a plan of mass 0."""
    eps_f = jnp.asarray(settings.epsilon, pb.a.dtype)
    k = _kernel(pb, f0, g0, eps_f)
    stages = max(int(settings.num_stages), 1)  # the rest of the budget, at least 1 iteration
    final_iters = max(int(settings.num_iters) - stages * int(settings.stage_iters), 1)
    lu, _ = _scalings(pb, k, final_iters, settings.omega)
    f1 = f0 + eps_f * lu
    logit = jnp.where(pb.pair, (f1[:, None] - pb.cn) / eps_f, -jnp.inf)  # [N, M]
    col = jax.nn.logsumexp(logit, axis=0)  # [M]
    log_v = jnp.where(pb.ym & jnp.isfinite(col), pb.log_b - col, -jnp.inf)
    plan = jnp.where(pb.pair, jnp.exp(logit + log_v[None, :]), 0.0)
    return jax.lax.stop_gradient(jnp.where(pb.valid, plan, 0.0))


def _sinkhorn_core(x, y, xm, ym, settings: SinkhornSettings):
    """Sinkhorn with epsilon scaling, kernel-domain iterations and log-domain absorption.

    Each stage ``k`` (``eps_k`` geometric from ``eps_start`` to ``epsilon``, relative to the cost
    scale) forms the stabilised kernel ``K = exp((f_i + g_j - C_ij) / eps_k)`` once (the only
    ``N x M`` exp of the stage), runs ``stage_iters`` over-relaxed scaling iterations with
    matrix-vector products, then absorbs the scalings into the potentials ``f, g`` (warm start
    of the next stage). The last stage (at ``epsilon``) gets the rest of the ``num_iters``
    budget and a final plain column update, so the column marginal is exact.
    ``x: [N, 3]``, ``y: [M, 3]``, ``xm: [N]``, ``ym: [M]`` bool (cleaned: padding zeroed).
    Returns ``(value [], info)``; ``value = <P, C>`` with ``P`` constant (envelope theorem).
    """
    pb = _problem(x, y, xm, ym)
    f0, g0 = _staged_potentials(pb, settings)
    plan = _final_plan(pb, f0, g0, settings)
    value = jnp.where(pb.valid, jnp.sum(plan * jnp.where(pb.pair, pb.cost, 0.0)), 0.0)
    row_err = jnp.sum(jnp.abs(jnp.sum(plan, axis=1) - pb.a))
    col_err = jnp.sum(jnp.abs(jnp.sum(plan, axis=0) - pb.b))
    info = {
        "marginal_error": jnp.where(pb.valid, row_err + col_err, 0.0),
        "cost_scale": pb.scale,
        "plan_mass": jnp.sum(plan),
    }
    return value, info


def sinkhorn_emd_with_info(
    x, y, x_mask=None, y_mask=None, *, settings: SinkhornSettings = SinkhornSettings()
):
    """Sinkhorn EMD and diagnostics. Same arguments as :func:`sinkhorn_emd`.

    Returns:
      (value [], info) with ``info["marginal_error"]`` the L1 error of both marginals of the
      final plan (0 = feasible), ``info["cost_scale"]`` the cost normaliser and
      ``info["plan_mass"]`` the plan's total mass (1 = all of it).
    """
    return _sinkhorn_jit(*_prepare(x, y, x_mask, y_mask, batched=False), settings=settings)


def sinkhorn_emd(
    x, y, x_mask=None, y_mask=None, *, settings: SinkhornSettings = SinkhornSettings()
) -> jax.Array:
    """Approximate EMD (seed eq. 6.1): mean euclidean distance of the optimal matching.

    Uniform weights on the unmasked points of each side. The euclidean cost is normalised by
    its max over real pairs, so ``epsilon`` and ``eps_start`` are relative to the cost scale
    (far-apart clouds behave like near ones). Epsilon scaling: ``num_stages`` stages from
    ``eps_start`` down geometrically, ``stage_iters`` scaling iterations each (warm-started
    potentials, one ``N x M`` exp per stage, matrix-vector iterations over-relaxed by
    ``omega``), then the rest of the static ``num_iters`` budget at ``epsilon``. The value is
    ``<P, C>`` with the final plan ``P`` held constant: the gradient is the envelope-theorem
    gradient (through ``C(x, y)`` only, no unrolled iterations). The column marginal of ``P``
    is exact; the row marginal error is in :func:`sinkhorn_emd_with_info`.

    Defaults (``epsilon=1e-3``, 220 iterations): within ~0.3% of :func:`exact_emd` on
    1024-point random and box clouds (see ``python -m benchmarks.bench_losses``).

    Args:
      x: [N, 3] float32.  y: [M, 3] float32.
      x_mask: [N] bool or None.  y_mask: [M] bool or None.
      settings: the solver's :class:`SinkhornSettings` (static: a different one recompiles;
        new shapes recompile too, new values of the arrays never do).

    Returns:
      [] float32; 0 (with zero gradient) if either side is fully masked.
    """
    return sinkhorn_emd_with_info(x, y, x_mask, y_mask, settings=settings)[0]


def sinkhorn_emd_batched(
    x, y, x_mask=None, y_mask=None, *, settings: SinkhornSettings = SinkhornSettings()
) -> jax.Array:
    """Sinkhorn EMD per example. ``x: [..., N, 3]``, ``y: [..., M, 3]``, masks ``[..., N]`` /
    ``[..., M]`` bool -> ``[...]`` (any leading dims, e.g. ``[B, P]`` parts). ``settings``: as
    in :func:`sinkhorn_emd`. Examples run one after another (``lax.map``): a vmap would hold
    ``B`` kernels of ``N x M`` at once and runs slower on CPU."""
    return _sinkhorn_batched_jit(*_prepare(x, y, x_mask, y_mask, batched=True), settings=settings)


@functools.partial(jax.jit, static_argnames=("settings",))
def _sinkhorn_jit(x, y, xm, ym, *, settings: SinkhornSettings):
    cleaned, poison = _clean(x, y, xm, ym)
    value, info = _sinkhorn_core(*cleaned, settings)
    return value * poison, info


@functools.partial(jax.jit, static_argnames=("settings",))
def _sinkhorn_batched_jit(x, y, xm, ym, *, settings: SinkhornSettings):
    cleaned, poison = _clean(x, y, xm, ym)
    lead, xf, yf, xmf, ymf = _flatten_batch(*cleaned)
    out = jax.lax.map(lambda a: _sinkhorn_core(*a, settings)[0], (xf, yf, xmf, ymf))
    return out.reshape(lead) * poison


# --- Exact reference ------------------------------------------------------------------------


def exact_emd(x, y) -> float:
    """Exact EMD: mean euclidean distance of the optimal bijection (scipy, host only).

    Args:
      x: [N, 3] array.  y: [N, 3] array (same N).
    """
    from scipy.optimize import linear_sum_assignment

    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape != y.shape:
        raise ValueError(f"exact_emd needs x, y of equal shape [N, D], got {x.shape}, {y.shape}")
    if x.shape[0] == 0:
        raise ValueError("exact_emd got empty clouds")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("exact_emd got NaN or inf coordinates")
    c = np.sqrt(np.sum((x[:, None, :] - y[None, :, :]) ** 2, axis=-1))
    r, k = linear_sum_assignment(c)
    return float(c[r, k].mean())


def distance_fn(name: str, sinkhorn: SinkhornSettings | None = None) -> Callable[..., jax.Array]:
    """The batched cloud distance of a name: ``"chamfer"``, ``"chamfer_l1"`` (euclidean
    instead of squared neighbour distances) or ``"emd"`` (Sinkhorn).

    Returns ``fn(x [..., N, 3], y [..., M, 3], x_mask, y_mask) -> [...]``; ``sinkhorn`` (EMD only;
    None: the defaults) holds the solver's static settings.
    """
    if name in ("chamfer", "chamfer_l1"):
        if sinkhorn is not None:
            raise ValueError(f"{name} takes no Sinkhorn settings")
        if name == "chamfer":
            return chamfer_distance_batched
        return functools.partial(chamfer_distance_batched, squared=False)
    if name == "emd":
        settings = SinkhornSettings() if sinkhorn is None else sinkhorn
        return lambda x, y, xm=None, ym=None: sinkhorn_emd_batched(x, y, xm, ym, settings=settings)
    raise ValueError(f"loss must be 'chamfer', 'chamfer_l1' or 'emd', got {name!r}")
