"""How the yaw hypotheses of :func:`repair_jax.repair.frame.predict_any_frame` are scored.

A hypothesis' repair is scored by the observed cloud and the model only: its *residual motion*
(:func:`residual_motion`, what the model asks of the segments the one-motion prior drops) plus
its *second-pass motion* (:func:`second_pass_motion`, what the model still asks once the repair
is applied). ``score="decisive"`` divides that by the motion the repair itself makes, so that a
frame in which the model hardly moves anything does not win by doing nothing (measured per
checkpoint, ``docs/any_frame/ratio/``; a checkpoint records its choice as ``inference.score``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import geometry
from repair_jax import parts as parts_lib
from repair_jax.repair.choices import checked_name, resolve_recorded
from repair_jax.repair.evaluate import keep_one_motion
from repair_jax.repair.facing import facing_prior_penalty
from repair_jax.repair.refine import mean_motion, repaired_batch

#: ``predict_any_frame(score=...)``: ``"motion"``, a hypothesis' residual plus second-pass
#: motion; ``"decisive"``, the same divided by the motion its kept repair makes plus
#: :data:`DECISIVE_EPS` (a model that moves nothing in a frame it does not know leaves little
#: residual and second-pass motion too; measured: ``docs/any_frame/ratio/``).
SCORES = ("motion", "decisive")
#: The ``"decisive"`` score's floor on the repair's motion, in the frame's units (the repairs
#: the shipped score chose on the validation tables and chairs move their points by a median
#: 0.020 and 0.017, ``docs/any_frame/ratio/analyze.txt``).
DECISIVE_EPS = 0.005
#: The score of a checkpoint whose config records no ``inference.score`` (the shipped
#: ``tables`` records ``"decisive"``: measured, ``docs/any_frame/ratio/``).
DEFAULT_SCORE = "motion"


def checked_score(score) -> str:
    """``Repairer(score=...)``: None gives :data:`DEFAULT_SCORE`; a name of :data:`SCORES` is
    kept; anything else is a ``ValueError`` naming the valid ones."""
    return checked_name(score, SCORES, DEFAULT_SCORE, "score")


def resolve_score(score, config: dict | None) -> str:
    """How a model's hypotheses are scored (``predict_any_frame(score=...)``): ``score`` when
    given (checked), else its checkpoint ``config``'s ``inference.score``, else
    :data:`DEFAULT_SCORE`."""
    return resolve_recorded(score, config, "score", checked_score)


def residual_motion(points, point_mask, part_mask, centers, translation, quaternion):
    """Mean displacement the poses ask of the segments the one-motion prior drops.

    Args:
      points: ``[..., P, N, 3]``; point_mask: ``[..., P, N]``; part_mask: ``[..., P]``;
        centers: ``[..., P, 3]``; translation: ``[..., P, 3]``; quaternion: ``[..., P, 4]``.

    Returns:
      ``[...]`` the point-weighted mean displacement over the segments
      :func:`~repair_jax.repair.evaluate.keep_one_motion` sets to the identity (0 when it keeps
      every segment), in the frame's units.
    """
    kt, kq = keep_one_motion(points, point_mask, part_mask, centers, translation, quaternion)
    identity = jnp.asarray((1.0, 0.0, 0.0, 0.0), quaternion.dtype)
    # Dropped: set to the identity by the prior (a kept identity pose moves nothing anyway).
    dropped = part_mask & jnp.all(kt == 0.0, -1) & jnp.all(kq == identity, -1)
    moved = geometry.apply_pose_about(points, centers, translation, quaternion)
    w = (point_mask & part_mask[..., None]).astype(points.dtype)
    disp = jnp.linalg.norm(moved - points, axis=-1) * w  # [..., P, N]
    dw = dropped[..., None].astype(points.dtype)
    return jnp.sum(disp * dw, (-2, -1)) / jnp.maximum(jnp.sum(w, (-2, -1)), 1.0)


_residual = jax.jit(residual_motion)


def second_pass_motion(predict, stacked, translation, quaternion, budgets: parts_lib.Budgets):
    """``[B']`` the mean point displacement the model asks of the objects of ``stacked`` once
    repaired by ``(translation, quaternion)`` under the one-motion prior: a repair in the
    model's own facing leaves nothing to move; one in a wrong facing (a chair "repaired" by
    carrying its back to the other side) still looks wrong to it."""
    pts, pm, km, c = stacked.points, stacked.point_mask, stacked.part_mask, stacked.centers
    kt, kq = keep_one_motion(pts, pm, km, c, translation, quaternion)
    again = repaired_batch(stacked, kt, kq, budgets)
    t2, q2 = predict(again)
    mask = np.asarray(pm) & np.asarray(km)[..., None]
    return np.asarray(mean_motion(again.points, mask, again.centers, t2, q2))


def hypothesis_scores(
    predict,
    stacked,
    t,
    q,
    budgets,
    passes: int,
    first=None,
    score: str = "motion",
    facing_prior: str = "none",
) -> np.ndarray:
    """``[B']`` the hypothesis score of poses ``(t [B', P, 3], q [B', P, 4])`` of ``stacked``
    (padded objects, ``points [B', P, N, 3]``): :func:`residual_motion`
    (``first``: of these first-pass poses instead), plus with ``passes=2`` the
    :func:`second_pass_motion` of ``(t, q)``; ``score="decisive"``: divided by the mean motion
    the one-motion repair of the first-pass poses makes plus :data:`DECISIVE_EPS`; plus
    :func:`~repair_jax.repair.facing.facing_prior_penalty` of ``facing_prior``."""
    ft, fq = (jnp.asarray(t), jnp.asarray(q)) if first is None else map(jnp.asarray, first)
    fields = (stacked.points, stacked.point_mask, stacked.part_mask, stacked.centers)
    pts, pm, km, c = (jnp.asarray(x) for x in fields)
    value = np.asarray(_residual(pts, pm, km, c, ft, fq))
    if passes == 2:
        value = value + second_pass_motion(predict, stacked, t, q, budgets)
    if score == "decisive":
        kt, kq = keep_one_motion(pts, pm, km, c, ft, fq)
        made = np.asarray(mean_motion(pts, pm & km[..., None], c, kt, kq))
        value = value / (made + DECISIVE_EPS)
    return value + facing_prior_penalty(stacked, facing_prior)
