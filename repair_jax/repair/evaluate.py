"""Evaluation of the repair task: the one-motion prior and mean metrics over a test set."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import geometry
from repair_jax import metrics as metrics_lib
from repair_jax import parts as parts_lib
from repair_jax.repair.choices import checked_name, resolve_recorded
from repair_jax.repair.prepare import RepairBatch

#: ``Repairer(one_motion=...)``: what the one-motion prior keeps of the model's poses. ``"own"``:
#: the kept segments' own poses; ``"relative"``: their motion relative to the rest's common
#: motion (:func:`relative_to_rest`; measured: ``docs/any_frame/relative/``).
ONE_MOTIONS = ("own", "relative")
#: The choice of a checkpoint whose config records no ``inference.one_motion``.
DEFAULT_ONE_MOTION = "own"


def checked_one_motion(one_motion) -> str:
    """``Repairer(one_motion=...)``: None gives :data:`DEFAULT_ONE_MOTION`; a name of
    :data:`ONE_MOTIONS` is kept; anything else is a ``ValueError`` naming the valid ones."""
    return checked_name(one_motion, ONE_MOTIONS, DEFAULT_ONE_MOTION, "one_motion")


def resolve_one_motion(one_motion, config: dict | None) -> str:
    """``one_motion`` when given (checked), else its checkpoint ``config``'s
    ``inference.one_motion``, else :data:`DEFAULT_ONE_MOTION`."""
    return resolve_recorded(one_motion, config, "one_motion", checked_one_motion)


def so3_one_motion(one_motion) -> str:
    """The one-motion choice with no known up axis (``Repairer(frame="so3")``, the ``gt_so3``
    rows): ``one_motion`` when given (checked), else ``"relative"`` whatever the checkpoint
    records (its record is the known-up choice; relative poses placed 19-22 points more of the
    held-out chairs, tables and mugs in SO(3) with the principal-axis up hypotheses,
    ``docs/any_frame/relative/``, and 13 more chairs of 64, ``docs/any_frame/so3/``)."""
    return "relative" if one_motion is None else checked_one_motion(one_motion)


@functools.partial(jax.jit, static_argnames="tolerance")
def one_motion_segments(
    points: jax.Array,
    point_mask: jax.Array,
    part_mask: jax.Array,
    centers: jax.Array,
    translation: jax.Array,
    quaternion: jax.Array,
    *,
    tolerance: float = 0.1,
) -> jax.Array:
    """``[..., P] bool``: the segments :func:`keep_one_motion` keeps (same arguments): the one
    the poses move most, and those its motion carries within ``tolerance`` of their own pose."""
    point_mask = point_mask & part_mask[..., None]
    w = point_mask.astype(points.dtype)
    count = jnp.maximum(jnp.sum(w, -1), 1.0)
    own = geometry.apply_pose_about(points, centers, translation, quaternion)  # [..., P, N, 3]
    disp = jnp.sum(jnp.linalg.norm(own - points, axis=-1) * w, -1) / count  # [..., P]
    disp = jnp.where(part_mask, disp, -1.0)
    top = jnp.argmax(disp, axis=-1)  # [...]
    pick = lambda a: jnp.take_along_axis(a, top[..., None, None], axis=-2)  # noqa: E731
    # The top segment's motion as a world-frame map x -> R (x - c_top) + c_top + t_top.
    t_top, q_top, c_top = pick(translation), pick(quaternion), pick(centers)  # [..., 1, *]
    theirs = geometry.apply_pose_about(
        points,
        jnp.broadcast_to(c_top, centers.shape),
        jnp.broadcast_to(t_top, translation.shape),
        jnp.broadcast_to(q_top, quaternion.shape),
    )
    mismatch = jnp.sum(jnp.linalg.norm(theirs - own, axis=-1) * w, -1) / count
    d_top = jnp.take_along_axis(disp, top[..., None], axis=-1)  # [..., 1]
    return part_mask & (
        (jnp.arange(disp.shape[-1]) == top[..., None]) | (mismatch <= tolerance * d_top)
    )


@functools.partial(jax.jit, static_argnames="tolerance")
def relative_to_rest(
    points: jax.Array,
    point_mask: jax.Array,
    part_mask: jax.Array,
    centers: jax.Array,
    translation: jax.Array,
    quaternion: jax.Array,
    *,
    tolerance: float = 0.1,
) -> tuple[jax.Array, jax.Array]:
    """Every pose composed with the inverse of the common motion of "the rest": the segments
    :func:`one_motion_segments` does not keep (same arguments).

    In a frame the object itself defines (its bounding box), "part A moved by ``M``" and "part
    B moved by ``M^-1``, the whole then moved by ``M``" are one observation; a model trained
    with a loss in that frame hedges between the readings and spreads the repair over both
    parts (a two-part mug's body and handle each moved part of the way). Only the motion of the
    kept segments *relative to the rest* is observed, and that is what this keeps: the rest's
    motion is the least-squares rigid fit (:func:`repair_jax.geometry.kabsch`) of its points
    onto where their own poses put them, ``x -> R_r (x - c_r) + c_r + t_r``, and each pose
    ``x -> R (x - c) + c + t`` becomes ``x -> R_r^T (R (x - c) + c + t - c_r - t_r) + c_r``
    (about the same centre ``c``). The rest then keeps only its own non-rigid jitter, which
    :func:`keep_one_motion` drops. An object whose rest has fewer than 3 real points keeps its
    poses.

    Args:
      points: ``[..., P, N, 3]`` damaged segment points; point_mask: ``[..., P, N]`` bool;
        part_mask: ``[..., P]`` bool; centers: ``[..., P, 3]`` (each pose acts about its centre).
      translation: ``[..., P, 3]``; quaternion: ``[..., P, 4]``, the model's poses.
      tolerance: as :func:`one_motion_segments` (which segments are kept).

    Returns:
      ``(translation [..., P, 3], quaternion [..., P, 4])``.
    """
    point_mask = point_mask & part_mask[..., None]
    keep = one_motion_segments(
        points, point_mask, part_mask, centers, translation, quaternion, tolerance=tolerance
    )
    own = geometry.apply_pose_about(points, centers, translation, quaternion)
    rest = point_mask & ~keep[..., None]  # [..., P, N]
    flat = lambda a: a.reshape(*a.shape[:-3], -1, a.shape[-1])  # noqa: E731
    src, dst, m = flat(points), flat(own), rest.reshape(*rest.shape[:-2], -1)
    t_r, q_r = geometry.kabsch(src, dst, m)  # [..., 3], [..., 4]
    w = m.astype(points.dtype)[..., None]
    c_r = jnp.sum(src * w, -2) / jnp.maximum(jnp.sum(w, -2), 1.0)  # [..., 3]
    r_inv = geometry.quat_conjugate(q_r)[..., None, :]  # [..., 1, 4]
    moved_centre = centers + translation - c_r[..., None, :] - t_r[..., None, :]
    new_t = geometry.rotate_points(moved_centre, r_inv[..., 0, :]) + c_r[..., None, :] - centers
    new_q = geometry.quat_multiply(jnp.broadcast_to(r_inv, quaternion.shape), quaternion)
    new_q = jnp.where(new_q[..., :1] < 0, -new_q, new_q)
    enough = (jnp.sum(m, -1) >= 3)[..., None, None]
    return jnp.where(enough, new_t, translation), jnp.where(enough, new_q, quaternion)


@functools.partial(jax.jit, static_argnames="tolerance")
def keep_one_motion(
    points: jax.Array,
    point_mask: jax.Array,
    part_mask: jax.Array,
    centers: jax.Array,
    translation: jax.Array,
    quaternion: jax.Array,
    *,
    tolerance: float = 0.1,
) -> tuple[jax.Array, jax.Array]:
    """Keep only the largest predicted rigid motion; every other segment gets the identity.

    The repair task's prior is that *one* part was moved or turned. The segment the model moves
    most (mean point displacement) defines that motion; a segment keeps its own pose only when it
    is that segment or when the top segment's world-frame motion, applied to it, lands within
    ``tolerance`` x (the top displacement) of where its own pose puts it (an automatic
    segmentation can split the damaged part into several segments that move together). All other
    predicted motions, the small jitter on intact parts and the "repairs" of unfamiliar but intact
    parts, are dropped.

    Args:
      points: ``[..., P, N, 3]`` damaged segment points; point_mask: ``[..., P, N]`` bool;
        part_mask: ``[..., P]`` bool; centers: ``[..., P, 3]`` (each pose acts about its centre).
      translation: ``[..., P, 3]``; quaternion: ``[..., P, 4]``, the model's poses.
      tolerance: relative motion mismatch under which a segment joins the top one's motion.

    Returns:
      ``(translation [..., P, 3], quaternion [..., P, 4])``.
    """
    keep = one_motion_segments(
        points, point_mask, part_mask, centers, translation, quaternion, tolerance=tolerance
    )
    identity = jnp.asarray((1.0, 0.0, 0.0, 0.0), quaternion.dtype)
    return (
        jnp.where(keep[..., None], translation, 0.0),
        jnp.where(keep[..., None], quaternion, identity),
    )


def batch_metrics(batch: RepairBatch, translation, quaternion) -> dict[str, np.ndarray]:
    """Per-object repair metrics (:func:`repair_jax.metrics.repair_metrics`, jitted) of a
    stacked batch and its predicted poses ``translation [B, P, 3]``, ``quaternion [B, P, 4]``:
    ``{metric: [B]}``."""
    m = _metrics(
        batch.points,
        batch.target,
        batch.point_mask,
        batch.part_mask,
        batch.centers,
        translation,
        quaternion,
    )
    return {k: np.asarray(v) for k, v in jax.device_get(m).items()}


def evaluate(predict_fn, batch: RepairBatch, size: int) -> dict[str, float]:
    """Mean repair metrics (:func:`repair_jax.metrics.repair_metrics`) over the objects of a
    stacked batch, predicted in chunks of ``size``.

    Args:
      predict_fn: ``predict_fn(chunk) -> (t [size, P, 3], q [size, P, 4])`` (jitted by the caller).
      batch: a :class:`RepairBatch` with a leading ``[B]``.
      size: objects per call.

    Returns:
      ``{metric: mean over the B objects}`` plus ``count`` (B); a rate that an object lacks
      (NaN, e.g. untouched-part success without untouched segments) is averaged over the
      objects that have it.
    """
    rows = []
    for chunk, real in parts_lib.chunks(batch, size):
        t, q = predict_fn(chunk)
        rows.append({k: v[:real] for k, v in batch_metrics(chunk, t, q).items()})
    out = {k: _nanmean(np.concatenate([r[k] for r in rows])) for k in rows[0]}
    out["count"] = int(batch.points.shape[0])
    return out


def _nanmean(values: np.ndarray) -> float:
    """Mean over the objects that have the metric (NaN only if none has)."""
    values = np.asarray(values, np.float64)
    ok = np.isfinite(values)
    return float(np.mean(values[ok])) if ok.any() else float("nan")


_metrics = jax.jit(metrics_lib.repair_metrics_batched)
