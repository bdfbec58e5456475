"""The reconstruction loss of the repair task (no pose label)."""

from __future__ import annotations

import jax.numpy as jnp

from repair_jax import geometry, losses
from repair_jax.repair.prepare import RepairBatch, model_inputs

# A segment counts as damaged when one of its points lies farther than this from its target
# (frame units, objects of extent about 1; the protocol's damage moves a part by 0.1 or turns it
# by 15 degrees at least, so an undamaged segment, whose points are its targets, is at 0).
DAMAGE_TOL = 1e-4


def damaged_segments(batch: RepairBatch) -> jnp.ndarray:
    """``[..., P] bool``: the real segments whose damaged points differ from their targets."""
    pmask = batch.point_mask & batch.part_mask[..., None]
    gap = jnp.linalg.norm(batch.points - batch.target, axis=-1)
    return jnp.max(jnp.where(pmask, gap, 0.0), axis=-1) > DAMAGE_TOL


def repair_loss(
    name: str = "chamfer",
    *,
    object_weight: float = 0.0,
    object_points: int = 64,
    damaged_weight: float = 0.0,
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
    """
    dist = losses.distance_fn(
        name, losses.SinkhornSettings(**distance_kwargs) if distance_kwargs else None
    )

    def loss_fn(model, params, batch: RepairBatch, rng):
        del rng
        t, q = model.apply(params, *model_inputs(batch))
        repaired = geometry.apply_pose_about(batch.points, batch.centers, t, q)
        pmask = batch.point_mask & batch.part_mask[..., None]
        per_part = dist(repaired, batch.target, pmask, pmask)  # [B, P]
        w = batch.part_mask.astype(per_part.dtype)
        if damaged_weight:
            w = w * (1.0 + damaged_weight * damaged_segments(batch).astype(w.dtype))
        part_term = jnp.sum(per_part * w) / jnp.maximum(jnp.sum(w), 1.0)
        loss = part_term
        metrics = {"part_loss": part_term}
        if object_weight:
            k = min(object_points, batch.points.shape[-2])
            flat = lambda a: a[..., :k, :].reshape(*a.shape[:-3], -1, 3)  # noqa: E731
            fm = pmask[..., :k].reshape(*pmask.shape[:-2], -1)
            obj_term = jnp.mean(dist(flat(repaired), flat(batch.target), fm, fm))
            loss = loss + object_weight * obj_term
            metrics["object_loss"] = obj_term
        return loss, metrics

    return loss_fn
