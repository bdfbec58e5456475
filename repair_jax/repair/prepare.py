"""The one preparation of the repair task: a sampled object -> segments -> padded parts.

The test protocol (:func:`repair_jax.repair.make_repair_example`, every test set and check set)
and inference (:class:`repair_jax.repair.Repairer`) both call :func:`prepare_parts`, so a model
sees at inference exactly the tensors it is evaluated on: the same segmentation backend, the same
part budget (``merge_excess``), the same resampling and the same part graph.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from repair_jax import parts as parts_lib
from repair_jax import segment as segment_lib

#: Segmentation names of the repair task: ``"gt"`` (the ground-truth parts that came with the
#: sampled points) or a backend of :func:`repair_jax.segment.segment` run on the (damaged) meshes.
SEGMENTATIONS = ("gt", "coacd", "crease", "auto")


def check_segmentation(segmentation: str) -> str:
    """``segmentation`` if it is one of :data:`SEGMENTATIONS`, else ``ValueError`` naming them."""
    if segmentation not in SEGMENTATIONS:
        raise ValueError(
            f"segmentation must be one of {', '.join(map(repr, SEGMENTATIONS))}, "
            f"got {segmentation!r}"
        )
    return segmentation


class RepairBatch(NamedTuple):
    """A damaged object as padded parts, with the undamaged target of every point.

    Fields (one object; a batch adds a leading ``[B]`` to each):
      points: ``[P, N, 3] float32`` damaged points of each segment (what the model sees).
      target: ``[P, N, 3] float32`` the same points in the undamaged object.
      point_mask: ``[P, N] bool`` True for a real, distinct point.
      part_mask: ``[P] bool`` True for a real segment.
      centers: ``[P, 3] float32`` centre of each damaged segment; the predicted pose of a
        segment acts about it (:func:`repair_jax.geometry.apply_pose_about`).
      adjacency: ``[P, P] bool`` part graph of the damaged object.
    """

    points: np.ndarray
    target: np.ndarray
    point_mask: np.ndarray
    part_mask: np.ndarray
    centers: np.ndarray
    adjacency: np.ndarray


def model_inputs(batch) -> tuple:
    """A part pose model's arguments ``(points, point_mask, part_mask, centers, adjacency)`` of a
    :class:`RepairBatch` or :class:`~repair_jax.parts.PartBatch`."""
    return batch.points, batch.point_mask, batch.part_mask, batch.centers, batch.adjacency


def stack(examples: list[RepairBatch]) -> RepairBatch:
    """Stack single examples into a batch with a leading ``[B]``."""
    return RepairBatch(*(np.stack(field) for field in zip(*examples, strict=True)))


class SampledObject(NamedTuple):
    """An object with the cloud sampled on it: what :func:`prepare_parts` segments.

    Fields:
      source: what the segmentation backends cut (a ``PartedObject`` or ``trimesh.Trimesh``);
        None for a cloud that came without meshes (then only ``"gt"`` applies).
      points: ``[M, 3] float32`` the sampled (possibly damaged) points.
      part_ids: ``[M] int`` the ground-truth (or given) part of every point.
    """

    source: Any
    points: np.ndarray
    part_ids: np.ndarray


class PreparedParts(NamedTuple):
    """The output of :func:`prepare_parts`.

    Fields:
      parts: a :class:`~repair_jax.parts.PartBatch` of the budgets, its ``adjacency`` the
        budgets' part graph of the padded points.
      segment_ids: ``[M] int64`` the padded part (``0..K-1``) of every input point, after any
        merge to the part budget.
    """

    parts: parts_lib.PartBatch
    segment_ids: np.ndarray


def segment_points(sample: SampledObject, segmentation: str) -> np.ndarray:
    """Part ids ``[M]`` of ``sample.points``: its ``part_ids`` for ``"gt"``, else what
    :func:`repair_jax.segment.segment` gives for that backend (``"auto"``:
    :func:`repair_jax.segment.recommended_method` of the object's class) on ``sample.source``."""
    check_segmentation(segmentation)
    if segmentation == "gt":
        return np.asarray(sample.part_ids)
    if sample.source is None:
        raise ValueError(
            f"segmentation={segmentation!r} needs meshes; a (points, part_ids) cloud is already "
            "segmented (use 'gt')"
        )
    return segment_lib.segment(sample.source, sample.points, method=segmentation)


def prepare_parts(
    sample: SampledObject, *, budgets: parts_lib.Budgets, segmentation: str, seed: int
) -> PreparedParts:
    """Segment a sampled object and pad it to ``budgets``: the one preparation of the task.

    Args:
      sample: the object and its cloud (``points [M, 3]``, ``part_ids [M]``).
      budgets: part budgets (``max_parts``, ``points_per_part``, ``merge_excess``) and the part
        graph (``adjacency``, ``contact_tol``); ``num_points`` is the sampler's business.
      segmentation: one of :data:`SEGMENTATIONS`.
      seed: seed of the resampling of every part to ``points_per_part`` points.

    Returns:
      :class:`PreparedParts`.
    """
    seg_ids = segment_points(sample, segmentation)
    ids = parts_lib.fit_part_budget(
        sample.points, seg_ids, max_parts=budgets.max_parts, merge_excess=budgets.merge_excess
    )
    pb = parts_lib.pad_parts(
        sample.points,
        ids,
        max_parts=budgets.max_parts,
        points_per_part=budgets.points_per_part,
        seed=seed,
        adjacency="full",
    )
    adjacency = parts_lib.padded_part_adjacency(
        pb.points,
        pb.point_mask,
        pb.part_mask,
        adjacency=budgets.adjacency,
        contact_tol=budgets.contact_tol,
    )
    return PreparedParts(pb._replace(adjacency=adjacency), ids)


def with_target(parts: parts_lib.PartBatch, undamaged: np.ndarray) -> RepairBatch:
    """The :class:`RepairBatch` of padded damaged parts whose points came from
    ``undamaged: [M, 3]`` (point ``i`` of the damaged cloud was point ``i`` there)."""
    idx = parts.point_index
    target = np.where(idx[..., None] >= 0, undamaged[np.maximum(idx, 0)], 0.0)
    return RepairBatch(
        points=parts.points.astype(np.float32),
        target=target.astype(np.float32),
        point_mask=parts.point_mask,
        part_mask=parts.part_mask,
        centers=parts.centers.astype(np.float32),
        adjacency=parts.adjacency,
    )
