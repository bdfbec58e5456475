"""Object repair: damaged part batches, the reconstruction loss, and evaluation.

Two ways to get a :class:`RepairBatch`:

* :func:`make_repair_example` runs the whole protocol on an object: sample a cloud, damage one
  part (mesh and points), segment the *damaged* object (``gt`` or ``coacd``), pad. This is the
  test protocol, and what :class:`repair_jax.inference.Repairer` users see.
* :class:`DamageSampler` damages stored, already segmented objects (a
  :func:`repair_jax.datasets.build_dataset` folder) on the fly, a fresh damage for every step,
  drawn from ``(seed, step)`` only: cheap, endless training data, resumable.

Every point keeps its undamaged position as its target (``target``), so the loss needs no pose
label: the predicted part poses are applied to the damaged parts and the result is compared with
the undamaged parts by Chamfer distance or Sinkhorn EMD.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import geometry, losses, objects
from repair_jax import metrics as metrics_lib
from repair_jax import parts as parts_lib
from repair_jax import segment as segment_lib
from repair_jax.data import sampling
from repair_jax.data.damage import DamageConfig, damage_points, sample_damage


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


def model_inputs(batch: RepairBatch) -> tuple:
    """A part pose model's arguments: ``(points, point_mask, part_mask, centers, adjacency)``."""
    return batch.points, batch.point_mask, batch.part_mask, batch.centers, batch.adjacency


def stack(examples: list[RepairBatch]) -> RepairBatch:
    """Stack single examples into a batch with a leading ``[B]``."""
    return RepairBatch(*(np.stack(field) for field in zip(*examples, strict=True)))


@dataclasses.dataclass(frozen=True)
class RepairBudgets:
    """Fixed tensor sizes, so the jitted model never recompiles.

    Attributes:
      num_points: points sampled on the whole object.
      max_parts: segment budget ``P`` (the smallest segments are merged beyond it).
      points_per_part: point budget ``N`` of each segment.
      adjacency: ``"full"`` (every real pair, the seed's propagation to all parts) or
        ``"contact"`` (segments within ``contact_tol`` in the damaged object).
      contact_tol: contact distance (object units).
    """

    num_points: int = 4096
    max_parts: int = 16
    points_per_part: int = 256
    adjacency: str = "full"
    contact_tol: float = 0.03


def _masked_centers(points: np.ndarray, point_mask: np.ndarray) -> np.ndarray:
    w = point_mask[..., None].astype(np.float64)
    return (np.sum(points * w, -2) / np.maximum(w.sum(-2), 1.0)).astype(np.float32)


def _adjacency(points, point_mask, part_mask, budgets: RepairBudgets) -> np.ndarray:
    p = part_mask.shape[0]
    if budgets.adjacency == "full":
        adj = part_mask[:, None] & part_mask[None, :]
        np.fill_diagonal(adj, False)
        return adj
    ids = np.broadcast_to(np.arange(p)[:, None], point_mask.shape)
    sel = point_mask & part_mask[:, None]
    return parts_lib.part_adjacency(
        points[sel], ids[sel], contact_tol=budgets.contact_tol, num_parts=p
    )


def damage_object(obj: objects.PartedObject, damage) -> objects.PartedObject:
    """The object with ``damage`` applied to the mesh of part ``damage.part``."""
    meshes = list(obj.meshes)
    meshes[damage.part] = meshes[damage.part].copy().apply_transform(damage.matrix())
    return dataclasses.replace(obj, meshes=tuple(meshes))


def make_repair_example(
    obj: objects.PartedObject,
    seed: int,
    *,
    budgets: RepairBudgets = RepairBudgets(),
    segmentation: str = "gt",
    damage: DamageConfig = DamageConfig(),
) -> RepairBatch:
    """The full protocol on one object: sample, damage one part, segment the damaged object, pad.

    Args:
      obj: an undamaged object with at least two parts.
      seed: fixes the sampled cloud, the damage and the resampling.
      budgets: tensor sizes.
      segmentation: ``"gt"`` (the true parts) or an automatic backend of
        :func:`repair_jax.segment.segment` (``"coacd"``, ``"crease"``, ``"auto"``) run on the
        damaged meshes.
      damage: damage strengths.

    Returns:
      One :class:`RepairBatch` (no leading dim).
    """
    if obj.num_parts < 2:
        raise ValueError(f"{obj.name or obj.label}: one part only; repair needs at least two")
    rng = np.random.default_rng([seed, 7])
    cloud, gt_ids = sampling.sample_surface_points(obj, budgets.num_points, seed)
    damaged, dmg = damage_points(cloud, gt_ids, rng, damage)
    if segmentation == "gt":
        seg_ids = gt_ids
    elif segmentation in ("coacd", "crease", "auto"):
        seg_ids = segment_lib.segment(damage_object(obj, dmg), damaged, method=segmentation)
    else:
        raise ValueError(
            f"segmentation must be 'gt', 'coacd', 'crease' or 'auto', got {segmentation!r}"
        )
    pb = parts_lib.pad_parts(
        damaged,
        seg_ids,
        max_parts=budgets.max_parts,
        points_per_part=budgets.points_per_part,
        seed=seed,
        adjacency="full",
        merge_excess=True,
    )
    target = np.where(pb.point_index[..., None] >= 0, cloud[np.maximum(pb.point_index, 0)], 0.0)
    adjacency = _adjacency(pb.points, pb.point_mask, pb.part_mask, budgets)
    return RepairBatch(
        points=pb.points.astype(np.float32),
        target=target.astype(np.float32),
        point_mask=pb.point_mask,
        part_mask=pb.part_mask,
        centers=pb.centers.astype(np.float32),
        adjacency=adjacency,
    )


