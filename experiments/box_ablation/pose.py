"""The box experiment's batch and losses: a pose applied to the reference, scored against the input.

* :class:`PoseBatch`: the manipulated clouds and the reference clouds the pose moves.
* :func:`pose_loss`: one pose per example (the seed's loss, Chamfer or Sinkhorn EMD by name).
* :func:`multi_hypothesis_loss`: ``K`` pose hypotheses trained winner-takes-all.
* :func:`predict_eval`: the poses of an eval set at inference (best-fitting hypothesis and
  test-time rotation, :func:`cube_rotations`).

Both return ``loss_fn(model, params, batch, rng) -> (loss, metrics)`` for
:func:`repair_jax.train.make_train_step`, work for any leading dims (``[B]`` clouds or
``[B, P]`` parts) and log ``l2``, the distance between the centroids of reconstruction and input
(the seed's "l2").
"""

from __future__ import annotations

import functools

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import losses
from repair_jax.geometry import (
    apply_pose,
    box_symmetries,
    quat_conjugate,
    quat_multiply,
    rotate_points,
)
from repair_jax.nn.pointnet import HYPOTHESIS_ROTATIONS, masked_centroid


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


# --------------------------------------------------------------------------------------------
# Inference: the model's poses for an eval set, with hypotheses and test-time rotations
# --------------------------------------------------------------------------------------------


def cube_rotations() -> np.ndarray:
    """The 24 rotations of the cube group, ``[24, 4]`` quaternions, identity first.

    Each of the 6 axis assignments (:data:`repair_jax.nn.pointnet.HYPOTHESIS_ROTATIONS`) composed
    with each of the box's 4 symmetries (:func:`repair_jax.geometry.box_symmetries`), ordered
    so that the first 6 are the axis assignments themselves.
    """
    a = jnp.asarray(HYPOTHESIS_ROTATIONS)[None, :, :]
    return np.asarray(quat_multiply(a, box_symmetries()[:, None, :])).reshape(-1, 4)


@functools.partial(jax.jit, static_argnums=(0,))
def _predict_chunk(model, params, ref, t, q, idx, aug_q):
    # params are an argument (not a closure constant): one compile per model and chunk shape.
    sub = ref[idx]
    pts = apply_pose(sub, t, q)  # [B, N, 3], the input the model sees
    b = pts.shape[0]
    pts_a = rotate_points(pts[:, None], aug_q[None])  # [B, A, N, 3]
    # The full reference's centroid (a constant of the experiment), never the subset's.
    tp, qp = model.apply(params, pts_a, jnp.ones(pts_a.shape[:-1], bool), jnp.mean(ref, 0))
    if getattr(model, "hypotheses", 1) == 1:
        tp, qp = tp[..., None, :], qp[..., None, :]  # [B, A, K, 3/4]
    # Undo the input rotation: A x = R' ref + t'  =>  x = A^-1 R' ref + A^-1 t'.
    inv = quat_conjugate(aug_q)[None, :, None, :]
    qp = quat_multiply(inv, qp).reshape(b, -1, 4)
    tp = rotate_points(tp[..., None, :], inv)[..., 0, :].reshape(b, -1, 3)
    if tp.shape[1] == 1:
        return tp[:, 0], qp[:, 0]
    full = jnp.broadcast_to(ref, (b, *ref.shape))
    d = hypothesis_distances(
        losses.chamfer_distance_batched,
        tp,
        qp,
        pts,
        jnp.ones(pts.shape[:-1], bool),
        full,
        jnp.ones(full.shape[:-1], bool),
    )
    return select_hypothesis(tp, qp, d)


def predict_eval(model, params, reference, t, q, idx, chunk: int = 64, test_rotations: int = 1):
    """Predicted poses for an eval set (model fed the ``idx`` subsets). -> ``(t, q)`` numpy.

    The model's reference centroid is that of the full ``reference`` (the subset's would leak
    which reference points the input was drawn from). With several candidate poses, per
    example the candidate whose posed *full* reference cloud has the smallest Chamfer distance
    to the input is returned: a function of the input (and the fixed reference) only, never of
    the true pose. Candidates: the ``K = model.hypotheses`` outputs for each of the first
    ``test_rotations`` input rotations of :func:`cube_rotations` (test-time augmentation: the
    model sees ``A x`` and its poses are mapped back by ``A^-1``).
    """
    if not 1 <= test_rotations <= 24:
        raise ValueError(f"test_rotations must be in [1, 24], got {test_rotations}")
    ref = jnp.asarray(reference, jnp.float32)
    aug = jnp.asarray(cube_rotations()[:test_rotations])
    outs = [
        _predict_chunk(
            model, params, ref, t[i : i + chunk], q[i : i + chunk], idx[i : i + chunk], aug
        )
        for i in range(0, len(t), chunk)
    ]
    return (
        np.concatenate([np.asarray(o[0]) for o in outs]),
        np.concatenate([np.asarray(o[1]) for o in outs]),
    )
