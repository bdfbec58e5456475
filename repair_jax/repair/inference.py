"""Batched pose inference: load a repair checkpoint by name or path, predict, repair objects.

Checkpoints (:mod:`repair_jax.checkpoint`) load by shipped name or folder.
``Repairer.predict_poses`` runs the model jitted in chunks of a fixed batch size (the last chunk
padded with empty objects), so a fixed budget never recompiles. ``Repairer.repair`` prepares
every object by the test protocol's own preparation
(:func:`repair_jax.repair.prepare.prepare_parts`): the same segmentation backend, part budget
and part graph as the evaluation.

Small segments: a segment with fewer than :data:`MIN_SEGMENT_POINTS` points (3: fewer cannot fix
a rigid pose; a model shown one point moves it arbitrarily) is left where it is by ``repair``:
it still enters the model as a part, exactly as in the test protocol, so every other segment's
prediction is unchanged, but its own pose is the identity (held before ``moved_parts="one"``
picks the largest motion), ``RepairResult.held`` marks it and a warning names the object and
segment. ``predict_poses`` returns the model's raw poses (the protocol's evaluation scores those).

Example::

    import repair_jax

    repairer = repair_jax.Repairer.from_pretrained("chairs")
    damaged = ...  # a PartedObject, a trimesh mesh, or a (points [M, 3], part_ids [M]) pair
    result = repairer.repair([damaged])[0]
    result.points_after        # [M, 3] the repaired cloud
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from repair_jax import geometry, objects
from repair_jax import objects as objects_lib  # ``repair``'s argument is called ``objects``
from repair_jax import parts as parts_lib
from repair_jax.checkpoint import (  # noqa: F401  (re-exported: the checkpoint API)
    FORMAT,
    SHIPPED_DIR,
    CheckpointError,
    available_checkpoints,
    build_model,
    example_inputs,
    load_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)
from repair_jax.data import sampling
from repair_jax.repair.choices import (  # noqa: F401  (re-exported)
    DEFAULT_YAW_HYPOTHESES,
    FRAMES,
    checked_frame,
    checked_up_hypotheses,
)
from repair_jax.repair.evaluate import (
    checked_one_motion,
    keep_one_motion,
    relative_to_rest,
    resolve_one_motion,
    so3_one_motion,
)
from repair_jax.repair.facing import (
    checked_facing_prior,
    checked_snap,
    resolve_facing_prior,
    resolve_snap,
)
from repair_jax.repair.frame import checked_score, resolve_score
from repair_jax.repair.inputs import check_cloud, check_meshes, checked_objects, describe
from repair_jax.repair.prepare import SampledObject, check_segmentation, prepare_parts
from repair_jax.repair.refine import (
    checked_passes,
    keep_refined,
    refined_predictor,
    resolve_passes,
)

_example_inputs = example_inputs  # the earlier private name

#: ``repair`` leaves a segment with fewer points than this where it is (see the module docstring).
MIN_SEGMENT_POINTS = 3


def held_segments(point_mask, part_mask, min_points: int = MIN_SEGMENT_POINTS):
    """``[..., P] bool``: real segments with fewer than ``min_points`` real points (at most the
    point budget ``N``). ``point_mask: [..., P, N]``, ``part_mask: [..., P]`` (numpy or jax)."""
    n = point_mask.shape[-1]
    return part_mask & (point_mask.sum(-1) < min(int(min_points), n))


def predictor(model, moved_parts: str = "all", *, min_points: int = 0, relative: bool = False):
    """``f(params, points, point_mask, part_mask, centers, adjacency) -> (t, q)``: the model's
    poses, the segments of :func:`held_segments` (``min_points > 0``) given the identity, with
    ``relative`` re-expressed against the common motion of the segments the one-motion prior
    drops (:func:`repair_jax.repair.evaluate.relative_to_rest`), then with ``moved_parts="one"``
    reduced to the largest rigid motion (:func:`repair_jax.repair.keep_one_motion`). Pure; jit
    it."""
    if moved_parts not in ("all", "one"):
        raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")
    if moved_parts == "all" and min_points <= 0 and not relative:
        return model.apply

    def apply(params, points, point_mask, part_mask, centers, adjacency):
        t, q = model.apply(params, points, point_mask, part_mask, centers, adjacency)
        if min_points > 0:
            held = held_segments(point_mask, part_mask, min_points)[..., None]
            t = jnp.where(held, 0.0, t)
            q = jnp.where(held, jnp.asarray([1.0, 0.0, 0.0, 0.0], q.dtype), q)
        if relative:
            t, q = relative_to_rest(points, point_mask, part_mask, centers, t, q)
        if moved_parts == "one":
            return keep_one_motion(points, point_mask, part_mask, centers, t, q)
        return t, q

    return apply


class RepairResult(NamedTuple):
    """The repair of one object.

    Fields:
      points_before: ``[M, 3] float32`` the input cloud.
      points_after: ``[M, 3] float32`` the cloud with every segment's predicted pose applied.
      part_ids: ``[M] int32`` the segment of every point.
      translations: ``[K, 3] float32`` per segment (about its centre).
      quaternions: ``[K, 4] float32`` per segment, ``(w, x, y, z)``.
      centers: ``[K, 3] float32`` the centre each pose acts about.
      mesh: the repaired mesh (parts moved) when a mesh or parted object came in, else None.
      held: ``[K] bool`` segments left where they are (fewer than :data:`MIN_SEGMENT_POINTS`
        points: identity pose).
    """

    points_before: np.ndarray
    points_after: np.ndarray
    part_ids: np.ndarray
    translations: np.ndarray
    quaternions: np.ndarray
    centers: np.ndarray
    mesh: trimesh.Trimesh | None
    held: np.ndarray | None = None


class Repairer:
    """A trained part pose model with its budgets, for batched inference.

    Args:
      model: a Flax module with the :class:`~repair_jax.part_graph.PartGraphPose` call signature.
      params: its parameters.
      budgets: the fixed tensor sizes it was trained with.
      batch_size: objects per jitted call (inputs are chunked and the last chunk padded); an
        integer >= 1, else ``ValueError`` here.
      config: the checkpoint's config (for reference).
      moved_parts: ``"all"`` applies every segment's predicted pose; ``"one"`` keeps only the
        largest predicted rigid motion (:func:`repair_jax.repair.keep_one_motion`): the
        task's prior that one part was moved or turned. It leaves intact parts exactly where
        they are, which matters most on automatic segments and unfamiliar objects (see
        ``docs/repair/``).
      frame: where the inputs sit. ``"any"``: any position, scale and turn about z (the
        bounding-box frame of each observed cloud at ``yaw_hypotheses`` yaws, the best kept:
        :func:`repair_jax.repair.frame.predict_any_frame`); ``"facing"``: any position and
        scale, facing the model's way (one hypothesis, the input's own facing); ``"given"``:
        the model's frame as is; ``"so3"``: any position, scale and orientation, no known up
        axis (each yaw after each tilt of ``up_hypotheses``: ``12 K`` hypotheses). ``"auto"``:
        ``"any"`` for a checkpoint trained with ``frame_jitter_deg``, else ``"given"``.
        Results always come back in the inputs' frame.
      yaw_hypotheses: ``K`` for ``"any"`` and ``"so3"`` (None: the checkpoint's
        ``inference.yaw_hypotheses``, else :data:`DEFAULT_YAW_HYPOTHESES`).
      refine: passes of :func:`repair_jax.repair.refine.refine_poses` in :meth:`repair` and
        :meth:`predict_poses_any_frame` (apply the repair, predict again, compose, on the
        segments the one-motion prior keeps; in the chosen hypothesis' frame for ``"any"``).
        None: the checkpoint's ``inference.refine``, else
        :data:`~repair_jax.repair.refine.DEFAULT_REFINE_PASSES`; 0: one model pass.
        :meth:`predict_poses` is never refined.
      snap: for ``"any"``, also try the yaws that align the minimum-area rectangle of what the
        chosen repair leaves in place (:func:`repair_jax.repair.frame.predict_any_frame`'s
        ``snap``). None: the checkpoint's ``inference.snap``, else
        :data:`~repair_jax.repair.facing.DEFAULT_SNAP`.
      score: for ``"any"``, how the yaw hypotheses are compared (one of
        :data:`repair_jax.repair.frame.SCORES`). None: the checkpoint's ``inference.score``,
        else :data:`~repair_jax.repair.frame.DEFAULT_SCORE`.
      facing_prior: for ``"any"``, a facing read off the geometry that rules hypotheses out
        (one of :data:`repair_jax.repair.facing.FACING_PRIORS`). None: the checkpoint's
        ``inference.facing_prior``, else ``"none"``.
      one_motion: ``"relative"`` re-expresses the model's poses against the common motion of
        the segments the one-motion prior drops before anything else uses them
        (:func:`repair_jax.repair.evaluate.relative_to_rest`: a model that spreads one repair
        over two parts, as a two-part mug's does, gives the kept part the whole of it);
        ``"own"`` uses them as they are. One of
        :data:`repair_jax.repair.evaluate.ONE_MOTIONS`; None: ``"relative"`` for
        ``frame="so3"`` (:func:`~repair_jax.repair.evaluate.so3_one_motion`), else the checkpoint's
        ``inference.one_motion``, else ``"own"``.
      up_hypotheses: the up axes ``frame="so3"`` tries, one of
        :data:`~repair_jax.repair.choices.UP_HYPOTHESES` (:func:`repair_jax.repair.up.up_axes`;
        None: ``"hull+pca"``, six faces of the cloud's convex hull it could rest on and its six
        signed principal axes).
    """

    def __init__(
        self,
        model,
        params,
        budgets: parts_lib.Budgets,
        *,
        batch_size: int = 8,
        config: dict | None = None,
        moved_parts: str = "all",
        frame: str = "auto",
        yaw_hypotheses: int | None = None,
        refine: int | None = None,
        snap: bool | None = None,
        score: str | None = None,
        facing_prior: str | None = None,
        one_motion: str | None = None,
        up_hypotheses: str | None = None,
    ):
        if moved_parts not in ("all", "one"):
            raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")
        self.refine = resolve_passes(refine, config)
        if frame == "so3":
            self.one_motion = so3_one_motion(one_motion)
        else:
            self.one_motion = resolve_one_motion(one_motion, config)
        self.snap = resolve_snap(snap, config)
        self.up_hypotheses = checked_up_hypotheses(up_hypotheses)
        self.score = resolve_score(score, config)
        self.facing_prior = resolve_facing_prior(facing_prior, config)
        self.model, self.params, self.budgets = model, params, budgets
        self.batch_size = _checked_batch_size(batch_size)
        self.config = config or {}
        self.moved_parts = moved_parts
        self.frame, self.yaw_hypotheses = checked_frame(frame, yaw_hypotheses, self.config)
        rel = self.one_motion == "relative"
        self._apply = jax.jit(predictor(model, moved_parts, relative=rel))
        self._apply_holding = jax.jit(
            predictor(model, moved_parts, min_points=MIN_SEGMENT_POINTS, relative=rel)
        )
        self._apply_holding_all = jax.jit(
            predictor(model, "all", min_points=MIN_SEGMENT_POINTS, relative=rel)
        )

    @classmethod
    def from_pretrained(
        cls,
        name_or_path,
        *,
        batch_size: int = 8,
        moved_parts: str = "all",
        frame: str = "auto",
        yaw_hypotheses: int | None = None,
        refine: int | None = None,
        snap: bool | None = None,
        score: str | None = None,
        facing_prior: str | None = None,
        one_motion: str | None = None,
        up_hypotheses: str | None = None,
    ) -> Repairer:
        """Load a shipped checkpoint by name (``"chairs"``, ``"tables"``, ``"mugs"``) or a path."""
        _checked_batch_size(batch_size)  # before loading
        checked_frame(frame, yaw_hypotheses, {})
        checked_passes(refine)
        checked_snap(snap)
        checked_score(score)
        checked_facing_prior(facing_prior)
        checked_one_motion(one_motion)
        checked_up_hypotheses(up_hypotheses)
        model, params, budgets, config = load_checkpoint(name_or_path)
        return cls(
            model,
            params,
            budgets,
            batch_size=batch_size,
            config=config,
            moved_parts=moved_parts,
            frame=frame,
            yaw_hypotheses=yaw_hypotheses,
            refine=refine,
            snap=snap,
            score=score,
            facing_prior=facing_prior,
            one_motion=one_motion,
            up_hypotheses=up_hypotheses,
        )

    def predict_poses(self, batch) -> tuple[np.ndarray, np.ndarray]:
        """Poses for a batch of padded objects.

        Args:
          batch: a :class:`~repair_jax.repair.RepairBatch` or
            :class:`~repair_jax.parts.PartBatch` with a leading ``[B]`` and this repairer's
            budgets (``points [B, P, N, 3]``, ``point_mask``, ``part_mask``, ``centers``,
            ``adjacency``).

        Returns:
          ``translations [B, P, 3]``, ``quaternions [B, P, 4]`` (numpy); identity for padding.
        """
        return self._predict(batch, self._apply)

    def _predict(self, batch, apply) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict_poses` with the jitted ``apply``."""
        p, n = self.budgets.max_parts, self.budgets.points_per_part
        points = np.asarray(batch.points, np.float32)
        if points.ndim != 4 or points.shape[1:] != (p, n, 3):
            raise ValueError(
                f"predict_poses: points must be [B, {p}, {n}, 3] (this checkpoint's budgets), "
                f"got {points.shape}"
            )
        point_mask = np.asarray(batch.point_mask, bool)
        part_mask = np.asarray(batch.part_mask, bool)
        if not np.all(np.isfinite(points[point_mask])):
            raise ValueError("predict_poses: points contain NaN or inf")
        fields = [
            points,
            point_mask,
            part_mask,
            np.asarray(batch.centers, np.float32),
            np.asarray(batch.adjacency, bool),
        ]
        ts, qs = [], []
        for chunk, real in parts_lib.chunks(fields, self.batch_size):
            t, q = apply(self.params, *chunk)
            ts.append(np.asarray(t)[:real])
            qs.append(np.asarray(q)[:real])
        return np.concatenate(ts), np.concatenate(qs)

    def predict_poses_any_frame(self, batch) -> tuple[np.ndarray, np.ndarray]:
        """Poses for padded objects at any position, scale and turn about z (any orientation
        when ``frame="so3"``), in their frame.

        :func:`repair_jax.repair.frame.predict_any_frame` with this repairer's
        ``yaw_hypotheses`` (one, the input's facing, when ``frame="facing"``; after each tilt
        of ``up=up_hypotheses`` when ``"so3"``) over the model's poses (segments of
        :func:`held_segments` held),
        then this repairer's ``moved_parts`` prior. ``batch`` as for :meth:`predict_poses`;
        returns ``translations [B, P, 3]``, ``quaternions [B, P, 4]`` about ``batch.centers``.
        """
        return self._predict_any_frame(batch)

    def _predict_any_frame(self, stacked) -> tuple[np.ndarray, np.ndarray]:
        """Poses of padded objects in any frame (:func:`repair_jax.repair.frame.
        predict_any_frame` over the raw poses), then the one-motion prior if asked."""
        from repair_jax.repair import frame as frame_lib

        pred = frame_lib.predict_any_frame(
            lambda b: self._predict(b, self._apply_holding_all),
            stacked,
            self.budgets,
            hypotheses=1 if self.frame == "facing" else self.yaw_hypotheses,
            up=self.up_hypotheses if self.frame == "so3" else "z",
            refine=self.refine,
            snap=self.snap,
            score=self.score,
            facing_prior=self.facing_prior,
        )
        t, q = pred.translations, pred.quaternions
        # Held segments keep the exact identity (mapped back, it rounds to 1 - 6e-8).
        held = held_segments(stacked.point_mask, stacked.part_mask)[..., None]
        t = np.where(held, 0.0, t).astype(np.float32)
        q = np.where(held, np.asarray([1.0, 0.0, 0.0, 0.0], np.float32), q).astype(np.float32)
        if self.moved_parts == "one" and pred.kept is not None:
            t, q = keep_refined(t, q, pred.kept)
        elif self.moved_parts == "one":
            t, q = keep_one_motion(
                jnp.asarray(stacked.points),
                jnp.asarray(stacked.point_mask),
                jnp.asarray(stacked.part_mask),
                jnp.asarray(stacked.centers),
                jnp.asarray(t),
                jnp.asarray(q),
            )
        return np.asarray(t), np.asarray(q)

    def repair(
        self, objects, *, segmentation: str = "gt", seed: int = 0, up_axis: str = "z"
    ) -> list[RepairResult]:
        """Segment, pad, predict in jitted batches and apply the poses.

        Args:
          objects: a non-empty list of ``PartedObject`` (sampled with ``budgets.num_points``
            points), ``trimesh.Trimesh`` (one mesh: needs an automatic ``segmentation``),
            :class:`~repair_jax.repair.prepare.SampledObject` (an object with its cloud), or
            ``(points [M, 3], part_ids [M])`` clouds already segmented (``"gt"`` only). One
            cloud goes in a list too: ``[(points, part_ids)]`` (a bare pair is refused).
          segmentation: ``"gt"`` (the parts that came with the object), ``"coacd"``,
            ``"crease"`` or ``"auto"`` (:func:`repair_jax.segment.recommended_method` of the
            object's class), run on the object's meshes as in the test protocol.
          seed: object ``i`` is sampled and resampled with ``seed + i``.
          up_axis: the inputs' up axis, ``"x" | "y" | "z"``
            (:func:`repair_jax.objects.up_axis_matrix`). Inputs are turned z-up for the model and
            every result (clouds, centres, poses, mesh) comes back in the inputs' frame.

        Returns:
          One :class:`RepairResult` per object, in order.

        Raises:
          ValueError: before any work: an unknown ``segmentation`` or ``up_axis``, no objects
            or a bare
            ``(points, part_ids)`` pair, a mesh with ``"gt"``, a cloud with an automatic
            segmentation, an empty cloud or mesh, NaN/inf coordinates. Then, naming the object:
            a segment with fewer than :data:`~repair_jax.repair.prepare.MIN_SEGMENT_POINTS`
            points (refused, not repaired), an object with one segment. Open, inside-out or
            non-manifold meshes are not errors: the automatic segmentations cut their cleaned
            pieces without a boolean union (:func:`repair_jax.segment.segmentation_surface`).
        """
        check_segmentation(segmentation)
        rotation = objects_lib.up_axis_matrix(up_axis)
        objects = checked_objects(objects)
        samples = [_sampled(obj, segmentation, i) for i, obj in enumerate(objects)]  # no work yet
        if up_axis != "z":  # checked above; now turned z-up (and turned back at the end)
            objects = [_turned(obj, rotation) for obj in objects]
            samples = [_sampled(obj, segmentation, i) for i, obj in enumerate(objects)]
        prepared, parted = [], []
        for i, (sample, obj) in enumerate(zip(samples, objects, strict=True)):
            try:
                sample, mesh_source = _draw(sample, obj, self.budgets.num_points, seed + i)
                prep = prepare_parts(
                    sample, budgets=self.budgets, segmentation=segmentation, seed=seed + i
                )
            except ValueError as e:
                raise ValueError(f"repair: {describe(i, obj)}: {e}") from None
            if int(prep.parts.num_parts) < 2:
                raise ValueError(f"repair: object {i} has one segment only; nothing to repair")
            prepared.append((sample.points, prep))
            parted.append(mesh_source)
        stacked = parts_lib.stack_batches([p.parts for _, p in prepared])
        _warn_held(held_segments(stacked.point_mask, stacked.part_mask))
        if self.frame in ("any", "facing", "so3"):
            t_all, q_all = self._predict_any_frame(stacked)
        elif self.refine:
            t_all, q_all = refined_predictor(
                lambda b: self._predict(b, self._apply_holding_all),
                self.budgets,
                passes=self.refine,
                moved_parts=self.moved_parts,
            )(stacked)
        else:
            t_all, q_all = self._predict(stacked, self._apply_holding)
        results = [
            _result(points, prep, t_all[i], q_all[i], parted[i], gt=segmentation == "gt")
            for i, (points, prep) in enumerate(prepared)
        ]
        return results if up_axis == "z" else [_turned_back(r, rotation) for r in results]


def _checked_batch_size(batch_size) -> int:
    """``batch_size`` as an int if it is an integer >= 1, else ``ValueError``."""
    ok = isinstance(batch_size, int | np.integer) and not isinstance(batch_size, bool)
    if not ok or batch_size < 1:
        raise ValueError(f"Repairer: batch_size must be an integer >= 1, got {batch_size!r}")
    return int(batch_size)


def _warn_held(held: np.ndarray) -> None:
    """Warn naming every object (``held: [B, P] bool``) with segments left where they are."""
    for i in np.flatnonzero(held.any(-1)):
        warnings.warn(
            f"repair: object {i}: segment(s) {np.flatnonzero(held[i]).tolist()} (as in its "
            f"part_ids) have fewer than {MIN_SEGMENT_POINTS} points; left where they are "
            "(identity pose)",
            stacklevel=3,
        )


def _sampled(obj, segmentation: str, index: int = 0):
    """Check input ``index`` of :meth:`Repairer.repair` against ``segmentation`` (no sampling
    yet): a ready :class:`SampledObject` for clouds, else None (sampled later by :func:`_draw`)."""
    what = describe(index, obj)
    if isinstance(obj, SampledObject):
        check_cloud(np.asarray(obj.points), np.asarray(obj.part_ids), what)
        return obj
    if isinstance(obj, objects.PartedObject):
        check_meshes(obj.meshes, what)
        return None
    if isinstance(obj, trimesh.Trimesh):
        if segmentation == "gt":
            raise ValueError(
                "repair: a trimesh.Trimesh has no ground-truth parts; pass segmentation='coacd', "
                "'crease' or 'auto'"
            )
        check_meshes([obj], what)
        return None
    if isinstance(obj, tuple | list) and len(obj) == 2:
        points, ids = (np.asarray(x) for x in obj)
        check_cloud(points, ids, what)
        if segmentation != "gt":
            raise ValueError(
                f"repair: a (points, part_ids) cloud is already segmented and has no meshes for "
                f"segmentation={segmentation!r}; use 'gt'"
            )
        return SampledObject(None, points.astype(np.float32), ids)
    raise TypeError(
        f"repair: expected a PartedObject, a trimesh.Trimesh, a SampledObject or "
        f"(points, part_ids), got {type(obj).__name__}"
    )


def _draw(sample, obj, num_points: int, seed: int):
    """``(SampledObject, PartedObject or None)``: the cloud of one input (sampled on its surface
    with ``seed`` unless it came with one) and the parted object its repaired mesh moves."""
    if sample is not None:
        source = sample.source
        return sample, source if isinstance(source, objects.PartedObject) else None
    if isinstance(obj, trimesh.Trimesh):
        parted = objects.PartedObject("object", ("object",), (obj,), name="mesh")
        points, ids = sampling.sample_surface_points(parted, num_points, seed)
        return SampledObject(obj, points, ids), parted
    points, ids = sampling.sample_surface_points(obj, num_points, seed)
    return SampledObject(obj, points, ids), obj


def _result(points, prep, t_all, q_all, parted, *, gt: bool) -> RepairResult:
    """The :class:`RepairResult` of one prepared object from its padded poses ``[P, 3/4]``."""
    k = int(prep.parts.num_parts)
    seg = prep.segment_ids.astype(np.int32)
    t, q, c = t_all[:k], q_all[:k], np.asarray(prep.parts.centers[:k])
    held = held_segments(prep.parts.point_mask, prep.parts.part_mask)[:k]
    # Held segments keep their points bit for bit (an identity pose about a centre rounds).
    after = np.where(held[seg][:, None], points, _apply_per_point(points, seg, c, t, q))
    mesh = None
    if parted is not None:
        mesh = _repair_mesh(parted, points, seg, c, t, q, gt=gt and len(parted.meshes) == k)
    return RepairResult(points, after.astype(np.float32), seg, t, q, c, mesh, held)


def _turned(obj, rotation: np.ndarray):
    """One input of :meth:`Repairer.repair` turned by ``rotation: [3, 3]`` (to z-up)."""
    if isinstance(obj, objects.PartedObject):
        return objects.rotated(obj, rotation)
    if isinstance(obj, trimesh.Trimesh):
        return objects.rotated_mesh(obj, rotation)
    if isinstance(obj, SampledObject):
        source = obj.source
        if source is not None:
            source = _turned(source, rotation)
        return SampledObject(source, np.asarray(obj.points) @ rotation.T, obj.part_ids)
    points, ids = obj
    return (np.asarray(points, np.float64) @ rotation.T).astype(np.float32), ids


def _turned_back(result: RepairResult, rotation: np.ndarray) -> RepairResult:
    """``result`` (computed z-up) in the inputs' frame: everything turned by ``rotation.T``.
    A pose ``(t, q)`` about ``c`` becomes ``(R^T t, q_R^* q q_R)`` about ``R^T c``."""
    r = rotation.astype(np.float64)
    q_r = geometry.matrix_to_quat(jnp.asarray(r, jnp.float32))
    q = geometry.quat_multiply(
        geometry.quat_conjugate(q_r), geometry.quat_multiply(jnp.asarray(result.quaternions), q_r)
    )

    def back(x):
        return (np.asarray(x, np.float64) @ r).astype(np.float32)

    mesh = None if result.mesh is None else objects.rotated_mesh(result.mesh, r.T)
    return result._replace(
        points_before=back(result.points_before),
        points_after=back(result.points_after),
        translations=back(result.translations),
        quaternions=np.asarray(q, np.float32),
        centers=back(result.centers),
        mesh=mesh,
    )


def _apply_per_point(points, seg, centers, t, q) -> np.ndarray:
    """Apply segment ``seg[i]``'s pose to point ``i``. Host-side numpy."""
    r = np.asarray(geometry.quat_to_matrix(jnp.asarray(q)))  # [K, 3, 3]
    local = points - centers[seg]
    return np.einsum("mij,mj->mi", r[seg], local) + centers[seg] + t[seg]


def _pose_matrix(center, t, q) -> np.ndarray:
    r = np.asarray(geometry.quat_to_matrix(jnp.asarray(q)), np.float64)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = center + t - r @ center
    return m


def _repair_mesh(parted, points, seg, centers, t, q, *, gt: bool) -> trimesh.Trimesh:
    """Move mesh pieces by their segment's pose: whole parts for ``gt``, else faces assigned to
    the segment of their nearest sampled point."""
    if gt:
        moved = [
            m.copy().apply_transform(_pose_matrix(centers[k], t[k], q[k]))
            for k, m in enumerate(parted.meshes)
        ]
        return trimesh.util.concatenate(moved)
    from scipy.spatial import cKDTree

    mesh = parted.combined()
    _, nearest = cKDTree(points).query(mesh.triangles_center)
    face_seg = seg[nearest]
    pieces = []
    for k in np.unique(face_seg):
        sub = mesh.submesh([np.flatnonzero(face_seg == k)], append=True)
        pieces.append(sub.apply_transform(_pose_matrix(centers[k], t[k], q[k])))
    return trimesh.util.concatenate(pieces)
