"""Damaged repair examples: the test protocol on one object, and the on-the-fly training sampler.

* :func:`make_repair_example` runs the whole protocol on an object: sample a cloud, damage one
  part (mesh and points, :func:`damaged_sample`), then the one preparation
  (:func:`repair_jax.repair.prepare.prepare_parts`: segment the *damaged* object, pad).
* :class:`DamageSampler` damages stored, already segmented objects (a
  :func:`repair_jax.data.datasets.build_dataset` folder) on the fly, a fresh damage for every
  step, drawn from ``(seed, step)`` only: cheap, endless training data, resumable.

Every point keeps its undamaged position as its target, so the loss needs no pose label.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from repair_jax import objects
from repair_jax import parts as parts_lib
from repair_jax.data import sampling
from repair_jax.data.damage import Damage, DamageConfig, damage_points, sample_damage
from repair_jax.repair import frame as frame_lib
from repair_jax.repair.prepare import (
    RepairBatch,
    SampledObject,
    check_segmentation,
    prepare_parts,
    stack,
    with_target,
)


def damage_object(obj: objects.PartedObject, damage) -> objects.PartedObject:
    """The object with ``damage`` applied to the mesh of part ``damage.part``."""
    meshes = list(obj.meshes)
    meshes[damage.part] = meshes[damage.part].copy().apply_transform(damage.matrix())
    return dataclasses.replace(obj, meshes=tuple(meshes))


def damage_cloud(
    cloud: np.ndarray,
    gt_ids: np.ndarray,
    seed: int,
    *,
    damage: DamageConfig = DamageConfig(),
    obj: objects.PartedObject | None = None,
) -> SampledObject:
    """The test protocol's damage of a sampled cloud: one ground-truth part moved or turned,
    drawn from ``np.random.default_rng([seed, 7])``.

    Args:
      cloud: ``[M, 3] float32`` undamaged points; gt_ids: ``[M] int`` their parts.
      seed: the example's seed.
      damage: damage strengths.
      obj: the undamaged object the cloud was sampled on (its damaged meshes become the
        sample's ``source`` for the automatic segmentations); None: a cloud without meshes.
    """
    damaged, dmg = damage_points(cloud, gt_ids, np.random.default_rng([seed, 7]), damage)
    source = None if obj is None else damage_object(obj, dmg)
    return SampledObject(source, damaged, np.asarray(gt_ids))


def damaged_sample(
    obj: objects.PartedObject, seed: int, *, num_points: int, damage: DamageConfig = DamageConfig()
) -> tuple[SampledObject, np.ndarray]:
    """``(damaged sample, undamaged cloud [M, 3])`` of the test protocol: ``num_points`` points
    sampled on ``obj`` with ``seed``, then :func:`damage_cloud`."""
    if obj.num_parts < 2:
        raise ValueError(f"{obj.name or obj.label}: one part only; repair needs at least two")
    cloud, gt_ids = sampling.sample_surface_points(obj, num_points, seed)
    return damage_cloud(cloud, gt_ids, seed, damage=damage, obj=obj), cloud


def make_repair_example(
    obj: objects.PartedObject,
    seed: int,
    *,
    budgets: parts_lib.Budgets = parts_lib.Budgets(),
    segmentation: str = "gt",
    damage: DamageConfig = DamageConfig(),
) -> RepairBatch:
    """The full protocol on one object: sample, damage one part, segment the damaged object, pad.

    Args:
      obj: an undamaged object with at least two parts.
      seed: fixes the sampled cloud, the damage and the resampling.
      budgets: tensor sizes and part graph.
      segmentation: ``"gt"`` (the true parts) or an automatic backend of
        :func:`repair_jax.segment.segment` (``"coacd"``, ``"crease"``, ``"auto"``) run on the
        damaged meshes.
      damage: damage strengths.

    Returns:
      One :class:`RepairBatch` (no leading dim).
    """
    check_segmentation(segmentation)
    sample, cloud = damaged_sample(obj, seed, num_points=budgets.num_points, damage=damage)
    prepared = prepare_parts(sample, budgets=budgets, segmentation=segmentation, seed=seed)
    return with_target(prepared.parts, cloud)


def example_from_cloud(
    cloud: np.ndarray,
    gt_ids: np.ndarray,
    seed: int,
    *,
    budgets: parts_lib.Budgets,
    damage: DamageConfig = DamageConfig(),
) -> RepairBatch:
    """:func:`make_repair_example` with ``gt`` parts on an already sampled cloud
    (``cloud [M, 3] float32``, ``gt_ids [M]``): the same damage, padding and graph."""
    sample = damage_cloud(cloud, gt_ids, seed, damage=damage)
    prepared = prepare_parts(sample, budgets=budgets, segmentation="gt", seed=seed)
    return with_target(prepared.parts, np.asarray(cloud, np.float32))


# The residual damage of DamageSampler's fine_damage examples: about what one model pass leaves
# (the shipped any-frame models' mean rotation error on placed and failed parts alike is 10-12
# degrees, translation error 0.04-0.06), down to nothing.
FINE_DAMAGE = DamageConfig(
    max_angle_deg=15.0, min_angle_deg=0.0, max_translation=0.075, min_translation=0.0, mode="both"
)


class _Draw(NamedTuple):
    """The random numbers of one training example: its ``damages`` (one per damaged part, in
    the order drawn) and the frame's ``yaw`` in radians (None: the stored frame)."""

    damages: tuple[Damage, ...]
    yaw: float | None


def _masked_centers(points: np.ndarray, point_mask: np.ndarray) -> np.ndarray:
    w = point_mask[..., None].astype(np.float64)
    return (np.sum(points * w, -2) / np.maximum(w.sum(-2), 1.0)).astype(np.float32)


class DamageSampler:
    """Training batches: stored segmented objects with a fresh damage at every step.

    The batch of step ``k`` depends only on ``(seed, k)``: a killed run resumes with the same
    data. ``sampler(k, rows)`` builds only rows ``rows`` of it (a process's share of a
    multi-process batch, :func:`repair_jax.parallel.process_rows`), exactly those of
    ``sampler(k)``. The damaged part is a ground-truth part; every segment slot holding its
    points moves (so an automatic segment straddling two true parts moves in part, as after a
    real damage).

    Args:
      arrays: a loaded dataset (:func:`repair_jax.data.datasets.load_dataset` fields plus
        ``part_gt_ids``, ``cloud`` and ``cloud_gt_ids`` from ``load_dataset_extras``), each with
        a leading ``[S]``.
      batch_size: objects per batch.
      seed: base seed.
      damage: damage strengths.
      budgets: the part graph settings (``adjacency``, ``contact_tol``); the part budgets are
        those of the stored tensors.
      extra_damage: probability that each further ground-truth part is damaged as well (one
        part always is). The test protocol damages one part; damaging more in training gives
        the pose heads several damaged parts per object instead of one (``0.5`` is the
        experiment's default); at ``1.0`` nothing is left intact to infer positions from.
      frame_jitter_deg: None (default): examples stay in the stored (generator's) frame. A
        number ``J``: every damaged example is put in the canonical frame inference gives it
        (:func:`repair_jax.repair.frame.bbox_frame` of the *damaged* points) at a yaw drawn
        uniformly in ``[-J, J]`` degrees, points and targets alike, the part graph rebuilt there.
        ``J = 180 / K`` covers the yaw error of ``K`` inference hypotheses
        (:func:`repair_jax.repair.frame.predict_any_frame`).
      fine_damage: probability that an example is a *residual* one: its damages drawn from
        ``fine`` instead of ``damage``. The test protocol's damage is never small (15-45
        degrees, 0.1-0.3), so a model trained on it alone never sees what a refinement pass
        (:func:`repair_jax.repair.refine.refine_poses`) shows it: a part a few degrees and
        centimetres off. ``0`` (default) draws no extra random number (the stream is as before).
      fine: the residual examples' damage strengths.
    """

    def __init__(
        self,
        arrays: dict,
        batch_size: int,
        seed: int,
        damage: DamageConfig,
        budgets: parts_lib.Budgets = parts_lib.Budgets(),
        extra_damage: float = 0.0,
        frame_jitter_deg: float | None = None,
        fine_damage: float = 0.0,
        fine: DamageConfig = FINE_DAMAGE,
    ):
        if not 0.0 <= fine_damage <= 1.0:
            raise ValueError(f"DamageSampler: fine_damage must be in [0, 1], got {fine_damage}")
        self.fine_damage, self.fine = float(fine_damage), fine
        if frame_jitter_deg is not None and not 0.0 <= frame_jitter_deg <= 180.0:
            raise ValueError(
                "DamageSampler: frame_jitter_deg must be None or in [0, 180], "
                f"got {frame_jitter_deg}"
            )
        self.frame_jitter_deg = frame_jitter_deg
        if not 0.0 <= extra_damage <= 1.0:
            raise ValueError(f"DamageSampler: extra_damage must be in [0, 1], got {extra_damage}")
        self.extra_damage = float(extra_damage)
        self.arrays = {
            k: np.asarray(arrays[k])
            for k in ("points", "point_mask", "part_mask", "part_gt_ids", "cloud", "cloud_gt_ids")
        }
        self.size = self.arrays["points"].shape[0]
        if self.size < 1:
            raise ValueError("DamageSampler: the dataset is empty")
        self.batch_size, self.seed, self.damage, self.budgets = batch_size, seed, damage, budgets
        self._parts_cache: dict[int, tuple[np.ndarray, dict[int, np.ndarray]]] = {}

    def _parts_of(self, index: int) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """``(parts, centroids)`` of stored object ``index``: the ground-truth parts present in
        its cloud (sorted) and each one's centroid ``[3] float32`` (computed once per object)."""
        known = self._parts_cache.get(index)
        if known is None:
            cloud, ids = self.arrays["cloud"][index], self.arrays["cloud_gt_ids"][index]
            present = np.unique(ids)
            known = present, {int(p): cloud[ids == p].mean(0) for p in present}
            self._parts_cache[index] = known
        return known

    def _damaged_parts(self, present: np.ndarray, rng: np.random.Generator) -> list[int]:
        first = int(present[rng.integers(present.size)])
        parts = [first]
        if self.extra_damage:
            others = present[present != first]
            parts += [int(p) for p in others[rng.random(others.size) < self.extra_damage]]
        return parts

    def _draw(self, index: int, rng: np.random.Generator) -> _Draw:
        """The random numbers of one example of stored object ``index``, in the order the stream
        ``rng`` gives them: the damaged parts, each one's damage, then the frame's yaw."""
        present, centroids = self._parts_of(index)
        strength = self.damage
        if self.fine_damage and rng.random() < self.fine_damage:
            strength = self.fine
        damages = tuple(
            sample_damage(rng, centroids[part], part, strength)
            for part in self._damaged_parts(present, rng)
        )
        yaw = None
        if self.frame_jitter_deg is not None:
            yaw = float(np.radians(rng.uniform(-self.frame_jitter_deg, self.frame_jitter_deg)))
        return _Draw(damages, yaw)

    def _build(self, index: int, draw: _Draw) -> RepairBatch:
        """The damaged example of stored object ``index`` that ``draw`` describes."""
        a = {k: v[index] for k, v in self.arrays.items()}
        target = a["points"].astype(np.float32)
        points = target.copy()
        for dmg in draw.damages:
            hit = a["part_gt_ids"] == dmg.part
            points[hit] = dmg.transform(target[hit]).astype(np.float32)
        point_mask, part_mask = a["point_mask"], a["part_mask"]
        centers = np.where(part_mask[:, None], _masked_centers(points, point_mask), 0.0)
        adjacency = parts_lib.padded_part_adjacency(
            points,
            point_mask,
            part_mask,
            adjacency=self.budgets.adjacency,
            contact_tol=self.budgets.contact_tol,
        )
        example = RepairBatch(
            points=points,
            target=target,
            point_mask=point_mask,
            part_mask=part_mask,
            centers=centers.astype(np.float32),
            adjacency=adjacency,
        )
        if draw.yaw is None:
            return example
        observed = frame_lib.observed_points(example)
        return frame_lib.to_frame(example, frame_lib.bbox_frame(observed, draw.yaw), self.budgets)

    def example(self, index: int, rng: np.random.Generator) -> RepairBatch:
        """One damaged example of stored object ``index`` (one part, plus each other part with
        probability ``extra_damage``), its random numbers drawn from ``rng``."""
        return self._build(index, self._draw(index, rng))

    def __call__(self, step: int, rows: slice | None = None) -> RepairBatch:
        """Global batch ``step`` (every field ``[batch_size, ...]``), or only its rows ``rows``
        (a slice of ``range(batch_size)``, e.g. :func:`repair_jax.parallel.process_rows`):
        exactly those rows of the whole batch, ``[len(rows), ...]``.

        Every row's random numbers come, in row order, from one stream ``(seed, step)``, so a
        process that builds rows ``rows`` also draws (but does not build) the rows before them:
        a few random numbers each (the parts' centroids are computed once per object), against
        the damage, centres, part graph and frame of a built row."""
        rng = np.random.default_rng([self.seed, int(step)])
        idx = rng.integers(self.size, size=self.batch_size)
        wanted = range(self.batch_size) if rows is None else range(self.batch_size)[rows]
        if not wanted:
            raise ValueError(f"DamageSampler: rows {rows} of a batch of {self.batch_size} is empty")
        draws = [self._draw(int(i), rng) for i in idx[: max(wanted) + 1]]
        return stack([self._build(int(idx[r]), draws[r]) for r in wanted])
