"""Mirror symmetry as a test-time correction of a one-motion repair.

Chairs, tables and mugs are mirror symmetric about a vertical plane. A repair that leaves one
part a little off breaks that symmetry; the parts it leaves in place keep it. So, after the
model's repair (the one-motion prior applied), :func:`mirror_repair`

1. fits the vertical plane ``n . x = d``, ``n = (cos a, sin a, 0)``, about which the *still*
   segments are most symmetric (truncated squared distance of each still point to the nearest
   reflected still point), from two starting planes through the middle of their extent: normal
   along x (the model's facing: a chair's left-right plane) and along y;
2. with that plane fixed, corrects the *moved* segments by one small rigid motion about their
   centroid so that the whole repaired cloud is most symmetric (the same cost over every point).

Both steps are jitted Adam descents of fixed length on a fixed-size point sample, vmapped over
the objects; no label enters. A leg then lands on its mirror partner's reflection; a part on
the plane (a seat, a back) is only constrained in the three degrees of freedom the reflection
sees, and the others keep the model's pose (no gradient there, and Adam's ``eps`` is large
enough that none is amplified into a step). An object whose best plane turned more than
``max_plane_turn_deg`` from where it started (no symmetry near the model's facing), with no
moved or no still segment, is left as it was.

The work happens in the object's own units: points centred on the repaired cloud's centroid and
divided by its largest bounding-box extent, so the settings mean the same at any scale.
Measured: ``docs/any_frame/mirror/``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from repair_jax import geometry
from repair_jax.repair.refine import compose_poses

_IDENTITY = np.asarray([1.0, 0.0, 0.0, 0.0], np.float32)


@dataclasses.dataclass(frozen=True)
class MirrorSettings:
    """How :func:`mirror_repair` fits and corrects (lengths in units of the object's largest
    extent).

    Attributes:
      points: points sampled per object (the fixed budget of the jitted solver).
      steps: Adam steps of each of the two descents.
      learning_rate: Adam's step size (for the plane's angle in radians, its offset, the
        correction's translation and its rotation vector alike).
      truncation: distances to the nearest reflected point are capped here (a part with no
        mirror partner, or far off, costs this and pulls no further).
      max_plane_turn_deg: a fitted plane that turned further than this from its start is
        rejected; with neither start accepted the object is left as it was.
      seed: of the point sample (each object's sample depends on its own points only).
    """

    points: int = 512
    steps: int = 100
    learning_rate: float = 0.005
    truncation: float = 0.15
    max_plane_turn_deg: float = 5.0
    seed: int = 0

    def __post_init__(self):
        if int(self.points) != self.points or self.points < 2:
            raise ValueError(f"MirrorSettings.points must be an integer >= 2, got {self.points!r}")
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"MirrorSettings.steps must be an integer >= 1, got {self.steps!r}")
        for name in ("learning_rate", "truncation", "max_plane_turn_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MirrorSettings.{name} must be > 0, got {getattr(self, name)!r}")


class MirrorFit(NamedTuple):
    """What :func:`mirror_repair` returns for ``B`` objects.

    Fields:
      translation: ``[B, P, 3]`` and quaternion: ``[B, P, 4]``: the corrected poses (about the
        input's centres; unchanged where ``applied`` is False and on every still segment).
      applied: ``[B] bool`` whether the object was corrected.
      plane_yaw: ``[B]`` the fitted plane's normal angle about z (radians; NaN: none fitted).
      cost_before: ``[B]`` and cost_after: ``[B]`` the symmetry cost of the repaired cloud
        before and after the correction (NaN where not applied).
    """

    translation: np.ndarray
    quaternion: np.ndarray
    applied: np.ndarray
    plane_yaw: np.ndarray
    cost_before: np.ndarray
    cost_after: np.ndarray


def reflect(points: jax.Array, yaw: jax.Array, offset: jax.Array) -> jax.Array:
    """Reflect ``points [..., M, 3]`` in the vertical plane ``n . x = offset`` with
    ``n = (cos yaw, sin yaw, 0)`` (``yaw``, ``offset``: ``[...]``)."""
    yaw, offset = jnp.asarray(yaw, points.dtype), jnp.asarray(offset, points.dtype)
    n = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), jnp.zeros_like(yaw)], -1)[..., None, :]
    signed = jnp.sum(points * n, -1, keepdims=True) - offset[..., None, None]
    return points - 2.0 * signed * n


def mirror_cost(points, source, target, yaw, offset, truncation: float) -> jax.Array:
    """Mean over ``source`` points of the squared distance (capped at ``truncation**2``) to the
    nearest reflected ``target`` point. ``points: [M, 3]``, ``source``/``target: [M] bool``;
    0 for a cloud symmetric about the plane."""
    mirrored = reflect(points, yaw, offset)
    d2 = jnp.sum((points[:, None, :] - mirrored[None, :, :]) ** 2, -1)  # [M, M]
    d2 = jnp.where(target[None, :], d2, jnp.inf)
    nearest = jnp.minimum(jnp.min(d2, -1), truncation**2)
    w = source.astype(points.dtype)
    return jnp.sum(nearest * w) / jnp.maximum(jnp.sum(w), 1.0)


def _correction_pose(dt, dw):
    """The correction ``(translation [3], quaternion [4])`` of parameters ``dt``, rotation
    vector ``dw`` (a first-order quaternion, normalised)."""
    q = geometry.quat_normalize(jnp.concatenate([jnp.ones_like(dw[..., :1]), 0.5 * dw], -1))
    return dt, q


def _corrected(points, moving, pivot, dt, dw):
    t, q = _correction_pose(dt, dw)
    r = geometry.quat_to_matrix(q)
    return jnp.where(moving[:, None], (points - pivot) @ r.T + pivot + t, points)


def _descend(cost, init, settings: MirrorSettings):
    """``(params, costs [steps])``: ``settings.steps`` Adam steps on ``cost`` from ``init``."""
    opt = optax.adam(settings.learning_rate, eps=1e-3)

    def step(carry, _):
        params, state = carry
        value, grad = jax.value_and_grad(cost)(params)
        updates, state = opt.update(grad, state, params)
        return (optax.apply_updates(params, updates), state), value

    (params, _), costs = jax.lax.scan(step, (init, opt.init(init)), None, settings.steps)
    return params, costs


@functools.partial(jax.jit, static_argnames="settings")
def _fit_planes(points, mask, moving, yaw0, offset0, *, settings: MirrorSettings):
    """``(yaw, offset, cost)`` each ``[B]``: the plane fitted to the still points from
    ``(yaw0, offset0)`` (``[B]``). ``points: [B, M, 3]``, ``mask``/``moving: [B, M]``."""

    def one(x, m, mv, a0, d0):
        still = m & ~mv
        cost = lambda p: mirror_cost(x, still, still, p[0], p[1], settings.truncation)  # noqa: E731
        (a, d), _ = _descend(cost, (a0, d0), settings)
        return a, d, cost((a, d))

    return jax.vmap(one)(points, mask, moving, yaw0, offset0)


@functools.partial(jax.jit, static_argnames="settings")
def _fit_corrections(points, mask, moving, pivot, yaw, offset, *, settings: MirrorSettings):
    """``(dt [B, 3], dw [B, 3], cost_before [B], cost_after [B])``: the correction of the
    moving points about ``pivot [B, 3]`` that makes every point most symmetric about the
    plane ``(yaw, offset)``."""

    def one(x, m, mv, g, a, d):
        cost = lambda z: mirror_cost(_corrected(x, mv, g, *z), m, m, a, d, settings.truncation)  # noqa: E731
        zero = (jnp.zeros(3, x.dtype), jnp.zeros(3, x.dtype))
        z, _ = _descend(cost, zero, settings)
        return z[0], z[1], cost(zero), cost(z)

    return jax.vmap(one)(points, mask, moving, pivot, yaw, offset)


def _sample(points, moving, count: int, seed: int):
    """``(points [count, 3], mask [count], moving [count])`` of one object's real points
    ``[K, 3]`` (``moving [K] bool``): a random ``count`` of them, padded."""
    k = points.shape[0]
    order = np.random.default_rng([seed, k]).permutation(k)[:count]
    x = np.zeros((count, 3), np.float32)
    m = np.zeros(count, bool)
    mv = np.zeros(count, bool)
    x[: len(order)], m[: len(order)], mv[: len(order)] = points[order], True, moving[order]
    return x, m, mv


def _samples(repaired, real, moving, settings: MirrorSettings):
    """``(points [W, M, 3], mask [W, M], moving [W, M], mean [W, 3], scale [W], usable [W])``:
    each object's repaired real points (``real [B, P, N]``, segments ``moving [B, P]``)
    centred, divided by their largest extent and sampled to ``settings.points``, padded to
    ``W`` objects (a power of two: few compilations); ``usable``: it has moving and still points."""
    b = repaired.shape[0]
    width = 1 << max(b - 1, 0).bit_length()
    xs = np.zeros((width, settings.points, 3), np.float32)
    ms = np.zeros((width, settings.points), bool)
    mvs = np.zeros((width, settings.points), bool)
    scale, mean = np.ones(width, np.float32), np.zeros((width, 3), np.float32)
    usable = np.zeros(width, bool)
    for i in range(b):
        cloud = repaired[i][real[i]]
        mv = np.broadcast_to(moving[i][:, None], real[i].shape)[real[i]]
        extent = float(np.max(cloud.max(0) - cloud.min(0))) if len(cloud) else 0.0
        if not (mv.any() and (~mv).any() and extent > 0):
            continue
        mean[i], scale[i] = cloud.mean(0), extent
        xs[i], ms[i], mvs[i] = _sample(
            (cloud - mean[i]) / extent, mv, settings.points, settings.seed
        )
        usable[i] = mvs[i].any() and (ms[i] & ~mvs[i]).any()
    return xs, ms, mvs, mean, scale, usable


def _best_planes(xs, ms, mvs, usable, settings: MirrorSettings):
    """``(yaw [W], offset [W], fitted [W] bool)``: the plane fitted to the still points from
    the model's left-right plane (normal x) and from its front-back one (normal y), each
    through the middle of their extent; the lower cost of those that turned at most
    ``settings.max_plane_turn_deg`` (``fitted`` False where neither did)."""
    still = ms & ~mvs
    width = xs.shape[0]
    yaws, offsets, costs = [], [], []
    for start in (0.0, np.pi / 2):
        along = xs @ np.asarray([np.cos(start), np.sin(start), 0.0], np.float32)
        lo = np.where(still, along, np.inf).min(1, initial=np.inf)
        hi = np.where(still, along, -np.inf).max(1, initial=-np.inf)
        d0 = (np.where(usable, lo, 0.0) + np.where(usable, hi, 0.0)) / 2
        a, d, cost = (
            np.asarray(v)
            for v in _fit_planes(
                xs,
                ms,
                mvs,
                np.full(width, start, np.float32),
                d0.astype(np.float32),
                settings=settings,
            )
        )
        ok = np.abs(a - start) <= np.deg2rad(settings.max_plane_turn_deg)
        yaws.append(a)
        offsets.append(d)
        costs.append(np.where(ok, cost, np.inf))
    costs = np.stack(costs)  # [2, W]
    best, cols = np.argmin(costs, 0), np.arange(width)
    return np.stack(yaws)[best, cols], np.stack(offsets)[best, cols], np.isfinite(costs[best, cols])


def moving_segments(part_mask, translation, quaternion) -> np.ndarray:
    """``[..., P] bool``: real segments whose pose is not exactly the identity (after the
    one-motion prior, the segments it moves)."""
    t, q = np.asarray(translation), np.asarray(quaternion)
    ident = np.all(t == 0.0, -1) & np.all(q == _IDENTITY, -1)
    return np.asarray(part_mask, bool) & ~ident


def mirror_repair(
    points,
    point_mask,
    part_mask,
    centers,
    translation,
    quaternion,
    settings: MirrorSettings = MirrorSettings(),
) -> MirrorFit:
    """Correct one-motion repairs towards mirror symmetry (see the module docstring).

    Args:
      points: ``[B, P, N, 3]`` damaged segment points in a z-up frame in which the model's
        facing is along -y or +y (the canonical frame of the chosen hypothesis, or the
        generator's frame); point_mask: ``[B, P, N]``; part_mask: ``[B, P]``;
        centers: ``[B, P, 3]``.
      translation: ``[B, P, 3]`` and quaternion: ``[B, P, 4]``: poses after the one-motion prior
        (segments it does not move are exactly the identity).
      settings: :class:`MirrorSettings`.

    Returns:
      :class:`MirrorFit`.
    """
    pts = np.asarray(points, np.float32)
    pm, km = np.asarray(point_mask, bool), np.asarray(part_mask, bool)
    c = np.asarray(centers, np.float32)
    t, q = np.asarray(translation, np.float32), np.asarray(quaternion, np.float32)
    b = pts.shape[0]
    moving = moving_segments(km, t, q)
    repaired = np.asarray(geometry.apply_pose_about(pts, c, t, q))
    xs, ms, mvs, mean, scale, usable = _samples(repaired, pm & km[..., None], moving, settings)
    yaw, offset, fitted = _best_planes(xs, ms, mvs, usable, settings)
    usable &= fitted
    width = xs.shape[0]
    pivot = np.zeros((width, 3), np.float32)
    for i in np.flatnonzero(usable):
        pivot[i] = xs[i][mvs[i]].mean(0)
    dt, dw, before, after = (
        np.asarray(v) for v in _fit_corrections(xs, ms, mvs, pivot, yaw, offset, settings=settings)
    )
    applied = usable[:b]
    ct, cq = _correction_pose(jnp.asarray(dt[:b] * scale[:b, None]), jnp.asarray(dw[:b]))
    world_pivot = pivot[:b] * scale[:b, None] + mean[:b]
    p = t.shape[1]
    nt, nq = compose_poses(
        (t, q),
        (np.repeat(np.asarray(ct)[:, None], p, 1), np.repeat(np.asarray(cq)[:, None], p, 1)),
        c,
        np.repeat(world_pivot[:, None], p, 1),
    )
    change = (moving & applied[:, None])[..., None]
    nan = np.full(b, np.nan, np.float32)
    return MirrorFit(
        np.where(change, np.asarray(nt), t).astype(np.float32),
        np.where(change, np.asarray(nq), q).astype(np.float32),
        applied,
        np.where(applied, yaw[:b], nan),
        np.where(applied, before[:b], nan),
        np.where(applied, after[:b], nan),
    )
