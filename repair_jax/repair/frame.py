"""Canonical frames: repair an object given at any position, scale and turn about the up axis.

The models are trained in a canonical frame. A frame is the similarity ``x_c = s R_z(yaw) x + o``
(:class:`Frame`). :func:`bbox_frame` is the canonical frame of a (damaged) cloud for a given yaw:
the cloud turned by ``yaw``, its bounding box centred on x/y, its lowest point on the floor and
its largest extent 1 (:func:`repair_jax.objects.normalize`, applied to what is observed: the
damaged cloud, not the unknown undamaged object). Training (:class:`~repair_jax.repair.sampler.
DamageSampler` with ``frame_jitter_deg``) puts every damaged example in the :func:`bbox_frame`
of a random yaw within the jitter of the generator's facing, so the model learns the frame
inference will give it.

The yaw is not known at inference. :func:`predict_any_frame` tries ``K`` yaw hypotheses
``2 pi k / K``, one of which lies within ``pi / K`` of the object's facing, puts the object in
each hypothesis' :func:`bbox_frame`, predicts, and keeps per object the hypothesis with the
least *residual motion* (:func:`residual_motion`: the mean displacement the model asks of the
segments that the one-motion prior, :func:`~repair_jax.repair.evaluate.keep_one_motion`, drops)
plus *second-pass motion* (:func:`second_pass_motion`: what it still asks once that repair is
applied). In its own facing a model moves the damaged part and leaves the rest, and the repaired
object then looks whole to it; turned away from it, it "repairs" intact parts into the facing
it knows, or carries a part across (a chair's back to the other side) into an object that still
looks wrong. The selection uses the observed cloud and the model only, never a label. Poses
come back in the input's frame (:func:`poses_from_frame`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from repair_jax import geometry
from repair_jax import parts as parts_lib
from repair_jax.repair import up as up_lib
from repair_jax.repair.choices import DEFAULT_UP_HYPOTHESES
from repair_jax.repair.evaluate import keep_one_motion, one_motion_segments
from repair_jax.repair.facing import SNAPPED_YAWS, checked_facing_prior, snapped_yaws
from repair_jax.repair.mirror import mirror_repair
from repair_jax.repair.refine import (
    DEFAULT_CONTRACTION,
    keep_refined,
    refine_poses,
)
from repair_jax.repair.scores import (  # noqa: F401  (re-exported: the scores of this module)
    DECISIVE_EPS,
    DEFAULT_SCORE,
    SCORES,
    _residual,
    checked_score,
    residual_motion,
    resolve_score,
    second_pass_motion,
)
from repair_jax.repair.scores import hypothesis_scores as _scores


class Frame(NamedTuple):
    """The similarity ``x_c = scale * R_z(yaw) T x + offset`` from an input's frame to a model's.

    Fields: ``yaw`` (radians about +z), ``scale`` (> 0), ``offset [3]``, and ``tilt``: None (no
    tilt, the input is z-up) or a ``[3, 3]`` rotation ``T`` applied first (an up axis
    hypothesis for an input turned anyhow in SO(3)).
    """

    yaw: float
    scale: float
    offset: np.ndarray
    tilt: np.ndarray | None = None

    def rotation(self) -> np.ndarray:
        """``[3, 3]`` the rotation ``R_z(yaw) T``."""
        r = yaw_matrix(self.yaw)
        return r if self.tilt is None else r @ np.asarray(self.tilt, np.float64)

    def matrix(self) -> np.ndarray:
        """``[3, 3]`` the linear part ``scale * R_z(yaw) T``."""
        return self.scale * self.rotation()

    def apply(self, x) -> np.ndarray:
        """Points ``[..., 3]`` of the input's frame in this frame (float64)."""
        return np.asarray(x, np.float64) @ self.matrix().T + np.asarray(self.offset, np.float64)

    def invert(self, x) -> np.ndarray:
        """Points ``[..., 3]`` of this frame back in the input's frame (float64)."""
        x = (np.asarray(x, np.float64) - np.asarray(self.offset, np.float64)) / self.scale
        return x @ self.rotation()

    def then(self, other: Frame) -> Frame:
        """The frame ``other(self(x))``."""
        offset = other.scale * (other.rotation() @ np.asarray(self.offset)) + other.offset
        yaw = self.yaw + other.yaw
        tilt = None
        if self.tilt is not None or other.tilt is not None:
            tilt = yaw_matrix(-yaw) @ other.rotation() @ self.rotation()
        return Frame(yaw, self.scale * other.scale, offset, tilt)


