"""From an object to its part graph (host numpy): sample, segment, contact graph, descriptors.

One object (:func:`prepare_object`):

1. :func:`repair_jax.data.sampling.sample_surface_points` (``with_normals=True``): area-uniform
   surface points with face normals and ground-truth part ids.
2. segmentation (:func:`repair_jax.segment.segment`, ``"gt"`` or ``"coacd"``) -> a segment id
   per point; :func:`split_parts` checks that every segment holds points.
3. :func:`contact_adjacency`: segments ``i, j`` are joined when some point of ``i`` lies within
   ``tolerance`` of some point of ``j`` (:func:`repair_jax.parts.part_adjacency`; default
   tolerance :func:`repair_jax.parts.contact_tolerance`: 3x the median nearest-neighbour spacing).
4. descriptors per segment (ESF, VFH; FoldingNet codes are added later from the padded part
   clouds) and of the whole cloud (the global baseline).

A part graph is :class:`repair_jax.classify.kernels.AttributedGraph` (nodes = segments, node
attributes = descriptors, edges = contact). :func:`build_part_graph` requires **at least two
nodes** (a one-node "graph" is an unsegmented object and every graph kernel degenerates to a
node kernel), non-empty parts and finite descriptors; each violation is a ValueError naming the
problem. :func:`part_placement` and :func:`with_placement` make the ``"<descriptor>+place"`` node
attributes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from repair_jax import parts as parts_lib
from repair_jax.classify import descriptors
from repair_jax.classify import kernels as graph_kernels
from repair_jax.classify.kernels import AttributedGraph, median_sq_distance
from repair_jax.data.sampling import sample_surface_points
from repair_jax.objects import PartedObject
from repair_jax.parallel import process_map
from repair_jax.segment import segment

DESCRIPTORS = ("esf", "vfh", "foldingnet")
# Node attributes "<descriptor>+place": the descriptor beside the part's placement in the object
# (:func:`part_placement`), each block scaled to a unit median squared distance.
PLACE_SUFFIX = "+place"


def split_parts(segment_ids: np.ndarray, num_segments: int | None = None) -> list[np.ndarray]:
    """Point indices of every segment ``0..K-1``. ``segment_ids: [N] int``.

    Raises:
      ValueError: a segment without points ("parts without points"), negative ids.
    """
    ids = np.asarray(segment_ids).reshape(-1)
    if ids.size == 0:
        raise ValueError("no points: every part is empty")
    if ids.min() < 0:
        raise ValueError("segment ids must be non-negative")
    k = int(ids.max()) + 1 if num_segments is None else int(num_segments)
    counts = np.bincount(ids, minlength=k)
    empty = np.flatnonzero(counts[:k] == 0)
    if empty.size:
        raise ValueError(f"part(s) {empty.tolist()} have no points (of {k} parts)")
    return [np.flatnonzero(ids == i) for i in range(k)]


def contact_adjacency(
    points: np.ndarray, segment_ids: np.ndarray, *, tolerance: float | None = None
) -> np.ndarray:
    """Contact graph of the segments: :func:`repair_jax.parts.part_adjacency` over the ``K``
    segments of ``segment_ids: [N]`` (``0..K-1``, every id used), ``points: [N, 3]``;
    ``tolerance`` None: :func:`repair_jax.parts.contact_tolerance`. ``[K, K] bool``."""
    ids = np.asarray(segment_ids).reshape(-1)
    return parts_lib.part_adjacency(
        points, ids, contact_tol=tolerance, num_parts=len(split_parts(ids))
    )


def build_part_graph(
    adjacency: np.ndarray, features: np.ndarray, *, min_nodes: int = 2, name: str = "graph"
) -> AttributedGraph:
    """A part graph from its contact adjacency ``[K, K] bool`` and descriptors ``[K, d]``.

    Raises:
      ValueError: fewer than ``min_nodes`` nodes (default 2: every graph method here needs at
        least two parts), NaN/inf descriptors, shape mismatches; the message starts with
        ``name``.
    """
    feats = np.asarray(features, np.float64)
    if feats.ndim == 2 and not np.all(np.isfinite(feats)):
        bad = np.flatnonzero(~np.all(np.isfinite(feats), axis=1)).tolist()
        raise ValueError(f"{name}: descriptors of part(s) {bad} contain NaN or inf")
    try:
        return graph_kernels.validate_graph((adjacency, feats), min_nodes=min_nodes)
    except ValueError as err:
        raise ValueError(f"{name}: {err}") from None


# ---------------------------------------------------------------------------------------------
# Per-object preparation (runs in worker processes)
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PrepareSettings:
    """How :func:`prepare_object` samples, segments and describes an object.

    Attributes:
      num_points: surface points per object.
      part_points: point budget of each padded part cloud (FoldingNet, graph network input) and
        of the global FoldingNet cloud; larger parts are subsampled (seeded).
      esf_samples: ESF triplets per cloud (PCL: 20000).
      contact_factor: contact tolerance in median point spacings.
      segmentations: which segmentations to compute (``"gt"``, ``"coacd"``).
      seed: sampling seed (per object: ``(seed, object index)`` is used by the caller).
    """

    num_points: int = 2048
    part_points: int = 128
    esf_samples: int = 4000
    contact_factor: float = 3.0
    segmentations: tuple[str, ...] = ("gt", "coacd")
    seed: int = 0


@dataclasses.dataclass
class SegmentedObject:
    """One segmentation of an object and its part descriptors.

    Fields:
      segment_ids: ``[N] int32``; adjacency: ``[K, K] bool``.
      esf: ``[K, 640]``, vfh: ``[K, 308]`` float32 part descriptors.
      part_points: ``[K, M, 3] float32`` part clouds in object coordinates (padded with zeros);
      part_mask: ``[K, M] bool``.
    """

    segment_ids: np.ndarray
    adjacency: np.ndarray
    esf: np.ndarray
    vfh: np.ndarray
    part_points: np.ndarray
    part_mask: np.ndarray

    @property
    def num_parts(self) -> int:
        return int(self.adjacency.shape[0])


@dataclasses.dataclass
class ObjectRecord:
    """Everything the classifiers need about one object (computed once per run).

    Fields:
      name, label: from the object; points ``[N, 3]``; global_esf ``[640]``, global_vfh
      ``[308]``; global_points ``[M, 3]`` (subsampled cloud for the global FoldingNet code);
      segmentations: ``{method: SegmentedObject}``.
    """

    name: str
    label: str
    points: np.ndarray
    global_esf: np.ndarray
    global_vfh: np.ndarray
    global_points: np.ndarray
    segmentations: dict[str, SegmentedObject]


def graph_is_classifiable(seg: SegmentedObject) -> bool:
    """Whether the graph methods can use a segmentation: at least two parts and one contact
    edge (:func:`build_part_graph`'s and the shortest-path kernel's requirements). The experiment
    counts an object whose graph is not classifiable as an error of every graph-based method (and
    leaves it out of their training sets); :func:`build_part_graph` itself raises."""
    return seg.num_parts >= 2 and bool(np.any(seg.adjacency))


def _subsample(idx: np.ndarray, budget: int, rng: np.random.Generator) -> np.ndarray:
    """``idx`` itself when it fits ``budget`` (no draw), else ``budget`` of them, sorted."""
    return idx if len(idx) <= budget else np.sort(rng.choice(idx, budget, replace=False))


def _pad_cloud(points: np.ndarray, budget: int) -> tuple[np.ndarray, np.ndarray]:
    """``points: [n <= budget, 3]`` zero-padded to ``[budget, 3] float32`` with its mask
    ``[budget] bool``: the leading-axis zero padding of :func:`repair_jax.parts.chunks`."""
    (padded,), count = next(parts_lib.chunks([np.asarray(points, np.float32)], budget))
    return padded, np.arange(budget) < count


def describe_parts(
    points: np.ndarray,
    normals: np.ndarray,
    segment_ids: np.ndarray,
    *,
    settings: PrepareSettings,
    seed: int,
) -> SegmentedObject:
    """Contact graph, ESF/VFH descriptors and padded clouds of the segments of one cloud.

    ``points, normals: [N, 3] float32``, ``segment_ids: [N] int``; part ``i``'s ESF uses seed
    ``seed + i``, the part clouds' subsampling ``default_rng((seed, 1))``.
    """
    parts = split_parts(segment_ids)
    adj = contact_adjacency(
        points, segment_ids, tolerance=parts_lib.contact_tolerance(points, settings.contact_factor)
    )
    rng = np.random.default_rng((seed, 1))
    esf, vfh, clouds, masks = [], [], [], []
    for i, idx in enumerate(parts):
        if len(idx) < 3:
            raise ValueError(f"part {i} has {len(idx)} point(s); descriptors need at least 3")
        p, n = points[idx], normals[idx]
        esf.append(descriptors.esf(p, seed=seed + i, num_samples=settings.esf_samples))
        vfh.append(descriptors.vfh(p, n))
        c, m = _pad_cloud(points[_subsample(idx, settings.part_points, rng)], settings.part_points)
        clouds.append(c)
        masks.append(m)
    return SegmentedObject(
        segment_ids=np.asarray(segment_ids, np.int32),
        adjacency=adj,
        esf=np.asarray(esf, np.float32),
        vfh=np.asarray(vfh, np.float32),
        part_points=np.stack(clouds),
        part_mask=np.stack(masks),
    )


def prepare_object(obj: PartedObject, settings: PrepareSettings, seed: int) -> ObjectRecord:
    """Sample, segment (every method in ``settings.segmentations``) and describe one object."""
    points, normals, gt = sample_surface_points(obj, settings.num_points, seed, with_normals=True)
    segs = {}
    for method in settings.segmentations:
        ids = segment(obj, points, method=method, gt_part_ids=gt)
        segs[method] = describe_parts(points, normals, ids, settings=settings, seed=seed)
    rng = np.random.default_rng((seed, 2))
    glob = points[_subsample(np.arange(len(points)), settings.part_points, rng)]
    return ObjectRecord(
        name=obj.name,
        label=obj.label,
        points=points,
        global_esf=descriptors.esf(points, seed=seed, num_samples=settings.esf_samples).astype(
            np.float32
        ),
        global_vfh=descriptors.vfh(points, normals).astype(np.float32),
        global_points=_pad_cloud(glob, settings.part_points)[0],
        segmentations=segs,
    )


def _prepare_task(args: tuple[PartedObject, PrepareSettings, int]) -> ObjectRecord:
    obj, settings, seed = args
    return prepare_object(obj, settings, seed)


def prepare_objects(
    objects: Sequence[PartedObject],
    settings: PrepareSettings,
    *,
    seed: int = 0,
    workers: int = 1,
    log: Callable[[str], None] | None = None,
    desc: str = "objects",
) -> list[ObjectRecord]:
    """:func:`prepare_object` for every object (object ``i`` uses seed ``seed * 100003 + i``),
    in ``workers`` processes of :func:`repair_jax.parallel.process_map` (in order)."""
    tasks = [(o, settings, seed * 100003 + i) for i, o in enumerate(objects)]
    out: list[ObjectRecord] = []
    step = max(1, len(tasks) // 5)
    for i, rec in enumerate(process_map(_prepare_task, tasks, workers=workers, ordered=True)):
        out.append(rec)
        if log is not None and ((i + 1) % step == 0 or i + 1 == len(tasks)):
            log(f"  {desc}: {i + 1}/{len(tasks)} prepared")
    return out


# ---------------------------------------------------------------------------------------------
# Placement-aware node attributes
# ---------------------------------------------------------------------------------------------


def part_placement(seg: SegmentedObject, points: np.ndarray) -> np.ndarray:
    """Where each part sits in its object and how big it is: ``[K, 5]`` float32.

    Columns: centroid height above the object's lowest point and centroid distance from the
    object's vertical axis (both over the object's height), then the part's bounding-box extents
    sorted large to small (over the object's height). Objects stand upright on ``z = 0`` (the
    procedural generator's convention and ShapeNet's after its up-axis is made ``z``). A chair
    seat sits halfway up with a back above it; a table top is the highest part: what the
    pose-invariant ESF/VFH/FoldingNet part descriptors cannot say.

    Args:
      seg: a segmentation of the object (its padded ``part_points`` in object coordinates).
      points: ``[N, 3]`` the object's whole cloud.
    """
    lo, hi = points.min(0), points.max(0)
    height = max(float(hi[2] - lo[2]), 1e-9)
    axis = 0.5 * (lo[:2] + hi[:2])
    out = []
    for pts, m in zip(seg.part_points, seg.part_mask, strict=True):
        q = pts[m]
        c = q.mean(0)
        ext = np.sort(q.max(0) - q.min(0))[::-1]
        out.append([(c[2] - lo[2]) / height, np.linalg.norm(c[:2] - axis) / height, *ext / height])
    return np.asarray(out, np.float32)


def with_placement(
    descriptors: Sequence[np.ndarray], placements: Sequence[np.ndarray], reference: np.ndarray
) -> list[np.ndarray]:
    """``[descriptor / s_d, placement / s_p]`` per graph, ``s`` the root median squared distance
    of each block over the ``reference`` graphs' nodes (indices into the lists): both blocks
    weigh the same in a gaussian node kernel or a Wasserstein ground cost.

    ``descriptors[i]: [K_i, D]``, ``placements[i]: [K_i, 5]`` -> ``[K_i, D + 5] float32``.
    """
    s_d = np.sqrt(median_sq_distance(np.concatenate([descriptors[i] for i in reference])))
    s_p = np.sqrt(median_sq_distance(np.concatenate([placements[i] for i in reference])))
    return [
        np.concatenate([d / max(s_d, 1e-12), p / max(s_p, 1e-12)], axis=1).astype(np.float32)
        for d, p in zip(descriptors, placements, strict=True)
    ]
