"""A user's object as a frame-invariant part graph (host numpy): the one data path of the
shipped classifier (:mod:`repair_jax.classify.classifier`), for training, evaluation and inference.

1. :func:`prepare_input`: points. A mesh or :class:`~repair_jax.objects.PartedObject` is mapped
   to the standard frame (:func:`standard_frame`: height 1, on ``z = 0``, float64) and sampled
   (:func:`repair_jax.data.sampling.sample_surface_points`, ``num_points``, face normals); a
   ``(points, part_ids)`` cloud is used as given (subsampled to ``num_points`` when larger), its
   normals estimated per part (:func:`estimate_normals`).
2. segments: the object's own parts when it has two or more (a PartedObject's parts, a cloud's
   ids); a one-part mesh is segmented by the recommended backend
   (:func:`repair_jax.segment.recommended_method` of an unknown class, ``"crease"``, with the
   default :class:`~repair_jax.segment.CreaseConfig`: the class is what is predicted), and by
   CoACD when that leaves a single segment (:data:`ONE_SEGMENT_FALLBACK`). More than
   ``max_parts`` segments, or segments of fewer than ``min_segment_points`` points: the smallest
   are merged into their nearest (:func:`repair_jax.parts.merge_smallest_parts`).
3. :func:`object_graph`: per segment VFH (:func:`repair_jax.classify.descriptors.vfh`, viewpoint
   along +z, normals oriented by :func:`orient_normals`) beside :func:`placement_features`;
   edges: the contact graph (:func:`repair_jax.classify.contact_adjacency`).

Speed: the descriptors of all segments are computed at once
(:mod:`repair_jax.classify.segment_features`) and meshes are sampled from their arrays
(:func:`_scaled_faces`, no trimesh copies), with bitwise the numbers of the one-segment,
copy-the-mesh path (``tests/classify/test_classifier_speed_equivalence.py`` keeps that path as
its reference), so the shipped checkpoint's features and predictions are unchanged.

Frames: every feature is invariant to a translation, a uniform scale and a turn about the up axis:
VFH is centred on the part's centroid, its distances are over the part's largest centroid
distance, its viewpoint (+z) and :func:`orient_normals` are kept by a turn about z;
:func:`placement_features` uses heights and horizontal distances over the object's height and
principal-axis extents; the contact tolerance follows the point spacing. Sampling draws the same
barycentric coordinates in any frame, so a moved mesh gives the moved points up to rounding
(measured in ``tests/classify/test_classifier.py`` and ``docs/classification``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from repair_jax import objects as objects_lib
from repair_jax import parts as parts_lib
from repair_jax.classify import descriptors, segment_features
from repair_jax.classify.segment_features import sort_segments
from repair_jax.data import sampling
from repair_jax.segment import CreaseConfig, recommended_method, segment

PLACEMENT_DIM = 6
#: ``segmentation="auto"``: a one-part mesh that the recommended backend leaves in one segment (no
#: part graph: a smooth one-piece sled chair, ``docs/classification``) is segmented by this one.
ONE_SEGMENT_FALLBACK = "coacd"
SEGMENTATIONS = ("auto", "given", "crease", "coacd")


@dataclasses.dataclass(frozen=True)
class FeatureSettings:
    """How an object becomes a part graph (:func:`prepare_input`, :func:`object_graph`).

    Attributes:
      num_points: surface points sampled per mesh (clouds larger than this are subsampled).
      max_parts: the part budget (more segments: the smallest merged).
      contact_factor: contact tolerance in median point spacings.
      normal_neighbours: neighbours (within a part) of the PCA normals of a cloud.
      min_segment_points: smaller segments are merged into their nearest
        (:func:`merge_small_segments`): a descriptor of a few points is noise.
      vfh_smoothing: gaussian blur of each VFH sub-histogram, in bins
        (:func:`repair_jax.classify.descriptors.smooth_vfh`); 0 (checkpoints saved before it
        existed): none.
    """

    num_points: int = 2048
    max_parts: int = 24
    contact_factor: float = 3.0
    normal_neighbours: int = 12
    min_segment_points: int = 8
    vfh_smoothing: float = 0.0

    @property
    def num_features(self) -> int:
        return descriptors.VFH_DIM + PLACEMENT_DIM


class PreparedInput(NamedTuple):
    """One object ready to describe: ``points, normals: [N, 3] float32`` in the standard frame
    (:func:`standard_frame`: z up, height 1), ``segment_ids: [N] int32`` (``0..K-1``, every id
    used, ``K <= max_parts``), ``input_points: [N, 3] float32`` the same points in the input's
    frame."""

    points: np.ndarray
    normals: np.ndarray
    segment_ids: np.ndarray
    input_points: np.ndarray


# ---------------------------------------------------------------------------------------------
# Features (host numpy)
# ---------------------------------------------------------------------------------------------


def placement_features(points: np.ndarray, segment_ids: np.ndarray) -> np.ndarray:
    """Where each segment sits in the object and how big it is, in any frame: ``[K, 6]``
    (:func:`repair_jax.classify.segment_features.segment_placement`). ``points: [N, 3]`` (z up),
    ``segment_ids: [N]`` contiguous."""
    return segment_features.segment_placement(points, sort_segments(segment_ids))


def orient_normals(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """One part's normals ``[n, 3]`` oriented the same way in any frame
    (:func:`repair_jax.classify.segment_features.orient_segment_normals` of one segment)."""
    one = sort_segments(np.zeros(len(points), np.int64))
    return segment_features.orient_segment_normals(np.asarray(points, np.float64), normals, one)


def estimate_normals(points: np.ndarray, segment_ids: np.ndarray, neighbours: int) -> np.ndarray:
    """Unit normals ``[N, 3] float32`` of a cloud: the smallest principal axis of each point's
    ``neighbours`` nearest points of its own segment (sign arbitrary: VFH orients normals to its
    viewpoint). A segment of fewer than 3 points gets +z.

    One k-d tree query per segment; the scatter matrices (:func:`_scatter_lower`) and their
    eigenvectors of all the segments with as many neighbours at once (each matrix is computed
    alone either way, so the normals do not depend on the other segments)."""
    pts = np.asarray(points, np.float64)
    segs = sort_segments(segment_ids)
    by_k: dict[int, list] = {}
    for s in segs.slices():
        n = s.stop - s.start
        if n >= 3:
            k = min(int(neighbours), n)
            _, nb = cKDTree(pts[segs.order[s]]).query(pts[segs.order[s]], k=k)
            by_k.setdefault(k, []).append((s, nb.reshape(n, k) + s.start))
    grouped = pts[segs.order]
    normals = np.tile(np.array([0.0, 0.0, 1.0]), (len(pts), 1))
    for k, found in by_k.items():
        q = grouped[np.concatenate([nb for _, nb in found])]
        q = q - np.add.reduce(q, axis=1, keepdims=True) / k  # q.mean(1, keepdims=True)
        _, vecs = np.linalg.eigh(_scatter_lower(q))
        normals[np.concatenate([segs.order[s] for s, _ in found])] = vecs[:, :, 0]
    return normals.astype(np.float32)


def _scatter_lower(q: np.ndarray) -> np.ndarray:
    """``[n, 3, 3]``: the lower triangle of ``np.einsum("nki,nkj->nij", q, q)`` for
    ``q: [n, k, 3]``, its sum over ``k`` taken in the same order (element by element, first to
    last), and zeros above the diagonal (``np.linalg.eigh`` reads the lower triangle only). Six
    sums instead of nine, on contiguous columns: a quarter of einsum's time."""
    columns = np.ascontiguousarray(q.transpose(2, 1, 0))  # [3, k, n]
    out = np.zeros((q.shape[0], 3, 3))
    for i in range(3):
        for j in range(i + 1):
            total = columns[i, 0] * columns[j, 0]
            for k in range(1, q.shape[1]):
                total += columns[i, k] * columns[j, k]
            out[:, i, j] = total
    return out