IDENTITY = Frame(0.0, 1.0, np.zeros(3))


def yaw_matrix(yaw: float) -> np.ndarray:
    """``[3, 3]`` rotation by ``yaw`` radians about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_quaternion(yaw: float) -> np.ndarray:
    """``[4]`` ``(w, x, y, z)`` of :func:`yaw_matrix`."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def yaw_hypotheses(count: int) -> np.ndarray:
    """``[count]`` yaws ``2 pi k / count``: one is within ``pi / count`` of any facing."""
    if int(count) != count or count < 1:
        raise ValueError(f"yaw hypotheses: count must be an integer >= 1, got {count!r}")
    return 2 * np.pi * np.arange(int(count)) / int(count)


def bbox_frame(points, yaw: float = 0.0, tilt: np.ndarray | None = None) -> Frame:
    """The canonical frame of a cloud ``points: [M, 3]`` turned by ``yaw`` (after ``tilt``, if
    given): bounding box centred on x/y, lowest point at z = 0, largest extent 1
    (``objects.normalize`` of what is observed).

    Raises ``ValueError`` for an empty cloud, NaN/inf points or a cloud of one point."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        raise ValueError("bbox_frame: the cloud is empty")
    if not np.all(np.isfinite(p)):
        raise ValueError("bbox_frame: the cloud has NaN or inf coordinates")
    turned = p @ Frame(float(yaw), 1.0, np.zeros(3), tilt).rotation().T
    lo, hi = turned.min(0), turned.max(0)
    extent = float(np.max(hi - lo))
    if not extent > 0:
        raise ValueError("bbox_frame: the cloud has no extent (all points coincide)")
    scale = 1.0 / extent
    offset = -scale * np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    return Frame(float(yaw), scale, offset, tilt)


def up_hypotheses(points, up: str = "pca", weights=None) -> list[np.ndarray]:
    """Tilts ``[3, 3]`` for an input with no known up axis, each turning one up hypothesis of
    ``points: [M, 3]`` to +z (the yaw hypotheses then cover the turn about it): ``up="pca"``,
    the six signed principal axes; ``"hull"``, six faces of the convex hull it could rest on;
    ``"hull+pca"``, both (:func:`repair_jax.repair.up.up_axes`)."""
    return up_lib.tilts(points, up_lib.up_axes(points, up, weights))


def observed_points(batch, index: int | None = None) -> np.ndarray:
    """The real points ``[M, 3]`` of one padded object (``index`` into a leading ``[B]``, or None
    for an unbatched one)."""
    pts, pm, km = batch.points, batch.point_mask, batch.part_mask
    if index is not None:
        pts, pm, km = pts[index], pm[index], km[index]
    return np.asarray(pts)[np.asarray(pm) & np.asarray(km)[:, None]]


def to_frame(example, frame: Frame, budgets: parts_lib.Budgets):
    """One padded example (no leading dim: a :class:`~repair_jax.repair.RepairBatch` or
    :class:`~repair_jax.parts.PartBatch`) in ``frame``: points (and ``target`` if present) and
    centres mapped, padding kept at 0, the part graph rebuilt with ``budgets`` (its
    ``contact_tol`` is in the model's units)."""

    def move(x, mask):
        return np.where(mask[..., None], frame.apply(x), 0.0).astype(np.float32)

    fields = {
        "points": move(example.points, example.point_mask),
        "centers": move(example.centers, example.part_mask),
    }
    if hasattr(example, "target"):
        fields["target"] = move(example.target, example.point_mask)
    fields["adjacency"] = parts_lib.padded_part_adjacency(
        fields["points"],
        example.point_mask,
        example.part_mask,
        adjacency=budgets.adjacency,
        contact_tol=budgets.contact_tol,
    )
    return example._replace(**fields)


def poses_from_frame(translation, quaternion, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """Poses predicted in ``frame`` (each about its segment's centre there) as poses in the
    input's frame (about the same centres mapped back): with ``Q = R_z(yaw) T`` the frame's
    rotation, ``R = Q^T R_c Q``, ``t = Q^T t_c / scale``; the offset cancels.
    ``translation [..., 3]``, ``quaternion
    [..., 4]`` -> the same shapes (numpy float32)."""
    r = frame.rotation()
    if frame.tilt is None:
        qz = jnp.asarray(yaw_quaternion(frame.yaw), jnp.float32)
    else:
        qz = geometry.matrix_to_quat(jnp.asarray(r, jnp.float32))
    q = geometry.quat_multiply(
        geometry.quat_conjugate(qz), geometry.quat_multiply(jnp.asarray(quaternion), qz)
    )
    t = np.asarray(translation, np.float64) @ r / frame.scale
    return t.astype(np.float32), np.asarray(q, np.float32)


class AnyFramePrediction(NamedTuple):
    """What :func:`predict_any_frame` returns for ``B`` objects.

    Fields:
      translations: ``[B, P, 3]`` and quaternions: ``[B, P, 4]``: the chosen hypothesis' poses
        in the input's frame, about the input's centres.
      frames: the chosen :class:`Frame` of every object (with ``snap``, possibly a snapped
        yaw rather than one of the hypotheses).
      scores: ``[B, H]`` every hypothesis' score (its frame's units; a hypothesis the
        ``facing_prior`` rules out carries :data:`~repair_jax.repair.facing.PRIOR_PENALTY`).
      kept: ``[B, P] bool`` the segments the one-motion prior kept of the chosen poses, whose
        poses were refined (None without ``refine``).
    """

    translations: np.ndarray
    quaternions: np.ndarray
    frames: list
    scores: np.ndarray
    kept: np.ndarray | None = None


def canonical_batches(
    batch, yaws, budgets: parts_lib.Budgets, *, up: str = "z"
) -> tuple[list, list]:
    """``(examples, frames)``: every object of ``batch`` (leading ``[B]``) in the
    :func:`bbox_frame` of every yaw in ``yaws [K]`` (``up`` other than ``"z"``: of every yaw
    after each tilt of :func:`up_hypotheses`, the hull's weighted by
    :func:`~repair_jax.repair.up.part_weights`), object-major (``B * H`` of each, ``H`` = K,
    6 K or 12 K)."""
    if up != "z" and up not in up_lib.UPS:
        choices = ", ".join(map(repr, ("z", *up_lib.UPS)))
        raise ValueError(f"up must be one of {choices} ('z': the input is z-up), got {up!r}")
    examples, frames = [], []
    for i in range(np.asarray(batch.points).shape[0]):
        one = type(batch)(*(np.asarray(f)[i] for f in batch))
        observed = observed_points(one)
        weights = (
            None
            if up in ("z", "pca")
            else up_lib.part_weights(one.points, one.point_mask, one.part_mask)
        )
        tilts = [None] if up == "z" else up_hypotheses(observed, up, weights)
        for tilt in tilts:
            for yaw in yaws:
                frame = bbox_frame(observed, float(yaw), tilt)
                examples.append(to_frame(one, frame, budgets))
                frames.append(frame)
    return examples, frames


def reframed(predict, budgets: parts_lib.Budgets):
    """``predict`` with every object first put in its own :func:`bbox_frame` (yaw 0: the
    orientation it comes in; position and scale from its observed cloud) and the poses mapped
    back (:func:`poses_from_frame`). ``predict(stacked) -> (t [B, P, 3], q [B, P, 4])`` on
    padded objects (``points [B, P, N, 3]``, ``point_mask [B, P, N]``, ``part_mask [B, P]``,
    ``centers [B, P, 3]``, ``adjacency``); the returned predictor has the same signature, its
    poses (numpy float32) about ``stacked.centers`` in ``stacked``'s frame. A model trained in
    the bounding-box frame of what it observes then sees every input so, a partly repaired one
    included (a refinement pass otherwise sees it in the frame of the damaged cloud it came
    from)."""

    def run(stacked):
        examples, frames = [], []
        for i in range(np.asarray(stacked.points).shape[0]):
            one = type(stacked)(*(np.asarray(f)[i] for f in stacked))
            frames.append(bbox_frame(observed_points(one)))
            examples.append(to_frame(one, frames[-1], budgets))
        t, q = predict(_stack(stacked, examples))
        back = [poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
        return np.stack([b[0] for b in back]), np.stack([b[1] for b in back])

    return run


def predict_any_frame(
    predict,
    batch,
    budgets: parts_lib.Budgets,
    *,
    hypotheses: int = 16,
    up: str = "z",
    passes: int = 2,
    refine: int = 0,
    contraction: float | None = DEFAULT_CONTRACTION,
    snap: bool = False,
    mirror: bool = False,
    reframe: bool = False,
    score: str = "motion",
    facing_prior: str = "none",
) -> AnyFramePrediction:
    """Poses for objects at any position, scale and turn about z, by yaw hypotheses.

    Args:
      predict: ``predict(stacked) -> (t [B', P, 3], q [B', P, 4])`` on a stacked batch of padded
        objects in a model's frame (e.g. :meth:`repair_jax.Repairer.predict_poses`); the raw
        model poses (every segment), before any one-motion prior.
      batch: padded objects with a leading ``[B]`` in any frame (``points [B, P, N, 3]``,
        ``point_mask``, ``part_mask``, ``centers``, ``adjacency``; ``target`` if present is
        mapped along and never read).
      budgets: the model's budgets (the part graph is rebuilt in every frame).
      hypotheses: ``K``, the yaw hypotheses ``2 pi k / K`` (1: only the bounding-box frame of the
        input's own facing).
      up: ``"z"``: the input is z-up; else no known up axis, every yaw is tried after each tilt
        of :func:`up_hypotheses` with that ``up`` (``"pca"``, ``"hull"``: ``6 K`` hypotheses;
        ``"hull+pca"``: ``12 K``).
      passes: 1: a hypothesis scores its :func:`residual_motion`; 2 (default): plus the
        :func:`second_pass_motion` of its repair (twice the model calls; on held-out chairs
        with 16 hypotheses it chose a placing hypothesis 92% of the time against 88%,
        ``docs/any_frame/``). Skipped with one hypothesis (nothing to choose).
      refine: :func:`~repair_jax.repair.refine.refine_poses` passes on each object's chosen
        hypothesis, in its frame (0: none; the segments the one-motion prior keeps are refined,
        every other keeps its first pose); ``contraction`` as there.
      snap: with more than one hypothesis, also try the five yaws of
        :func:`repair_jax.repair.facing.snapped_yaws` of the chosen repair (the minimum-area
        rectangle of the segments it leaves in place, and of the repaired cloud), scored the
        same way, and keep the best of the six; with ``refine``, all six are refined and scored
        after refinement (:func:`residual_motion` of the first pass plus the
        :func:`second_pass_motion` of the refined repair). Measured: ``docs/any_frame/snap/``.
      mirror: last, in each object's chosen frame, correct the segments the one-motion prior
        keeps towards mirror symmetry (:func:`repair_jax.repair.mirror.mirror_repair`); ``kept``
        is then returned and those segments carry the corrected poses.
      reframe: every refinement pass predicts in the :func:`bbox_frame` of the partly repaired
        object itself (:func:`reframed`), not of the damaged cloud it came from.
      score: how hypotheses (and snapped yaws) are compared, one of :data:`SCORES`.
      facing_prior: one of :data:`~repair_jax.repair.facing.FACING_PRIORS`: ``"top"`` rules
        out the hypotheses (and snapped yaws) that turn the object's top side off -y.

    Returns:
      :class:`AnyFramePrediction`.
    """
    if passes not in (1, 2):
        raise ValueError(f"predict_any_frame: passes must be 1 or 2, got {passes!r}")
    score, prior = checked_score(score), checked_facing_prior(facing_prior)
    count = np.asarray(batch.points).shape[0]
    yaws = yaw_hypotheses(hypotheses)
    examples, frames = canonical_batches(batch, yaws, budgets, up=up)
    stacked = _stack(batch, examples)
    t, q = predict(stacked)
    passes_here = passes if len(frames) > count else 1
    scores = _scores(predict, stacked, t, q, budgets, passes_here, score=score, facing_prior=prior)
    scores = scores.reshape(count, -1)
    picked = np.arange(count) * scores.shape[1] + np.argmin(scores, axis=1)
    t, q = np.asarray(t)[picked], np.asarray(q)[picked]
    chosen = [frames[j] for j in picked]
    snap = snap and len(frames) > count  # one hypothesis: nothing was chosen, nothing to snap
    again = reframed(predict, budgets) if reframe else predict  # what the refinement asks
    if snap or refine:
        chosen_batch = type(batch)(*(np.asarray(f)[picked] for f in stacked))
    kept = None
    if snap:
        t, q, kept, chosen = _snapped(
            predict,
            batch,
            chosen_batch,
            t,
            q,
            chosen,
            budgets,
            passes,
            refine,
            contraction,
            again,
            score=score,
            facing_prior=prior,
        )
    elif refine:
        t, q, kept = refine_poses(
            again, chosen_batch, t, q, budgets, passes=refine, contraction=contraction
        )
    if mirror:
        t, q, kept = _mirrored(batch, chosen, t, q, kept, budgets)
    back = [poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(chosen)]
    ts = np.stack([b[0] for b in back])
    qs = np.stack([b[1] for b in back])
    return AnyFramePrediction(ts, qs, chosen, scores, kept)


def _stack(batch, examples):
    """Padded examples (no leading dim) as one batch of ``batch``'s type."""
    return type(batch)(*(np.stack(f) for f in zip(*examples, strict=True)))


def _snapped(
    predict,
    batch,
    chosen_batch,
    t,
    q,
    chosen,
    budgets,
    passes,
    refine,
    contraction,
    again,
    *,
    score,
    facing_prior,
):
    """``(t, q, kept, frames)`` of :func:`predict_any_frame`'s ``snap``: each object's chosen
    hypothesis (``chosen_batch``, poses ``t, q`` in frames ``chosen``) against the five
    :func:`~repair_jax.repair.facing.snapped_yaws` of its repair, the best of six by ``score``
    kept. ``again``: the predictor of the refinement passes (``predict``, or it reframed)."""
    fields = (chosen_batch.points, chosen_batch.point_mask, chosen_batch.part_mask)
    pts, pm, km = (np.asarray(f) for f in fields)
    c = np.asarray(chosen_batch.centers)
    moving = np.asarray(one_motion_segments(*(jnp.asarray(x) for x in (pts, pm, km, c)), t, q))
    kt, kq = keep_refined(t, q, moving)  # the one-motion prior, its mask computed once
    repaired = np.asarray(geometry.apply_pose_about(pts, c, kt, kq))
    examples, frames = [], []  # object-major: the chosen hypothesis, then its five snaps
    for i, fr in enumerate(chosen):
        one = type(batch)(*(np.asarray(f)[i] for f in batch))
        observed = observed_points(one)
        real = pm[i] & km[i][:, None]
        staying = fr.invert(pts[i][real & ~moving[i][:, None]])
        yaws = snapped_yaws(observed, staying, fr.invert(repaired[i][real]), fr.yaw, fr.tilt)
        examples.append(type(batch)(*(np.asarray(f)[i] for f in chosen_batch)))
        frames.append(fr)
        for yaw in yaws:
            frames.append(bbox_frame(observed, float(yaw), fr.tilt))
            examples.append(to_frame(one, frames[-1], budgets))
    stacked = _stack(batch, examples)
    per = 1 + SNAPPED_YAWS
    snaps = np.arange(len(examples)) % per != 0
    st, sq = predict(type(batch)(*(np.asarray(f)[snaps] for f in stacked)))
    ct = np.zeros((len(examples), *np.shape(t)[1:]), np.float32)
    cq = np.zeros((len(examples), *np.shape(q)[1:]), np.float32)
    ct[~snaps], cq[~snaps], ct[snaps], cq[snaps] = t, q, st, sq
    first, final, kept = (ct, cq), (ct, cq), None
    if refine:
        ct, cq, kept = refine_poses(
            again, stacked, ct, cq, budgets, passes=refine, contraction=contraction
        )
        final = keep_refined(ct, cq, kept)
    value = _scores(
        predict,
        stacked,
        *final,
        budgets,
        passes,
        first=first,
        score=score,
        facing_prior=facing_prior,
    )
    value = value.reshape(len(chosen), per)
    best = np.arange(len(chosen)) * per + np.argmin(value, axis=1)
    kept = None if kept is None else np.asarray(kept)[best]
    return np.asarray(ct)[best], np.asarray(cq)[best], kept, [frames[j] for j in best]


def _mirrored(batch, chosen, t, q, kept, budgets):
    """``(t, q, kept)`` of :func:`predict_any_frame`'s ``mirror``: every object in its chosen
    frame, the one-motion prior (``kept`` when refined, else computed here), then
    :func:`~repair_jax.repair.mirror.mirror_repair` on the kept segments."""
    framed = _stack(
        batch,
        [
            to_frame(type(batch)(*(np.asarray(f)[i] for f in batch)), fr, budgets)
            for i, fr in enumerate(chosen)
        ],
    )
    fields = [
        jnp.asarray(f) for f in (framed.points, framed.point_mask, framed.part_mask, framed.centers)
    ]
    if kept is None:
        kept = np.asarray(one_motion_segments(*fields, jnp.asarray(t), jnp.asarray(q)))
    kt, kq = keep_refined(t, q, kept)
    fit = mirror_repair(framed.points, framed.point_mask, framed.part_mask, framed.centers, kt, kq)
    keep = np.asarray(kept, bool)[..., None]
    return np.where(keep, fit.translation, t), np.where(keep, fit.quaternion, q), kept


def random_frame(
    seed: int,
    *,
    scale_range: tuple[float, float] = (0.3, 5.0),
    max_offset: float = 20.0,
    so3: bool = False,
) -> Frame:
    """The evaluations' "moved frame" of example ``seed``, from ``np.random.default_rng([seed,
    13])``: yaw uniform in ``[0, 2 pi)``, scale log-uniform in ``scale_range``, offset of length
    uniform in ``[0, max_offset]`` along a uniform random direction; ``so3=True`` adds a tilt
    uniform on SO(3) (drawn after the rest: the yaw, scale and offset are those of
    ``so3=False``)."""
    rng = np.random.default_rng([int(seed), 13])
    yaw = float(rng.uniform(0.0, 2 * np.pi))
    lo, hi = scale_range
    scale = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    direction = rng.normal(size=3)
    offset = direction / np.linalg.norm(direction) * rng.uniform(0.0, max_offset)
    tilt = None
    if so3:
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        tilt = np.asarray(geometry.quat_to_matrix(jnp.asarray(q)), np.float64)
    return Frame(yaw, scale, offset, tilt)


def evaluate_any_frame(
    predict,
    batch,
    budgets: parts_lib.Budgets,
    size: int,
    *,
    hypotheses: int = 16,
    seed: int = 0,
    so3: bool = False,
    modes: tuple[str, ...] = ("all",),
    passes: int = 2,
    moved: bool = True,
    refine: int = 0,
    contraction: float | None = DEFAULT_CONTRACTION,
    snap: bool = False,
    mirror: bool = False,
    reframe: bool = False,
    score: str = "motion",
    facing_prior: str = "none",
) -> dict[str, dict[str, float]]:
    """Mean repair metrics of ``batch`` (a stacked :class:`~repair_jax.repair.RepairBatch` in the
    generator's frame) when every object is given in its :func:`random_frame` (``seed + i``):
    predicted by :func:`predict_any_frame`, the poses mapped back to the generator's frame and
    scored there (:func:`repair_jax.repair.evaluate.evaluate`'s metrics).

    Args:
      predict: raw model poses of a stacked batch (see :func:`predict_any_frame`).
      size: objects per chunk of ``batch``.
      so3: the objects are also tilted uniformly in SO(3) (no known up axis) and predicted with
        ``up=``:data:`~repair_jax.repair.choices.DEFAULT_UP_HYPOTHESES` (as ``Repairer(frame=
        "so3")``).
      modes: ``"all"`` (the chosen hypothesis' poses) and/or ``"one"``
        (:func:`~repair_jax.repair.evaluate.keep_one_motion` of them), from one prediction.
      moved: False keeps every object in the generator's frame (its facing known; position
        and scale still come from the observed cloud, as ``Repairer(frame="facing")``): with
        ``hypotheses=1``, the ``*_facing`` rows.
      refine: refinement passes on the chosen hypothesis (:func:`predict_any_frame`, with
        ``contraction``); mode ``"one"`` then keeps the refined segments.
      snap: :func:`predict_any_frame`'s ``snap``; mirror: its ``mirror``; reframe: its
        ``reframe``; score: its ``score``; facing_prior: its ``facing_prior``.

    Returns:
      ``{mode: {metric: mean, "count": B}}``.
    """
    from repair_jax.repair.evaluate import _nanmean, batch_metrics
    from repair_jax.repair.prepare import RepairBatch

    rows = {mode: [] for mode in modes}
    count = int(np.asarray(batch.points).shape[0])
    for start in range(0, count, size):
        chunk = RepairBatch(*(np.asarray(f)[start : start + size] for f in batch))
        frames = [
            random_frame(seed + start + i, so3=so3) if moved else Frame(0.0, 1.0, np.zeros(3))
            for i in range(chunk.points.shape[0])
        ]
        framed = [
            to_frame(RepairBatch(*(f[i] for f in chunk)), fr, budgets)
            for i, fr in enumerate(frames)
        ]
        framed = RepairBatch(*(np.stack(f) for f in zip(*framed, strict=True)))
        pred = predict_any_frame(
            predict,
            framed,
            budgets,
            hypotheses=hypotheses,
            up=DEFAULT_UP_HYPOTHESES if so3 else "z",
            passes=passes,
            refine=refine,
            contraction=contraction,
            snap=snap,
            mirror=mirror,
            reframe=reframe,
            score=score,
            facing_prior=facing_prior,
        )
        back = [
            poses_from_frame(pred.translations[i], pred.quaternions[i], fr)
            for i, fr in enumerate(frames)
        ]
        t = np.stack([b[0] for b in back])
        q = np.stack([b[1] for b in back])
        for mode in modes:
            tm, qm = t, q
            if mode == "one" and pred.kept is not None:
                tm, qm = keep_refined(t, q, pred.kept)
            elif mode == "one":
                tm, qm = keep_one_motion(
                    chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers, t, q
                )
            elif mode != "all":
                raise ValueError(f"evaluate_any_frame: modes are 'all' and 'one', got {mode!r}")
            rows[mode].append(batch_metrics(chunk, np.asarray(tm), np.asarray(qm)))
    out = {}
    for mode, got in rows.items():
        out[mode] = {k: _nanmean(np.concatenate([r[k] for r in got])) for k in got[0]}
        out[mode]["count"] = count
    return out