class DamageSampler:
    """Training batches: stored segmented objects with a fresh damage at every step.

    The batch of step ``k`` depends only on ``(seed, k)``: a killed run resumes with the same
    data. The damaged part is a ground-truth part; every segment slot holding its points moves
    (so an automatic segment straddling two true parts moves in part, as after a real damage).

    Args:
      arrays: a loaded dataset (:func:`repair_jax.datasets.load_dataset` fields plus
        ``part_gt_ids``, ``cloud`` and ``cloud_gt_ids`` from ``load_dataset_extras``), each with
        a leading ``[S]``.
      batch_size: objects per batch.
      seed: base seed.
      damage: damage strengths.
      budgets: adjacency settings (the part budgets are those of the stored tensors).
      extra_damage: probability that each further ground-truth part is damaged as well (one
        part always is). The test protocol damages one part; damaging more in training gives
        the pose heads several damaged parts per object instead of one (``0.5`` is the
        experiment's default); at ``1.0`` nothing is left intact to infer positions from.
    """

    def __init__(
        self,
        arrays: dict,
        batch_size: int,
        seed: int,
        damage: DamageConfig,
        budgets: RepairBudgets = RepairBudgets(),
        extra_damage: float = 0.0,
    ):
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

    def example(self, index: int, rng: np.random.Generator) -> RepairBatch:
        """One damaged example of stored object ``index`` (one part, plus each other part with
        probability ``extra_damage``)."""
        a = {k: v[index] for k, v in self.arrays.items()}
        cloud, cloud_ids = a["cloud"], a["cloud_gt_ids"]
        present = np.unique(cloud_ids)
        first = int(present[rng.integers(present.size)])
        parts = [first]
        if self.extra_damage:
            others = present[present != first]
            parts += [int(p) for p in others[rng.random(others.size) < self.extra_damage]]
        target = a["points"].astype(np.float32)
        points = target.copy()
        for part in parts:
            dmg = sample_damage(rng, cloud[cloud_ids == part].mean(0), part, self.damage)
            hit = a["part_gt_ids"] == part
            points[hit] = dmg.transform(target[hit]).astype(np.float32)
        point_mask, part_mask = a["point_mask"], a["part_mask"]
        return RepairBatch(
            points=points,
            target=target,
            point_mask=point_mask,
            part_mask=part_mask,
            centers=np.where(part_mask[:, None], _masked_centers(points, point_mask), 0.0).astype(
                np.float32
            ),
            adjacency=_adjacency(points, point_mask, part_mask, self.budgets),
        )

    def __call__(self, step: int) -> RepairBatch:
        rng = np.random.default_rng([self.seed, int(step)])
        idx = rng.integers(self.size, size=self.batch_size)
        return stack([self.example(int(i), rng) for i in idx])


def repair_loss(
    name: str = "chamfer", *, object_weight: float = 0.0, object_points: int = 64, **distance_kwargs
):
    """The reconstruction loss ``loss_fn(model, params, batch, rng) -> (loss, metrics)``.

    ``loss = mean over real segments of D(repaired segment, undamaged segment)
    + object_weight * D(repaired object, undamaged object)`` with ``D`` Chamfer (``"chamfer"``)
    or Sinkhorn EMD (``"emd"``); the object term uses the first ``object_points`` slots of every
    segment (slots are in random order) to stay cheap. No pose label is used.
    """
    dist = losses.distance_fn(
        name, losses.SinkhornSettings(**distance_kwargs) if distance_kwargs else None
    )

    def loss_fn(model, params, batch: RepairBatch, rng):
        del rng
        t, q = model.apply(params, *model_inputs(batch))
        repaired = geometry.apply_pose_about(batch.points, batch.centers, t, q)
        pmask = batch.point_mask & batch.part_mask[..., None]
        per_part = dist(repaired, batch.target, pmask, pmask)  # [B, P]
        w = batch.part_mask.astype(per_part.dtype)
        part_term = jnp.sum(per_part * w) / jnp.maximum(jnp.sum(w), 1.0)
        loss = part_term
        metrics = {"part_loss": part_term}
        if object_weight:
            k = min(object_points, batch.points.shape[-2])
            flat = lambda a: a[..., :k, :].reshape(*a.shape[:-3], -1, 3)  # noqa: E731
            fm = pmask[..., :k].reshape(*pmask.shape[:-2], -1)
            obj_term = jnp.mean(dist(flat(repaired), flat(batch.target), fm, fm))
            loss = loss + object_weight * obj_term
            metrics["object_loss"] = obj_term
        return loss, metrics

    return loss_fn


