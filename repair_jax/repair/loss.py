"""The reconstruction loss of the repair task (no pose label)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from repair_jax import geometry, losses
from repair_jax.nn.pointnet import masked_centroid
from repair_jax.repair.prepare import RepairBatch, model_inputs

# A segment counts as damaged when one of its points lies farther than this from its target
# (frame units, objects of extent about 1; the protocol's damage moves a part by 0.1 or turns it
# by 15 degrees at least, so an undamaged segment, whose points are its targets, is at 0).
DAMAGE_TOL = 1e-4
# A segment's damage counts as one rigid motion when its Kabsch fit (targets -> points) leaves
# no point farther than this (float32 fits of exact rigid copies leave about 1e-6).
RIGID_TOL = 1e-3
# How many damaged segments :func:`whole_motion_readings` offers as other readings.
READINGS = 2


def _displacement(batch: RepairBatch) -> jnp.ndarray:
    """``[..., P]``: each segment's largest distance of a real point from its target (0 for
    padded segments)."""
    pmask = batch.point_mask & batch.part_mask[..., None]
    gap = jnp.linalg.norm(batch.points - batch.target, axis=-1)
    return jnp.max(jnp.where(pmask, gap, 0.0), axis=-1)


def damaged_segments(batch: RepairBatch) -> jnp.ndarray:
    """``[..., P] bool``: the real segments whose damaged points differ from their targets."""
    return _displacement(batch) > DAMAGE_TOL


def _segment(a: jnp.ndarray, idx: jnp.ndarray) -> jnp.ndarray:
    """Segment ``idx [...]`` of ``a [..., P, *rest]``: ``[..., *rest]``."""
    i = idx.reshape(idx.shape + (1,) * (a.ndim - idx.ndim))
    return jnp.squeeze(jnp.take_along_axis(a, i, axis=idx.ndim), axis=idx.ndim)


def whole_motion_readings(
    batch: RepairBatch, max_tilt_deg: float, readings: int = READINGS
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(targets [K, ..., P, N, 3], valid [K, ...] bool)``: the other readings of a damaged cloud.

    A cloud whose segment ``s`` was moved by ``M`` (``points_s = M target_s``) is, in a frame
    the cloud itself defines (position, scale and yaw unknown), also the undamaged object moved
    by ``M`` as a whole with every *other* segment moved by ``M^-1``: its targets ``M target``.
    Where ``M`` tilts the up axis (z) the second object would stand tilted, so the readings
    differ; where it does not they are one observation with two answers (a two-part mug's body
    moved, or its handle moved the other way). For the ``readings`` segments displaced most,
    ``M`` is the Kabsch fit of the segment's targets onto its points; a reading is valid when
    the segment is real and damaged with at least 3 real points, the fit is rigid (every point
    within :data:`RIGID_TOL`) and ``M`` turns z by under ``max_tilt_deg``. Meant for examples in
    a frame the damaged cloud defines (``DamageSampler(frame_jitter_deg=...)``, an any-frame
    fine-tune); in a fixed frame the two readings are different answers.
    """
    pmask = batch.point_mask & batch.part_mask[..., None]
    disp, top = jax.lax.top_k(_displacement(batch), readings)  # [..., K] each
    cos_max = jnp.cos(jnp.radians(max_tilt_deg))
    targets, valid = [], []
    for k in range(readings):
        idx = top[..., k]
        src, dst, m = (_segment(a, idx) for a in (batch.target, batch.points, pmask))
        t, q = geometry.kabsch(src, dst, m)  # about the targets' centroid c
        c = masked_centroid(src, m)  # [..., 3]
        fit = geometry.apply_pose_about(src, c, t, q)
        residual = jnp.max(jnp.where(m, jnp.linalg.norm(fit - dst, axis=-1), 0.0), -1)
        up = geometry.quat_to_matrix(q)[..., 2, 2]
        enough = jnp.sum(m, -1) >= 3  # fewer points leave any rotation a perfect fit
        valid.append((disp[..., k] > DAMAGE_TOL) & enough & (residual < RIGID_TOL) & (up > cos_max))
        flat = batch.target.reshape(*batch.target.shape[:-3], -1, 3)
        moved = geometry.apply_pose_about(flat, c, t, q).reshape(batch.target.shape)
        targets.append(jax.lax.stop_gradient(moved))
    return jnp.stack(targets), jnp.stack(valid)