def object_graph(prep: PreparedInput, settings: FeatureSettings) -> tuple[np.ndarray, np.ndarray]:
    """``(nodes [K, 314] float32, adjacency [K, K] bool)``: VFH (smoothed by
    ``settings.vfh_smoothing``) beside
    :func:`placement_features` per segment
    (:mod:`repair_jax.classify.segment_features`, all segments at once), and the contact graph.

    Raises:
      ValueError: a segment with fewer than 3 points (VFH needs them).
    """
    segs = sort_segments(prep.segment_ids)
    vfh = segment_features.segment_vfh(prep.points, prep.normals, segs)
    if settings.vfh_smoothing > 0:
        vfh = descriptors.smooth_vfh(vfh, settings.vfh_smoothing)
    place = segment_features.segment_placement(prep.points, segs)
    if segs.num_segments == 1:
        adj = np.zeros((1, 1), bool)
    else:
        tol = parts_lib.contact_tolerance(prep.points, settings.contact_factor)
        adj = parts_lib.part_adjacency(
            prep.points, prep.segment_ids, contact_tol=tol, num_parts=segs.num_segments
        )
    return np.concatenate([vfh, place], axis=1), adj


def merge_small_segments(points: np.ndarray, segment_ids: np.ndarray, min_points: int):
    """Contiguous ids ``[N]`` where every segment holds at least ``min_points`` points (or only
    one segment is left): the smallest segment merged into its nearest, one at a time
    (:func:`repair_jax.parts.merge_smallest_parts`)."""
    ids = np.unique(np.asarray(segment_ids), return_inverse=True)[1]
    while ids.max() > 0 and np.bincount(ids).min() < min_points:
        ids = parts_lib.merge_smallest_parts(points, ids, int(ids.max()))
    return ids


