"""Part segmentation of a sampled object: ground truth, CoACD or concave creases, one function.

``segment(obj, points, method=...)`` returns one part id per point, ``[N] int32`` with ids
``0..K-1`` (contiguous, every id used), whatever the backend:

* ``"gt"``: the ground-truth ids that came with the sampled points (relabelled contiguous).
* ``"coacd"``: approximate convex decomposition. The parts are first fused into one watertight
  mesh with a boolean union (manifold engine), CoACD cuts it into convex hulls with light search
  settings (:class:`CoacdConfig`, per class: :func:`config_for`), every point goes to the hull
  whose boundary is nearest, hulls holding few points are merged into their neighbours.
  CoACD's convex pieces need not end where parts meet, so the pieces are then cut along crease
  walls (where one part's flat wall meets another part at a concave fold) and touching pieces
  that meet without a concave crease, or whose union is nearly convex, are merged again (see
  :func:`segment_coacd`).
* ``"crease"``: the union's surface cut at its concave creases (where parts of a CAD-like union
  of primitives meet), small regions, pocket floors and (chairs) thin sheets merged, every point
  to the region of the face it lies on (:class:`CreaseConfig`, per class:
  :func:`crease_config_for`; see :func:`segment_crease`). Measured better than ``"coacd"`` on
  every procedural class and about 50x faster (``docs/segmentation``).
* ``"auto"``: the backend :func:`recommended_method` names for the object's class.

No backend needs a volume. When the parts are not all closed, outward volumes (open planes
and tubes, boxes without caps, inside-out or non-manifold parts, vertices split along UV seams)
or their union fails, the surface segmented is the parts' cleaned connected pieces side by side
(:func:`segmentation_surface`): welded by position, consistently wound, facing outward. Separate
pieces are separate segments; ``"crease"`` cuts each at its creases, ``"coacd"`` decomposes each
closed piece and cuts the open ones at their creases. For mugs the crease backend also splits a
body of revolution from the handles sticking out of its radial profile
(:func:`split_revolved_handles`): one-mesh mugs whose handles join without a crease. Errors that
remain (non-finite vertices, no faces at all) name the object and the part.

Also :func:`adjusted_rand_index`, the agreement measure used to score a segmentation against
the ground truth (numpy, no scikit-learn).

Layout: this module is the dispatch (:func:`segment`, :data:`METHODS`,
:func:`recommended_method`, :data:`ALGORITHM_VERSION`) and re-exports the public names of
``labels`` (relabelling, ARI), ``mesh`` (union, hulls, nearest faces, neighbour pairs),
``surface`` (the surface segmented, the fallback), ``revolution`` (handles of one-mesh mugs),
``coacd`` (the CoACD backend) with ``walls`` (crease walls) and ``merges`` (segment merges), and
``crease`` (the crease backend). Scoring against the ground truth over procedural objects is
experiment code: ``experiments.segmentation``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh

from repair_jax.objects import PartedObject, rotated, rotated_mesh, up_axis_matrix
from repair_jax.segment.coacd import (
    CLASS_CONFIGS,
    CoacdConfig,
    assign_points,
    coacd_hulls,
    config_for,
    hull_planes,
    segment_coacd,
    segment_coacd_mesh,
    signed_distances,
)
from repair_jax.segment.crease import (
    CREASE_CLASS_CONFIGS,
    CreaseConfig,
    crease_components,
    crease_config_for,
    crease_face_segments,
    crease_surface_segments,
    merge_pocket_floors,
    merge_sheet_components,
    merge_small_components,
    segment_crease,
)
from repair_jax.segment.labels import adjusted_rand_index, relabel_contiguous
from repair_jax.segment.merges import (
    concave_pairs,
    merge_convex_neighbours,
    merge_small_segments,
    merge_smooth_neighbours,
    split_concave_components,
)
from repair_jax.segment.mesh import (
    _as_meshes,
    convex_hull,
    hull_volume,
    nearest_faces,
    neighbour_pairs,
    surface_distance_and_normals,
    union_mesh,
)
from repair_jax.segment.revolution import (
    radial_profile,
    revolved_protrusions,
    split_revolved_handles,
)
from repair_jax.segment.surface import (
    SegmentationSurface,
    checked_parts,
    clean_pieces,
    face_pieces,
    merge_glued,
    outward_score,
    segmentation_surface,
)
from repair_jax.segment.walls import CreasePlanes, crease_planes, split_by_planes

__all__ = [
    "ALGORITHM_VERSION",
    "CLASS_CONFIGS",
    "CREASE_CLASS_CONFIGS",
    "CoacdConfig",
    "CreaseConfig",
    "CreasePlanes",
    "METHODS",
    "RECOMMENDED_METHODS",
    "SegmentationSurface",
    "adjusted_rand_index",
    "assign_points",
    "checked_parts",
    "clean_pieces",
    "coacd_hulls",
    "concave_pairs",
    "config_for",
    "convex_hull",
    "crease_components",
    "crease_config_for",
    "crease_face_segments",
    "crease_planes",
    "crease_surface_segments",
    "face_pieces",
    "hull_planes",
    "hull_volume",
    "merge_convex_neighbours",
    "merge_glued",
    "merge_pocket_floors",
    "merge_sheet_components",
    "merge_small_components",
    "merge_small_segments",
    "merge_smooth_neighbours",
    "nearest_faces",
    "neighbour_pairs",
    "outward_score",
    "radial_profile",
    "recommended_method",
    "relabel_contiguous",
    "revolved_protrusions",
    "segment",
    "segment_coacd",
    "segment_coacd_mesh",
    "segment_crease",
    "segment_parts",
    "segmentation_surface",
    "signed_distances",
    "split_by_planes",
    "split_concave_components",
    "split_revolved_handles",
    "surface_distance_and_normals",
    "union_mesh",
]

#: Version of the automatic segmentations (CoACD post-processing, crease rules). Cached datasets
#: and test sets carry it in their keys: bump it whenever the same settings would give other
#: segments, so a stale cache is rebuilt instead of silently reused.
ALGORITHM_VERSION = 3

#: The valid ``method`` names of :func:`segment`.
METHODS: tuple[str, ...] = ("gt", "coacd", "crease", "auto")

#: The backend recommended per class (measured in ``docs/segmentation``); ``method="auto"``.
RECOMMENDED_METHODS: dict[str, str] = {"chair": "crease", "table": "crease", "mug": "crease"}

_CONFIG_TYPES = {"coacd": CoacdConfig, "crease": CreaseConfig}


def recommended_method(label: str | None) -> str:
    """The segmentation backend recommended for class ``label`` (``"crease"`` when unknown)."""
    return RECOMMENDED_METHODS.get(label, "crease") if label is not None else "crease"


def segment(
    obj_or_mesh: Any,
    points: np.ndarray,
    *,
    method: str = "gt",
    gt_part_ids: np.ndarray | None = None,
    config: CoacdConfig | CreaseConfig | None = None,
    up_axis: str = "z",
) -> np.ndarray:
    """Part ids for the points of an object. The one entry point for every backend.

    Args:
      obj_or_mesh: a ``PartedObject`` (its ``meshes`` are used), a list of part meshes or one
        ``trimesh.Trimesh``. Ignored by ``"gt"``.
      points: ``[N, 3]`` float, points sampled on the object's surface.
      method: one of :data:`METHODS`: ``"gt"`` (needs ``gt_part_ids``), ``"coacd"``,
        ``"crease"`` (concave creases of the union, :func:`segment_crease`) or ``"auto"`` (the
        backend of :func:`recommended_method` for the object's class). Anything else is a
        ValueError that lists the valid names.
      gt_part_ids: ``[N] int``, the ground-truth part of every point (from sampling).
      config: :class:`CoacdConfig` for ``"coacd"``, :class:`CreaseConfig` for ``"crease"``;
        ``None`` uses the per-class settings (``config_for(obj.label)``,
        ``crease_config_for(obj.label)``) for a PartedObject, else the defaults.
      up_axis: the up axis of the meshes and points, ``"x" | "y" | "z"``
        (:func:`repair_jax.objects.up_axis_matrix`). The rules that know which way is up (the
        floor margin of thin sheets, a mug's body of revolution) work z-up: the meshes and points
        are turned z-up first. The ids do not depend on the frame.

    Returns:
      ``[N] int32`` part ids ``0..K-1``, contiguous (every id holds at least one point).
    """
    if method not in METHODS:
        raise ValueError(
            f"segment: unknown method {method!r}; expected one of {', '.join(map(repr, METHODS))}"
        )
    pts = _checked_points(points)
    rotation = up_axis_matrix(up_axis)
    if method == "gt":
        return _gt_ids(gt_part_ids, len(pts))
    if up_axis != "z":
        obj_or_mesh, pts = _turned(obj_or_mesh, rotation), pts @ rotation.T
    if method == "auto":
        method = recommended_method(getattr(obj_or_mesh, "label", None))
    expected = _CONFIG_TYPES[method]
    if config is not None and not isinstance(config, expected):
        raise ValueError(
            f"segment: method={method!r} needs a {expected.__name__}, got {type(config).__name__}"
        )
    if method == "coacd":
        return segment_coacd(obj_or_mesh, pts, config)
    return segment_crease(obj_or_mesh, pts, config)


def segment_parts(
    obj_or_mesh: Any,
    *,
    method: str = "crease",
    config: CreaseConfig | None = None,
    up_axis: str = "z",
    label: str | None = None,
) -> PartedObject:
    """The object as the parts a backend finds: one part mesh per segment.

    For a mesh whose parts are unknown (one piece, as a scan or an export often is): the faces
    of the segmentation surface grouped as :func:`segment_crease` groups them
    (:func:`crease_surface_segments`), every group one part ``segment_0 .. segment_{K-1}``, in
    the input's frame.
    Points sampled on the parts then carry the segment ids :func:`segment` would give them, and
    the repair protocol can damage a segment as it damages a part.

    Args:
      obj_or_mesh: as for :func:`segment`.
      method: ``"crease"``, or ``"auto"`` where :func:`recommended_method` names crease; CoACD
        assigns points, not faces, to its hulls and is refused.
      config: a :class:`CreaseConfig`; ``None``: ``crease_config_for`` of the label.
      up_axis: the up axis of the meshes (as for :func:`segment`); the rules that know up run
        z-up and the parts come back in the input's frame.
      label: the class, when ``obj_or_mesh`` is not a PartedObject (its config and the
        returned object's label).

    Returns:
      a :class:`PartedObject` with ``K >= 1`` parts, whose faces together are the surface's.
    """
    label = getattr(obj_or_mesh, "label", None) if label is None else label
    resolved = recommended_method(label) if method == "auto" else method
    if resolved != "crease":
        raise ValueError(
            f"segment_parts: method {method!r} does not group faces (only 'crease' does, or "
            "'auto' where it names crease)"
        )
    if config is not None and not isinstance(config, CreaseConfig):
        raise ValueError(f"segment_parts: needs a CreaseConfig, got {type(config).__name__}")
    rotation = up_axis_matrix(up_axis)
    turned = _turned(obj_or_mesh, rotation) if up_axis != "z" else obj_or_mesh
    config = crease_config_for(label) if config is None else config
    mesh, comp = crease_surface_segments(turned, config)
    comp = relabel_contiguous(comp)
    meshes = []
    for k in range(int(comp.max()) + 1):
        part = mesh.submesh([np.flatnonzero(comp == k)], append=True)
        meshes.append(rotated_mesh(part, rotation.T) if up_axis != "z" else part)
    names = tuple(f"segment_{k}" for k in range(len(meshes)))
    return PartedObject(label or "object", names, tuple(meshes), getattr(obj_or_mesh, "name", ""))


def _turned(obj_or_mesh: Any, rotation: np.ndarray) -> Any:
    """A PartedObject, a mesh or a list of meshes turned by ``rotation: [3, 3]``."""
    if isinstance(obj_or_mesh, PartedObject):
        return rotated(obj_or_mesh, rotation)
    if isinstance(obj_or_mesh, trimesh.Trimesh):
        return rotated_mesh(obj_or_mesh, rotation)
    return [rotated_mesh(m, rotation) for m in _as_meshes(obj_or_mesh)]


def _checked_points(points: np.ndarray) -> np.ndarray:
    """``points`` as an array, or a ValueError unless it is a non-empty, finite ``[N, 3]``."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"segment: points must have shape [N, 3], got {pts.shape}")
    if pts.shape[0] == 0:
        raise ValueError("segment: no points")
    if not np.all(np.isfinite(pts)):
        raise ValueError("segment: points contain NaN or inf")
    return pts


def _gt_ids(gt_part_ids: np.ndarray | None, num_points: int) -> np.ndarray:
    """The ``"gt"`` backend: ``gt_part_ids: [N]`` checked and relabelled contiguous."""
    if gt_part_ids is None:
        raise ValueError("segment: method='gt' needs gt_part_ids")
    gt = np.asarray(gt_part_ids).reshape(-1)
    if gt.shape[0] != num_points:
        raise ValueError(f"segment: gt_part_ids has {gt.shape[0]} entries for {num_points} points")
    return relabel_contiguous(gt)