def repair_loss(
    name: str = "chamfer",
    *,
    object_weight: float = 0.0,
    object_points: int = 64,
    damaged_weight: float = 0.0,
    either_reading_deg: float = 0.0,
    **distance_kwargs,
):
    """The reconstruction loss ``loss_fn(model, params, batch, rng) -> (loss, metrics)``.

    ``batch`` is a :class:`~repair_jax.repair.prepare.RepairBatch` with a leading ``[B]``
    (``points``/``target [B, P, N, 3] float32``, ``point_mask [B, P, N] bool``,
    ``part_mask [B, P] bool``); ``loss`` is a scalar.

    ``loss = weighted mean over real segments of D(repaired segment, undamaged segment)
    + object_weight * D(repaired object, undamaged object)``, a segment weighing
    ``1 + damaged_weight`` when it is damaged (:func:`damaged_segments`: its points are not its
    targets, known from the training pair itself) and 1 otherwise; ``D`` is Chamfer
    (``"chamfer"``) or Sinkhorn EMD (``"emd"``); the object term uses the first
    ``object_points`` slots of every segment (slots are in random order) to stay cheap. No pose
    label is used.

    ``either_reading_deg > 0``: each example's loss (its part and object terms) is the least
    over its readings, the undamaged object and the ones :func:`whole_motion_readings` finds
    (damage that turns the up axis by under this many degrees): in a frame the damaged cloud
    defines, a two-part object's "this part moved" and "the other part moved back, the whole
    moved" are the same cloud, and a loss against one of them teaches the model to hedge
    between the two. Not with ``damaged_weight`` (which reading's damaged segment would weigh?).
    """
    if either_reading_deg and damaged_weight:
        raise ValueError("repair_loss: either_reading_deg and damaged_weight exclude each other")
    if not 0.0 <= either_reading_deg < 90.0:
        raise ValueError(
            f"repair_loss: either_reading_deg must be in [0, 90), got {either_reading_deg}"
        )
    dist = losses.distance_fn(
        name, losses.SinkhornSettings(**distance_kwargs) if distance_kwargs else None
    )

    def terms(repaired, target, pmask, w):
        """``(part [B], object [B])``: each example's share of the part term's weighted sum
        and its object distance (0 without ``object_weight``)."""
        part = jnp.sum(dist(repaired, target, pmask, pmask) * w, -1)  # [B]
        if not object_weight:
            return part, jnp.zeros_like(part)
        k = min(object_points, repaired.shape[-2])
        flat = lambda a: a[..., :k, :].reshape(*a.shape[:-3], -1, 3)  # noqa: E731
        fm = pmask[..., :k].reshape(*pmask.shape[:-2], -1)
        return part, dist(flat(repaired), flat(target), fm, fm)

    def loss_fn(model, params, batch: RepairBatch, rng):
        del rng
        t, q = model.apply(params, *model_inputs(batch))
        repaired = geometry.apply_pose_about(batch.points, batch.centers, t, q)
        pmask = batch.point_mask & batch.part_mask[..., None]
        w = batch.part_mask.astype(repaired.dtype)
        if damaged_weight:
            w = w * (1.0 + damaged_weight * damaged_segments(batch).astype(w.dtype))
        norm = jnp.maximum(jnp.sum(w), 1.0)
        part, obj = terms(repaired, batch.target, pmask, w)  # [B], [B]
        metrics = {}
        if either_reading_deg:
            # Each example's share of the loss under each reading; the least is kept.
            alt, valid = whole_motion_readings(batch, either_reading_deg)  # [K, B, ...]
            alt_part, alt_obj = jax.vmap(lambda a: terms(repaired, a, pmask, w))(alt)
            share = lambda p, o: p / norm + object_weight * o / p.shape[-1]  # noqa: E731
            other = jnp.where(valid, share(alt_part, alt_obj), jnp.inf)  # [K, B]
            pick = jnp.argmin(jnp.concatenate([share(part, obj)[None], other]), axis=0)  # [B]
            choose = lambda own, alts: jnp.take_along_axis(  # noqa: E731
                jnp.concatenate([own[None], alts]), pick[None], axis=0
            )[0]
            part, obj = choose(part, alt_part), choose(obj, alt_obj)
            metrics["other_reading"] = jnp.mean(pick > 0)
        part_term = jnp.sum(part) / norm
        loss = part_term
        metrics["part_loss"] = part_term
        if object_weight:
            obj_term = jnp.mean(obj)
            loss = loss + object_weight * obj_term
            metrics["object_loss"] = obj_term
        return loss, metrics

    return loss_fn