def _checked_cloud(points, ids, what: str) -> tuple[np.ndarray, np.ndarray]:
    points, ids = np.asarray(points), np.asarray(ids)
    if points.ndim != 2 or points.shape[-1] != 3 or ids.shape != points.shape[:1]:
        raise ValueError(
            f"{what}: a cloud must be (points [N, 3], part_ids [N]); got {points.shape} and "
            f"{ids.shape}"
        )
    if len(points) < 3:
        raise ValueError(f"{what}: the cloud has {len(points)} point(s); need at least 3")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{what}: the point cloud contains NaN or inf")
    if not np.issubdtype(ids.dtype, np.integer) or ids.min() < 0:
        raise ValueError(f"{what}: part_ids must be non-negative integers")
    return points.astype(np.float32), ids


def _checked_meshes(meshes, what: str) -> None:
    if not meshes:
        raise ValueError(f"{what}: no meshes")
    for k, m in enumerate(meshes):
        if len(m.faces) == 0:
            raise ValueError(f"{what}: mesh {k} is empty (no faces)")
        if not np.all(np.isfinite(m.vertices)):
            raise ValueError(f"{what}: mesh {k} has NaN or inf vertices")
    # zero area: checked on the moved triangles (_scaled_faces), without trimesh's cache checks


def _as_parted(obj, what: str):
    """A PartedObject, or a ``(points, part_ids)`` pair checked; TypeError for anything else."""
    if isinstance(obj, objects_lib.PartedObject):
        _checked_meshes(obj.meshes, what)
        return obj
    if isinstance(obj, trimesh.Trimesh):
        _checked_meshes([obj], what)
        return objects_lib.PartedObject("object", ("object",), (obj,), name="mesh")
    if isinstance(obj, tuple | list) and len(obj) == 2:
        return _checked_cloud(*obj, what)
    raise TypeError(
        f"{what}: expected a trimesh.Trimesh, a PartedObject or (points, part_ids), got "
        f"{type(obj).__name__}"
    )


