"""Batched pose inference: load a repair checkpoint by name or path, predict, repair objects.

Checkpoints (:mod:`repair_jax.checkpoint`) load by shipped name or folder.
``Repairer.predict_poses`` runs the model jitted in chunks of a fixed batch size (the last chunk
padded with empty objects), so a fixed budget never recompiles. ``Repairer.repair`` prepares
every object by the test protocol's own preparation
(:func:`repair_jax.repair.prepare.prepare_parts`): the same segmentation backend, part budget
and part graph as the evaluation.

Example::

    import repair_jax

    repairer = repair_jax.Repairer.from_pretrained("chairs")
    damaged = ...  # a PartedObject, a trimesh mesh, or a (points [M, 3], part_ids [M]) pair
    result = repairer.repair([damaged])[0]
    result.points_after        # [M, 3] the repaired cloud
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import trimesh

from repair_jax import geometry, objects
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
from repair_jax.repair.evaluate import keep_one_motion
from repair_jax.repair.prepare import SampledObject, check_segmentation, prepare_parts

_example_inputs = example_inputs  # the earlier private name


def predictor(model, moved_parts: str = "all"):
    """``f(params, points, point_mask, part_mask, centers, adjacency) -> (t, q)``: the model's
    poses, with ``moved_parts="one"`` reduced to the largest rigid motion
    (:func:`repair_jax.repair.keep_one_motion`). Pure; jit it."""
    if moved_parts == "all":
        return model.apply
    if moved_parts != "one":
        raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")

    def one(params, points, point_mask, part_mask, centers, adjacency):
        t, q = model.apply(params, points, point_mask, part_mask, centers, adjacency)
        return keep_one_motion(points, point_mask, part_mask, centers, t, q)

    return one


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
    """

    points_before: np.ndarray
    points_after: np.ndarray
    part_ids: np.ndarray
    translations: np.ndarray
    quaternions: np.ndarray
    centers: np.ndarray
    mesh: trimesh.Trimesh | None


class Repairer:
    """A trained part pose model with its budgets, for batched inference.

    Args:
      model: a Flax module with the :class:`~repair_jax.part_graph.PartGraphPose` call signature.
      params: its parameters.
      budgets: the fixed tensor sizes it was trained with.
      batch_size: objects per jitted call (inputs are chunked and the last chunk padded).
      config: the checkpoint's config (for reference).
      moved_parts: ``"all"`` applies every segment's predicted pose; ``"one"`` keeps only the
        largest predicted rigid motion (:func:`repair_jax.repair.keep_one_motion`): the
        task's prior that one part was moved or turned. It leaves intact parts exactly where
        they are, which matters most on automatic segments and unfamiliar objects (see
        ``docs/repair/``).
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
    ):
        if moved_parts not in ("all", "one"):
            raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")
        self.model, self.params, self.budgets = model, params, budgets
        self.batch_size = int(batch_size)
        self.config = config or {}
        self.moved_parts = moved_parts
        self._apply = jax.jit(predictor(model, moved_parts))

    @classmethod
    def from_pretrained(
        cls, name_or_path, *, batch_size: int = 8, moved_parts: str = "all"
    ) -> Repairer:
        """Load a shipped checkpoint by name (``"chairs"``, ``"tables"``, ``"mugs"``) or a path."""
        model, params, budgets, config = load_checkpoint(name_or_path)
        return cls(
            model, params, budgets, batch_size=batch_size, config=config, moved_parts=moved_parts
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
            t, q = self._apply(self.params, *chunk)
            ts.append(np.asarray(t)[:real])
            qs.append(np.asarray(q)[:real])
        return np.concatenate(ts), np.concatenate(qs)

    def repair(self, objects, *, segmentation: str = "gt", seed: int = 0) -> list[RepairResult]:
        """Segment, pad, predict in jitted batches and apply the poses.

        Args:
          objects: a list of ``PartedObject`` (sampled with ``budgets.num_points`` points),
            ``trimesh.Trimesh`` (one mesh: needs an automatic ``segmentation``),
            :class:`~repair_jax.repair.prepare.SampledObject` (an object with its cloud), or
            ``(points [M, 3], part_ids [M])`` clouds already segmented (``"gt"`` only).
          segmentation: ``"gt"`` (the parts that came with the object), ``"coacd"``,
            ``"crease"`` or ``"auto"`` (:func:`repair_jax.segment.recommended_method` of the
            object's class), run on the object's meshes as in the test protocol.
          seed: object ``i`` is sampled and resampled with ``seed + i``.

        Returns:
          One :class:`RepairResult` per object, in order.

        Raises:
          ValueError: an unknown ``segmentation`` (before any work), a mesh with ``"gt"``, a
            cloud with an automatic segmentation, an object with one segment, a bad cloud.
        """
        check_segmentation(segmentation)
        samples = [_sampled(obj, segmentation) for obj in objects]  # validate before any work
        prepared, parted = [], []
        for i, (sample, obj) in enumerate(zip(samples, objects, strict=True)):
            sample, mesh_source = _draw(sample, obj, self.budgets.num_points, seed + i)
            prep = prepare_parts(
                sample, budgets=self.budgets, segmentation=segmentation, seed=seed + i
            )
            if int(prep.parts.num_parts) < 2:
                raise ValueError(f"repair: object {i} has one segment only; nothing to repair")
            prepared.append((sample.points, prep))
            parted.append(mesh_source)
        stacked = parts_lib.stack_batches([p.parts for _, p in prepared])
        t_all, q_all = self.predict_poses(stacked)
        return [
            _result(points, prep, t_all[i], q_all[i], parted[i], gt=segmentation == "gt")
            for i, (points, prep) in enumerate(prepared)
        ]


def _sampled(obj, segmentation: str):
    """Check one input of :meth:`Repairer.repair` against ``segmentation`` (no sampling yet):
    a ready :class:`SampledObject` for clouds, else None (sampled later by :func:`_draw`)."""
    if isinstance(obj, SampledObject):
        return obj
    if isinstance(obj, objects.PartedObject):
        return None
    if isinstance(obj, trimesh.Trimesh):
        if segmentation == "gt":
            raise ValueError(
                "repair: a trimesh.Trimesh has no ground-truth parts; pass segmentation='coacd', "
                "'crease' or 'auto'"
            )
        return None
    if isinstance(obj, tuple | list) and len(obj) == 2:
        points, ids = (np.asarray(x) for x in obj)
        if points.ndim != 2 or points.shape[-1] != 3 or ids.shape != points.shape[:1]:
            raise ValueError(
                f"repair: a cloud must be (points [M, 3], part_ids [M]); got {points.shape} "
                f"and {ids.shape}"
            )
        if not np.all(np.isfinite(points)):
            raise ValueError("repair: the point cloud contains NaN or inf")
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
    after = _apply_per_point(points, seg, c, t, q)
    mesh = None
    if parted is not None:
        mesh = _repair_mesh(parted, points, seg, c, t, q, gt=gt and len(parted.meshes) == k)
    return RepairResult(points, after.astype(np.float32), seg, t, q, c, mesh)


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
