"""Repair metrics on padded part tensors, each with its convention.

All functions take one example (``[P, N, 3]`` parts) and are ``jax.vmap``-able; padded parts
(``part_mask`` False) and padded points (``point_mask`` False) never count. Chamfer distances
follow :func:`repair_jax.losses.chamfer_distance` (squared NN distances, mean each way, summed).

A part pose acts about the part's centre: ``repaired = R (p - c) + c + t``
(:func:`repair_jax.geometry.apply_pose_about`). The true repair pose of a segment is read off
the known point correspondences (damaged -> undamaged) by :func:`repair_jax.geometry.kabsch`,
so it is defined for automatic segments that straddle two true parts as well.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from repair_jax import geometry, losses

#: Part accuracy threshold of the DGL part-assembly code: a part is placed correctly when its
#: Chamfer distance (squared NN, mean each way, summed) to the target is below this.
PART_CD_THRESHOLD = 0.01

#: A segment counts as damaged when some point of it moved by more than this (object units).
MOVED_TOLERANCE = 1e-4


def _masked_mean(values, mask):
    mask = mask.astype(values.dtype)
    return jnp.sum(values * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def _mean_or_nan(values, mask):
    """Masked mean, NaN when nothing is selected: an object without untouched (or damaged)
    segments has no such rate, and averaging over objects must skip it (``np.nanmean``), not
    count it as 0."""
    return jnp.where(jnp.any(mask), _masked_mean(values, mask), jnp.nan)


def rigid_part_chamfer(repaired: jax.Array, target: jax.Array, point_mask: jax.Array) -> jax.Array:
    """``[P]`` each part's Chamfer distance to ``target`` once the whole object ``repaired`` is
    rigidly aligned onto it (least squares over all real points, correspondences known:
    :func:`repair_jax.geometry.kabsch` about the object's centroid).

    Args:
      repaired, target: ``[P, N, 3]`` the same points, repaired and undamaged.
      point_mask: ``[P, N]`` bool, real points of real parts (padding is ignored everywhere).
    """
    flat_r, flat_t = repaired.reshape(-1, 3), target.reshape(-1, 3)
    fmask = point_mask.reshape(-1)
    w = fmask.astype(repaired.dtype)[:, None]
    centroid = jnp.sum(flat_r * w, 0) / jnp.maximum(jnp.sum(w), 1.0)
    t_all, q_all = geometry.kabsch(flat_r, flat_t, fmask)
    aligned = geometry.apply_pose_about(flat_r, centroid, t_all, q_all).reshape(repaired.shape)
    return losses.chamfer_distance_batched(aligned, target, point_mask, point_mask)


def repair_metrics(
    points: jax.Array,
    target: jax.Array,
    point_mask: jax.Array,
    part_mask: jax.Array,
    centers: jax.Array,
    translation: jax.Array,
    quaternion: jax.Array,
    *,
    threshold: float = PART_CD_THRESHOLD,
) -> dict[str, jax.Array]:
    """Metrics of one repaired object.

    Args:
      points: ``[P, N, 3]`` damaged (input) points per segment.
      target: ``[P, N, 3]`` the same points in the undamaged object.
      point_mask: ``[P, N]`` bool.
      part_mask: ``[P]`` bool.
      centers: ``[P, 3]`` the centre each predicted pose acts about.
      translation: ``[P, 3]`` predicted translations.
      quaternion: ``[P, 4]`` predicted rotations ``(w, x, y, z)``.
      threshold: per-part Chamfer below which a part counts as placed.

    Returns:
      A dict of scalars:

      * ``cd_before`` / ``cd_after``: shape Chamfer of the damaged / repaired cloud to the
        undamaged one (all real points of the object together);
      * ``part_accuracy``: fraction of real parts with part Chamfer below ``threshold`` after
        repair (DGL's part accuracy); ``shape_success``: 1 when every part is;
      * ``moved_success``: fraction of damaged segments placed within ``threshold``;
      * ``untouched_success``: fraction of undamaged segments still within ``threshold``;
      * ``untouched_displacement``: mean distance the model moved points of undamaged segments;
      * ``rotation_error_deg`` / ``translation_error``: geodesic rotation error and centre
        translation error of the damaged segments against their true (Kabsch) repair pose;
      * ``detected``: 1 when the segment the model moves most is a damaged one;
      * ``shape_success_rigid``: 1 when every part is within ``threshold`` once the whole
        repaired object is rigidly aligned onto the undamaged one (least squares over all its
        points, :func:`repair_jax.geometry.kabsch`): the repair up to a motion of the whole
        object, what an input in an unknown frame determines (of a two-part object only the
        parts' relative pose is observed, not which of them moved).

      The rates and errors over damaged (untouched) segments are NaN for an object without
      damaged (untouched) segments, e.g. when an automatic segmentation leaves no segment free
      of damaged points; average them over objects with ``np.nanmean``.
    """
    point_mask = point_mask & part_mask[:, None]
    repaired = geometry.apply_pose_about(points, centers, translation, quaternion)
    flat = lambda a: a.reshape(-1, 3)  # noqa: E731
    fmask = point_mask.reshape(-1)
    cd_before = losses.chamfer_distance(flat(points), flat(target), fmask, fmask)
    cd_after = losses.chamfer_distance(flat(repaired), flat(target), fmask, fmask)
    part_cd = losses.chamfer_distance_batched(repaired, target, point_mask, point_mask)
    placed = (part_cd < threshold) & part_mask

    true_disp = jnp.linalg.norm(target - points, axis=-1)  # [P, N]
    moved = jnp.any((true_disp > MOVED_TOLERANCE) & point_mask, axis=-1) & part_mask
    untouched = part_mask & ~moved
    pred_disp = jnp.linalg.norm(repaired - points, axis=-1)
    pred_disp_part = jnp.sum(pred_disp * point_mask, -1) / jnp.maximum(point_mask.sum(-1), 1)

    t_true, q_true = geometry.kabsch(points, target, point_mask)
    rot_err = jnp.rad2deg(geometry.quat_angle(quaternion, q_true))
    trans_err = jnp.linalg.norm(translation - t_true, axis=-1)
    most_moved = jnp.argmax(jnp.where(part_mask, pred_disp_part, -jnp.inf))

    rigid_cd = rigid_part_chamfer(repaired, target, point_mask)

    return {
        "cd_before": cd_before,
        "cd_after": cd_after,
        "part_accuracy": _masked_mean(placed, part_mask),
        "shape_success": jnp.all(placed | ~part_mask).astype(jnp.float32),
        "moved_success": _mean_or_nan(placed, moved),
        "untouched_success": _mean_or_nan(placed, untouched),
        "untouched_displacement": _mean_or_nan(pred_disp_part, untouched),
        "rotation_error_deg": _mean_or_nan(rot_err, moved),
        "translation_error": _mean_or_nan(trans_err, moved),
        "detected": moved[most_moved].astype(jnp.float32),
        "shape_success_rigid": jnp.all((rigid_cd < threshold) | ~part_mask).astype(jnp.float32),
    }


def repair_metrics_batched(
    points, target, point_mask, part_mask, centers, translation, quaternion, **kw
) -> dict[str, jax.Array]:
    """:func:`repair_metrics` over a leading batch axis ``B``: every input gains ``[B, ...]``
    and every output becomes ``[B]``."""
    fn = lambda *a: repair_metrics(*a, **kw)  # noqa: E731
    return jax.vmap(fn)(points, target, point_mask, part_mask, centers, translation, quaternion)