def _segment_mesh(obj, points, gt, segmentation: str) -> np.ndarray:
    """Segment ids of the points of a PartedObject under ``segmentation``."""
    if segmentation == "given" or (segmentation == "auto" and obj.num_parts >= 2):
        return segment(obj, points, method="gt", gt_part_ids=gt)
    method = recommended_method(None) if segmentation == "auto" else segmentation
    unlabelled = dataclasses.replace(obj, label=None)  # the class is what we predict
    config = CreaseConfig() if method == "crease" else None
    ids = segment(unlabelled, points, method=method, config=config)
    if segmentation == "auto" and method != ONE_SEGMENT_FALLBACK and ids.max() == 0:
        ids = segment(unlabelled, points, method=ONE_SEGMENT_FALLBACK)
    return ids


def standard_frame(points: np.ndarray) -> tuple[float, np.ndarray]:
    """``(scale, shift [3])`` taking ``points: [N, 3]`` (float64, z up) to height 1, standing on
    ``z = 0`` with the bounding box centred on x/y: ``(p - shift) / scale``. Done in float64
    before sampling, so that a moved input gives the same float32 points up to rounding of the
    vertices (the features are invariant anyway; this keeps float32 sampling error from depending
    on the input's offset and scale)."""
    lo, hi = points.min(0), points.max(0)
    shift = np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]])
    scale = float(hi[2] - lo[2])
    if not scale > 0:
        scale = max(float(np.max(hi - lo)), 1e-12)  # a flat object: its largest extent
    return scale, shift


def _standard_transform(scale: float, shift: np.ndarray) -> np.ndarray:
    """``[4, 4]`` the map ``p -> (p - shift) / scale`` of :func:`standard_frame`."""
    transform = np.eye(4) / scale
    transform[3, 3] = 1.0
    transform[:3, 3] = -shift / scale
    return transform


def _scaled(obj, scale: float, shift: np.ndarray):
    """A PartedObject with every mesh mapped by ``(p - shift) / scale`` (float64 vertices)."""
    transform = _standard_transform(scale, shift)
    return dataclasses.replace(
        obj, meshes=tuple(m.copy().apply_transform(transform) for m in obj.meshes)
    )


def _scaled_faces(obj, scale: float, shift: np.ndarray, what: str = "object"):
    """``(triangles [F, 3, 3], face normals [F, 3], part of every face [F] int32)``, float64, of
    :func:`_scaled` ``(obj, scale, shift)`` as ``sample_surface_points`` reads them (trimesh's
    ``apply_transform`` of a copy, its ``triangles``, its ``face_normals`` recomputed from the
    moved triangles), computed on the arrays without building the meshes: the same numbers.

    Raises:
      ValueError: a part of zero area (at most 1e-12 of the object's height squared), naming
        ``what`` and the part."""
    transform = _standard_transform(scale, shift)
    identity = trimesh.util.allclose(transform, np.eye(4), 1e-8)  # apply_transform's early exit
    triangles = []
    for mesh in obj.meshes:  # a product per mesh, as apply_transform takes it
        vertices = np.asarray(mesh.vertices, np.float64)
        if not identity:
            vertices = trimesh.transformations.transform_points(vertices, transform)
        triangles.append(vertices[np.asarray(mesh.faces)])
    tri = np.concatenate(triangles)
    crosses = trimesh.triangles.cross(tri)  # elementwise: all faces at once
    starts = np.cumsum([0] + [len(t) for t in triangles])
    area = np.add.reduceat(trimesh.triangles.area(crosses=crosses), starts[:-1])
    if not np.all(area > 1e-12):
        raise ValueError(f"{what}: mesh {int(np.argmin(area > 1e-12))} has zero surface area")
    normals = np.zeros((len(tri), 3))
    for a, b in zip(starts[:-1], starts[1:], strict=True):  # trimesh unitizes mesh by mesh
        unit, valid = trimesh.triangles.normals(triangles=tri[a:b], crosses=crosses[a:b])
        normals[a:b][valid] = unit  # zeros for degenerate faces, as face_normals
    face_part = np.repeat(np.arange(len(triangles), dtype=np.int32), np.diff(starts))
    return tri, normals, face_part


