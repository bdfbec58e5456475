"""Iterative refinement: apply the predicted repair, ask the model again, compose.

A part-pose model trained on damaged objects, given an object it has just repaired, asks for a
small correction where its first answer fell short (a part placed near, but not at, its
contact), and for nothing where the first answer was right. :func:`refine_poses` keeps the
segments the one-motion prior (:func:`~repair_jax.repair.evaluate.keep_one_motion`) moves,
applies their poses, rebuilds the part graph of the repaired object, predicts again and
composes the second pose with the first on those segments only: a pass cannot start moving a
part the first answer left in place. A round whose correction is larger than the motion before
it ends that object's refinement (``contraction``): on objects with redundant parts, a model
that "repairs" an intact part keeps pushing it, and unbounded rounds carried such parts away.
Measured on the held-out procedural test sets, and the defaults chosen there:
``docs/any_frame/refine/``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import geometry
from repair_jax import parts as parts_lib
from repair_jax.repair.choices import resolve_recorded
from repair_jax.repair.evaluate import one_motion_segments

#: Refinement passes of a checkpoint whose config records no ``inference.refine`` (the
#: shipped ``tables`` records 6; ``chairs`` and ``mugs`` record 0, measured:
#: ``docs/any_frame/refine/``).
DEFAULT_REFINE_PASSES = 0
#: :func:`refine_poses`' default ``contraction``: a round whose correction is larger than the
#: motion before it ends that object's refinement.
DEFAULT_CONTRACTION = 1.0

_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)


def repaired_batch(stacked, translation, quaternion, budgets: parts_lib.Budgets):
    """``stacked`` (padded objects ``[B, P, N, 3]`` in a model's frame) with the poses
    ``translation [B, P, 3]``, ``quaternion [B, P, 4]`` (about ``stacked.centers``) applied:
    points moved, padding kept at 0, centres the moved segments' means, and the part graph of
    the repaired objects (``budgets.adjacency``; a ``"full"`` graph is kept)."""
    repaired, centers = _moved_points_and_centers(
        stacked.points,
        stacked.point_mask,
        stacked.part_mask,
        stacked.centers,
        translation,
        quaternion,
    )
    repaired = np.asarray(repaired, np.float32)
    adjacency = np.asarray(stacked.adjacency)
    if budgets.adjacency != "full":
        adjacency = np.stack(
            [
                parts_lib.padded_part_adjacency(
                    repaired[i],
                    stacked.point_mask[i],
                    stacked.part_mask[i],
                    adjacency=budgets.adjacency,
                    contact_tol=budgets.contact_tol,
                )
                for i in range(repaired.shape[0])
            ]
        )
    centers = np.where(stacked.part_mask[..., None], np.asarray(centers), 0.0)
    return stacked._replace(
        points=repaired, centers=centers.astype(np.float32), adjacency=adjacency
    )


@jax.jit
def _moved_points_and_centers(points, point_mask, part_mask, centers, translation, quaternion):
    """``points [B, P, N, 3]`` moved by the poses about ``centers`` (padding 0) and the moved
    segments' means ``[B, P, 3]``: one program per shape, not one per primitive."""
    w = (point_mask & part_mask[..., None]).astype(points.dtype)
    moved = geometry.apply_pose_about(points, centers, translation, quaternion)
    repaired = jnp.where(point_mask[..., None], moved, 0.0)
    means = jnp.sum(repaired * w[..., None], -2) / jnp.maximum(w.sum(-1)[..., None], 1.0)
    return repaired, means


@jax.jit
def compose_poses(first, second, centers, second_centers):
    """The pose about ``centers`` of "``first`` (about ``centers``), then ``second`` (about
    ``second_centers``)": ``q = q2 q1`` and ``t = R2 (c + t1 - c2) + c2 + t2 - c``.

    Args:
      first, second: ``(translation [..., 3], quaternion [..., 4])``.
      centers, second_centers: ``[..., 3]``.

    Returns:
      ``(translation [..., 3], quaternion [..., 4])`` (jax arrays).
    """
    t1, q1 = map(jnp.asarray, first)
    t2, q2 = map(jnp.asarray, second)
    c, c2 = jnp.asarray(centers), jnp.asarray(second_centers)
    r2 = geometry.quat_to_matrix(q2)
    t = jnp.einsum("...ij,...j->...i", r2, c + t1 - c2) + c2 + t2 - c
    return t, geometry.quat_normalize(geometry.quat_multiply(q2, q1))


def refine_poses(
    predict,
    stacked,
    translation,
    quaternion,
    budgets: parts_lib.Budgets,
    *,
    passes: int = DEFAULT_REFINE_PASSES,
    contraction: float | None = DEFAULT_CONTRACTION,
):
    """``passes`` rounds of "apply the repair, predict again, compose" on the segments the
    one-motion prior keeps.

    Args:
      predict: ``predict(stacked) -> (t [B, P, 3], q [B, P, 4])``, the model's raw poses
        (every segment) of padded objects in its frame.
      stacked: the padded objects (leading ``[B]``: ``points``, ``point_mask``, ``part_mask``,
        ``centers``, ``adjacency``) in the model's frame.
      translation, quaternion: ``[B, P, 3]``, ``[B, P, 4]``: ``predict(stacked)``.
      budgets: the model's budgets (the part graph is rebuilt after every pass).
      passes: rounds (0: the poses come back as given).
      contraction: None: every round is applied. A number ``r``: an object's round is applied
        only while its correction (mean point displacement of the kept segments) is at most
        ``r`` times the motion before it (the first poses', then the last applied
        correction); its first larger one ends that object's refinement.

    Returns:
      ``(translation [B, P, 3], quaternion [B, P, 4], kept [B, P] bool)`` (numpy float32):
      the refined poses of the ``kept`` segments (those
      :func:`~repair_jax.repair.evaluate.keep_one_motion` keeps of the first poses), the first
      poses of every other segment.
    """
    if not _is_count(passes):
        raise ValueError(f"refine_poses: passes must be an integer >= 0, got {passes!r}")
    t0 = np.asarray(translation, np.float32)
    q0 = np.asarray(quaternion, np.float32)
    pts, pm = jnp.asarray(stacked.points), jnp.asarray(stacked.point_mask)
    km, c = jnp.asarray(stacked.part_mask), jnp.asarray(stacked.centers)
    kept = one_motion_segments(pts, pm, km, c, jnp.asarray(t0), jnp.asarray(q0))
    identity = jnp.asarray(_IDENTITY_Q, jnp.float32)
    t = jnp.where(kept[..., None], t0, 0.0)
    q = jnp.where(kept[..., None], q0, identity)
    kept_points = pm & kept[..., None]
    if contraction is not None:
        before = mean_motion(pts, kept_points, c, t, q)
        active = jnp.ones(before.shape, bool)
    for _ in range(int(passes)):
        again = repaired_batch(stacked, t, q, budgets)
        t2, q2 = predict(again)
        t2 = jnp.where(kept[..., None], jnp.asarray(t2), 0.0)
        q2 = jnp.where(kept[..., None], jnp.asarray(q2), identity)
        if contraction is not None:
            step = mean_motion(
                jnp.asarray(again.points), kept_points, jnp.asarray(again.centers), t2, q2
            )
            active = active & (step <= contraction * before)
            before = jnp.where(active, step, before)
            t2 = jnp.where(active[:, None, None], t2, 0.0)
            q2 = jnp.where(active[:, None, None], q2, identity)
        t, q = compose_poses((t, q), (t2, q2), c, again.centers)
    kept_np = np.asarray(kept)
    return (
        np.where(kept_np[..., None], np.asarray(t), t0).astype(np.float32),
        np.where(kept_np[..., None], np.asarray(q), q0).astype(np.float32),
        kept_np,
    )


def keep_refined(translation, quaternion, kept):
    """The one-motion prior after :func:`refine_poses`: the ``kept [B, P]`` segments' poses,
    the identity elsewhere (numpy float32)."""
    k = np.asarray(kept, bool)[..., None]
    t = np.where(k, np.asarray(translation), 0.0).astype(np.float32)
    q = np.where(k, np.asarray(quaternion), np.asarray(_IDENTITY_Q)).astype(np.float32)
    return t, q


def refined_predictor(
    predict,
    budgets: parts_lib.Budgets,
    *,
    passes: int,
    moved_parts: str,
    contraction: float | None = DEFAULT_CONTRACTION,
):
    """``predict`` (raw poses of padded objects in the model's frame) followed by
    :func:`refine_poses` (``passes``, ``contraction``); ``moved_parts="one"`` then keeps only
    the refined segments (:func:`keep_refined`). ``passes=0`` and ``"one"`` give
    :func:`~repair_jax.repair.evaluate.keep_one_motion` of the raw poses."""
    if moved_parts not in ("all", "one"):
        raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")

    def run(batch):
        t, q = predict(batch)
        t, q, kept = refine_poses(
            predict, batch, t, q, budgets, passes=passes, contraction=contraction
        )
        return keep_refined(t, q, kept) if moved_parts == "one" else (t, q)

    return run


def resolve_passes(refine, config: dict | None) -> int:
    """The refinement passes of a model: ``refine`` when given (checked), else its checkpoint
    ``config``'s ``inference.refine`` (a shipped checkpoint records there the choice its
    measurements made, ``docs/any_frame/refine/``), else :data:`DEFAULT_REFINE_PASSES`."""
    return resolve_recorded(refine, config, "refine", checked_passes)


def checked_passes(refine) -> int:
    """``Repairer(refine=...)``: None gives :data:`DEFAULT_REFINE_PASSES`; an integer >= 0 is
    kept; anything else is a ``ValueError``."""
    if refine is None:
        return DEFAULT_REFINE_PASSES
    if not _is_count(refine):
        raise ValueError(f"refine must be an integer >= 0 (refinement passes), got {refine!r}")
    return int(refine)


def _is_count(value) -> bool:
    """An integer >= 0 (numpy integers too; not a bool)."""
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= 0


@jax.jit
def mean_motion(points, point_mask, centers, translation, quaternion):
    """``[B]`` the mean displacement of the masked points under the poses.

    Args:
      points: ``[B, P, N, 3]``; point_mask: ``[B, P, N]`` bool (real points of real parts);
        centers: ``[B, P, 3]``; translation: ``[B, P, 3]``; quaternion: ``[B, P, 4]`` (poses
        about ``centers``).
    """
    moved = geometry.apply_pose_about(points, centers, translation, quaternion)
    w = point_mask.astype(points.dtype)
    disp = jnp.linalg.norm(moved - points, axis=-1) * w
    return jnp.sum(disp, (-2, -1)) / jnp.maximum(jnp.sum(w, (-2, -1)), 1.0)