def keep_one_motion(
    points: jax.Array,
    point_mask: jax.Array,
    part_mask: jax.Array,
    centers: jax.Array,
    translation: jax.Array,
    quaternion: jax.Array,
    *,
    tolerance: float = 0.1,
) -> tuple[jax.Array, jax.Array]:
    """Keep only the largest predicted rigid motion; every other segment gets the identity.

    The repair task's prior is that *one* part was moved or turned. The segment the model moves
    most (mean point displacement) defines that motion; a segment keeps its own pose only when it
    is that segment or when the top segment's world-frame motion, applied to it, lands within
    ``tolerance`` x (the top displacement) of where its own pose puts it (an automatic
    segmentation can split the damaged part into several segments that move together). All other
    predicted motions, the small jitter on intact parts and the "repairs" of unfamiliar but intact
    parts, are dropped.

    Args:
      points: ``[..., P, N, 3]`` damaged segment points; point_mask: ``[..., P, N]`` bool;
        part_mask: ``[..., P]`` bool; centers: ``[..., P, 3]`` (each pose acts about its centre).
      translation: ``[..., P, 3]``; quaternion: ``[..., P, 4]``, the model's poses.
      tolerance: relative motion mismatch under which a segment joins the top one's motion.

    Returns:
      ``(translation [..., P, 3], quaternion [..., P, 4])``.
    """
    point_mask = point_mask & part_mask[..., None]
    w = point_mask.astype(points.dtype)
    count = jnp.maximum(jnp.sum(w, -1), 1.0)
    own = geometry.apply_pose_about(points, centers, translation, quaternion)  # [..., P, N, 3]
    disp = jnp.sum(jnp.linalg.norm(own - points, axis=-1) * w, -1) / count  # [..., P]
    disp = jnp.where(part_mask, disp, -1.0)
    top = jnp.argmax(disp, axis=-1)  # [...]
    pick = lambda a: jnp.take_along_axis(a, top[..., None, None], axis=-2)  # noqa: E731
    # The top segment's motion as a world-frame map x -> R (x - c_top) + c_top + t_top.
    t_top, q_top, c_top = pick(translation), pick(quaternion), pick(centers)  # [..., 1, *]
    theirs = geometry.apply_pose_about(
        points,
        jnp.broadcast_to(c_top, centers.shape),
        jnp.broadcast_to(t_top, translation.shape),
        jnp.broadcast_to(q_top, quaternion.shape),
    )
    mismatch = jnp.sum(jnp.linalg.norm(theirs - own, axis=-1) * w, -1) / count
    d_top = jnp.take_along_axis(disp, top[..., None], axis=-1)  # [..., 1]
    keep = part_mask & (
        (jnp.arange(disp.shape[-1]) == top[..., None]) | (mismatch <= tolerance * d_top)
    )
    identity = jnp.asarray((1.0, 0.0, 0.0, 0.0), quaternion.dtype)
    return (
        jnp.where(keep[..., None], translation, 0.0),
        jnp.where(keep[..., None], quaternion, identity),
    )


def evaluate(predict_fn, batch: RepairBatch, size: int) -> dict[str, float]:
    """Mean repair metrics (:func:`repair_jax.metrics.repair_metrics`) over the objects of a
    stacked batch, predicted in chunks of ``size``.

    Args:
      predict_fn: ``predict_fn(chunk) -> (t [size, P, 3], q [size, P, 4])`` (jitted by the caller).
      batch: a :class:`RepairBatch` with a leading ``[B]``.
      size: objects per call.

    Returns:
      ``{metric: mean over the B objects}`` plus ``count`` (B); a rate that an object lacks
      (NaN, e.g. untouched-part success without untouched segments) is averaged over the
      objects that have it.
    """
    rows = []
    for chunk, real in parts_lib.chunks(batch, size):
        t, q = predict_fn(chunk)
        m = jax.device_get(
            _metrics(
                chunk.points, chunk.target, chunk.point_mask, chunk.part_mask, chunk.centers, t, q
            )
        )
        rows.append({k: np.asarray(v)[:real] for k, v in m.items()})
    out = {k: _nanmean(np.concatenate([r[k] for r in rows])) for k in rows[0]}
    out["count"] = int(batch.points.shape[0])
    return out


def _nanmean(values: np.ndarray) -> float:
    """Mean over the objects that have the metric (NaN only if none has)."""
    values = np.asarray(values, np.float64)
    ok = np.isfinite(values)
    return float(np.mean(values[ok])) if ok.any() else float("nan")


_metrics = jax.jit(metrics_lib.repair_metrics_batched)