def _sampled_mesh_points(item, settings: FeatureSettings, seed: int, segmentation: str, what):
    """``(points [N, 3] float32, normals [N, 3] float32, segment ids [N], scale, shift)`` of a
    PartedObject: mapped to :func:`standard_frame`, sampled by area (the draws of
    :func:`repair_jax.data.sampling.sample_surface_points`) and segmented
    (:func:`_segment_mesh`; a mesh backend gets the moved meshes)."""
    scale, shift = standard_frame(np.concatenate([m.vertices for m in item.meshes]))
    tri, face_normals, face_part = _scaled_faces(item, scale, shift, what)
    face, points = sampling._area_uniform(tri, settings.num_points, seed)
    points, normals, gt = points.astype(np.float32), face_normals[face], face_part[face]
    normals = normals.astype(np.float32)
    if segmentation == "given" or (segmentation == "auto" and item.num_parts >= 2):
        ids = _segment_mesh(item, points, gt, segmentation)  # "gt": the meshes are not read
    else:
        ids = _segment_mesh(_scaled(item, scale, shift), points, gt, segmentation)
    return points, normals, ids, scale, shift


def _cloud_points(points, ids, settings: FeatureSettings, seed: int, rotation):
    """``(points [N, 3] float32 in the standard frame, contiguous ids [N], scale, shift)`` of a
    checked cloud: turned z-up, subsampled to ``num_points`` when larger."""
    points = points.astype(np.float64) if rotation is None else points @ rotation.T
    if len(points) > settings.num_points:
        keep = np.sort(np.random.default_rng(seed).choice(len(points), settings.num_points, False))
        points, ids = points[keep], ids[keep]
    scale, shift = standard_frame(points)
    points = ((points - shift) / scale).astype(np.float32)
    return points, np.unique(ids, return_inverse=True)[1], scale, shift


def prepare_input(
    obj,
    settings: FeatureSettings,
    seed: int,
    *,
    segmentation: str = "auto",
    rotation: np.ndarray | None = None,
    what: str = "object",
) -> PreparedInput:
    """Sample (meshes) or take (clouds) the points of one input and segment them.

    Args:
      obj: a ``trimesh.Trimesh``, a ``PartedObject`` or ``(points [N, 3], part_ids [N])``.
      seed: the sampling seed (meshes) or subsampling seed (clouds over ``num_points``).
      segmentation: ``"auto"`` (the object's parts when it has two or more, else the recommended
        backend, then :data:`ONE_SEGMENT_FALLBACK` if that gives one segment), ``"given"``
        (the object's parts, even one), ``"crease"`` or ``"coacd"`` (mesh backends, whatever
        parts it has). Clouds take their ids under ``"auto"``/``"given"``.
      rotation: ``[3, 3]`` turning the input z-up first (None: it is z-up).

    Raises:
      ValueError: an unknown ``segmentation``, a mesh backend asked for a cloud, an empty, NaN or
        malformed input (naming ``what``); TypeError: an input of another type.
    """
    if segmentation not in SEGMENTATIONS:
        raise ValueError(f"segmentation must be one of {SEGMENTATIONS}, got {segmentation!r}")
    item = _as_parted(obj, what)
    if isinstance(item, tuple):
        if segmentation in ("crease", "coacd"):
            raise ValueError(
                f"{what}: a (points, part_ids) cloud has no mesh for segmentation="
                f"{segmentation!r}; use 'auto' or 'given'"
            )
        points, ids, scale, shift = _cloud_points(*item, settings, seed, rotation)
        normals = None
    else:
        if rotation is not None:
            item = objects_lib.rotated(item, rotation)
        points, normals, ids, scale, shift = _sampled_mesh_points(
            item, settings, seed, segmentation, what
        )
    ids = parts_lib.fit_part_budget(points, ids, max_parts=settings.max_parts, merge_excess=True)
    ids = merge_small_segments(points, ids, settings.min_segment_points)
    if normals is None:
        normals = estimate_normals(points, ids, settings.normal_neighbours)
    back = points.astype(np.float64) * scale + shift
    if rotation is not None:
        back = back @ rotation  # R^T p: the input's frame
    return PreparedInput(points, normals, ids.astype(np.int32), back.astype(np.float32))


