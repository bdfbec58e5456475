"""The box experiment's batch and losses: a pose applied to the reference, scored against the input.

* :class:`PoseBatch`: the manipulated clouds and the reference clouds the pose moves.
* :func:`pose_loss`: one pose per example (the seed's loss, Chamfer or Sinkhorn EMD by name).
* :func:`multi_hypothesis_loss`: ``K`` pose hypotheses trained winner-takes-all.

Both return ``loss_fn(model, params, batch, rng) -> (loss, metrics)`` for
:func:`repair_jax.train.make_train_step`, work for any leading dims (``[B]`` clouds or
``[B, P]`` parts) and log ``l2``, the distance between the centroids of reconstruction and input
(the seed's "l2").
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from repair_jax import losses
from repair_jax.geometry import apply_pose
from repair_jax.nn.pointnet import masked_centroid


@flax.struct.dataclass
class PoseBatch:
    """A batch for pose regression by reconstruction (any leading dims ``[...]``, e.g. ``[B]``).

    Fields:
      points: ``[..., N, 3]`` float32, the input (manipulated) clouds the model sees.
      mask: ``[..., N]`` bool, True for real input points.
      reference: ``[..., M, 3]`` float32, the clouds the predicted pose is applied to.
      reference_mask: ``[..., M]`` bool.
      valid: ``[...]`` bool, False for padded examples/parts (excluded from the loss).
    """

    points: jax.Array
    mask: jax.Array
    reference: jax.Array
    reference_mask: jax.Array
    valid: jax.Array


def predict_pose(model, params, batch: PoseBatch) -> tuple[jax.Array, jax.Array]:
    """The model's pose ``(t [..., 3], q [..., 4])`` for a :class:`PoseBatch`."""
    ref_centroid = masked_centroid(batch.reference, batch.reference_mask)
    return model.apply(params, batch.points, batch.mask, ref_centroid)


def _centroid_l2(recon: jax.Array, batch: PoseBatch, count: jax.Array) -> jax.Array:
    """Mean over valid examples of ``|centroid(recon) - centroid(points)|``; ``recon`` is
    ``[..., M, 3]`` (the reference posed), ``count`` the number of valid examples."""
    c_recon = masked_centroid(recon, batch.reference_mask)
    c_in = masked_centroid(batch.points, batch.mask)
    l2 = jnp.sqrt(jnp.sum((c_recon - c_in) ** 2, axis=-1) + 1e-20)
    return jnp.sum(l2 * batch.valid.astype(l2.dtype)) / count


def pose_loss(name: str, sinkhorn: losses.SinkhornSettings | None = None):
    """Reconstruction loss ``loss_fn(model, params, batch, rng) -> (loss, metrics)``.

    ``loss = masked mean over valid examples of D(apply_pose(reference, t, q), points)`` with
    ``D`` the distance named ``name`` (see :func:`repair_jax.losses.distance_fn`; ``sinkhorn``:
    the EMD solver's settings, None for the defaults). Metrics: ``l2``.
    """
    dist = losses.distance_fn(name, sinkhorn)

    def loss_fn(model, params, batch: PoseBatch, rng):
        del rng
        t, q = predict_pose(model, params, batch)
        recon = apply_pose(batch.reference, t, q)
        d = dist(recon, batch.points, batch.reference_mask, batch.mask)  # [...]
        valid = batch.valid.astype(d.dtype)
        count = jnp.maximum(jnp.sum(valid), 1.0)
        return jnp.sum(d * valid) / count, {"l2": _centroid_l2(recon, batch, count)}

    return loss_fn


def hypothesis_distances(dist, t, q, points, mask, reference, reference_mask) -> jax.Array:
    """Distance of each pose hypothesis' reconstruction to the input.

    Args:
      dist: batched cloud distance ``fn(x, y, x_mask, y_mask) -> [...]``.
      t, q: ``[..., K, 3]``, ``[..., K, 4]`` hypotheses.
      points, mask: ``[..., N, 3]``, ``[..., N]`` the input.
      reference, reference_mask: ``[..., M, 3]``, ``[..., M]`` the cloud the poses move.

    Returns:
      ``[..., K]``: ``dist(apply_pose(reference, t_k, q_k), points)``.
    """
    recon = apply_pose(reference[..., None, :, :], t, q)  # [..., K, M, 3]
    lead = recon.shape[:-2]
    pts = jnp.broadcast_to(points[..., None, :, :], (*lead, *points.shape[-2:]))
    pm = jnp.broadcast_to(mask[..., None, :], (*lead, mask.shape[-1]))
    rm = jnp.broadcast_to(reference_mask[..., None, :], (*lead, reference_mask.shape[-1]))
    return dist(recon, pts, rm, pm)


def select_hypothesis(t, q, d) -> tuple[jax.Array, jax.Array]:
    """The hypothesis with the smallest ``d`` per example: ``[..., K, 3], [..., K, 4], [..., K]``
    -> ``(t [..., 3], q [..., 4])``."""
    k = jnp.argmin(d, axis=-1)[..., None, None]
    return (
        jnp.take_along_axis(t, k, axis=-2)[..., 0, :],
        jnp.take_along_axis(q, k, axis=-2)[..., 0, :],
    )


def multi_hypothesis_loss(
    name: str,
    mean_weight: float = 0.05,
    reference_centroid=None,
    sinkhorn: losses.SinkhornSettings | None = None,
):
    """Winner-takes-all reconstruction loss for a pose model with ``K >= 1`` hypotheses.

    Per example ``min_k D_k + mean_weight * mean_k D_k`` (no mean term for ``K = 1``) with
    ``D_k`` the distance (named as in :func:`repair_jax.losses.distance_fn`, ``sinkhorn`` its
    EMD settings) between the reference posed by hypothesis ``k`` and the input; the small mean
    term keeps the losing hypotheses trained. ``reference_centroid`` (``[3]``): the centroid
    given to the model (``translation_mode="centroid"``); None: the batch reference's.
    Metrics: ``l2`` of the winning hypothesis (as :func:`pose_loss`).
    Returns ``loss_fn(model, params, batch, rng) -> (loss, metrics)`` for ``make_train_step``.
    """
    if mean_weight < 0:
        raise ValueError(f"mean_weight must be >= 0, got {mean_weight}")
    dist = losses.distance_fn(name, sinkhorn)

    def loss_fn(model, params, batch: PoseBatch, rng):
        del rng
        c = reference_centroid
        if c is None:
            c = masked_centroid(batch.reference, batch.reference_mask)
        t, q = model.apply(params, batch.points, batch.mask, jnp.asarray(c, jnp.float32))
        if t.ndim == batch.points.ndim - 1:  # one hypothesis: [B, 3] -> [B, 1, 3]
            t, q = t[..., None, :], q[..., None, :]
        d = hypothesis_distances(
            dist, t, q, batch.points, batch.mask, batch.reference, batch.reference_mask
        )
        w = mean_weight if d.shape[-1] > 1 else 0.0
        per = jnp.min(d, axis=-1) + w * jnp.mean(d, axis=-1)
        valid = batch.valid.astype(per.dtype)
        count = jnp.maximum(jnp.sum(valid), 1.0)
        tw, qw = select_hypothesis(t, q, jax.lax.stop_gradient(d))
        recon = apply_pose(batch.reference, tw, qw)
        return jnp.sum(per * valid) / count, {"l2": _centroid_l2(recon, batch, count)}

    return loss_fn