# ---------------------------------------------------------------------------------------------
# One object's preparation as a task (for a pool)
# ---------------------------------------------------------------------------------------------


class GraphTask(NamedTuple):
    """One object's way to its part graph (:func:`prepared_graph`), the arguments of
    :func:`prepare_input`: ``obj``, ``settings``, ``seed``, ``segmentation``, ``rotation``
    (``[3, 3]`` or None), ``what``.

    Pickled (a process pool's ``map``), a PartedObject whose parts are its segments (``"given"``,
    or ``"auto"`` with two or more parts) travels as its vertex and face arrays
    (:func:`_mesh_arrays`): that path reads nothing else of its meshes, and a trimesh object
    pickles with its caches (measured: 0.56 MB and 4.8 ms per benchmark object, against the
    3 ms the whole preparation of such an object takes in another process otherwise)."""

    obj: object
    settings: FeatureSettings
    seed: int
    segmentation: str = "auto"
    rotation: np.ndarray | None = None
    what: str = "object"

    def __reduce__(self):
        return (_rebuilt_task, (_mesh_arrays(self.obj, self.segmentation), *self[1:]))


def _mesh_arrays(obj, segmentation: str):
    """``obj``, or ``(PartedObject fields, [(vertices [V, 3], faces [F, 3]), ...])`` when only the
    arrays of its meshes are read (see :class:`GraphTask`)."""
    if not isinstance(obj, objects_lib.PartedObject):
        return obj
    if not (segmentation == "given" or (segmentation == "auto" and obj.num_parts >= 2)):
        return obj
    arrays = [(np.asarray(m.vertices), np.asarray(m.faces)) for m in obj.meshes]
    return (obj.label, obj.part_names, obj.name), arrays


def _rebuilt_task(obj, *rest) -> GraphTask:
    if isinstance(obj, tuple) and len(obj) == 2 and isinstance(obj[1], list):
        (label, part_names, name), arrays = obj
        meshes = tuple(trimesh.Trimesh(v, f, process=False) for v, f in arrays)
        obj = objects_lib.PartedObject(label, part_names, meshes, name)
    return GraphTask(obj, *rest)


class PreparedGraph(NamedTuple):
    """What the classifier needs of one prepared object: ``segment_ids: [N] int32`` and
    ``input_points: [N, 3] float32`` (:class:`PreparedInput`), ``nodes: [K, 314] float32`` and
    ``adjacency: [K, K] bool`` (:func:`object_graph`)."""

    segment_ids: np.ndarray
    input_points: np.ndarray
    nodes: np.ndarray
    adjacency: np.ndarray


def prepared_graph(task: GraphTask) -> PreparedGraph:
    """:func:`prepare_input` then :func:`object_graph` of one :class:`GraphTask` (a module-level
    function: a process pool can run it)."""
    prep = prepare_input(
        task.obj,
        task.settings,
        task.seed,
        segmentation=task.segmentation,
        rotation=task.rotation,
        what=task.what,
    )
    nodes, adjacency = object_graph(prep, task.settings)
    return PreparedGraph(prep.segment_ids, prep.input_points, nodes, adjacency)


def moved_object(obj, yaw: float, scale: float, offset):
    """``obj`` (a PartedObject, a mesh or a ``(points, part_ids)`` cloud) turned by ``yaw`` about
    z, scaled by ``scale`` about the origin and shifted by ``offset: [3]``: the "any frame" of
    the evaluations and of the training augmentation."""
    c, s = np.cos(yaw), np.sin(yaw)
    transform = np.eye(4)
    transform[:3, :3] = scale * np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    transform[:3, 3] = np.asarray(offset, np.float64)
    if isinstance(obj, objects_lib.PartedObject):
        meshes = tuple(m.copy().apply_transform(transform) for m in obj.meshes)
        return dataclasses.replace(obj, meshes=meshes)
    if isinstance(obj, trimesh.Trimesh):
        return obj.copy().apply_transform(transform)
    points, ids = obj
    moved = np.asarray(points, np.float64) @ transform[:3, :3].T + transform[:3, 3]
    return moved.astype(np.float32), ids
