"""The crease backend: the union's surface cut at its concave creases, small regions, pocket
floors and thin sheets merged, every point to the region of its face (:func:`segment_crease`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import trimesh

from repair_jax.segment.labels import relabel_contiguous
from repair_jax.segment.mesh import nearest_faces
from repair_jax.segment.revolution import split_revolved_handles
from repair_jax.segment.surface import face_pieces, merge_glued, segmentation_surface


@dataclasses.dataclass(frozen=True)
class CreaseConfig:
    """Settings of the crease backend (:func:`segment_crease`).

    Attributes:
      crease_angle_deg: an edge of the union mesh is cut when it is concave and its two faces'
        normals differ by more than this (a leg meeting a seat: 90; the facets of a 16-sided
        mug's inner wall: 22.5, which must stay joined).
      min_area_fraction: a surface component with less than this fraction of the mesh area is
        merged into the neighbour it shares the longest boundary with.
      merge_floors: merge pocket floors (flat components that every neighbour stands in front
        of: a mug's inner bottom, a table top's underside inside its aprons) into a component
        in the same plane, else into their longest-boundary neighbour
        (:func:`merge_pocket_floors`).
      sheet_ratio: merge touching components whose union is a thin sheet, no thicker than this
        times the thicker of the two (the posts, rails and slats of a chair back;
        :func:`merge_sheet_components`). ``None``: off.
      ground_margin: components reaching within this fraction of the object's height of its
        lowest point (legs) take no part in the sheet merge, so that legs and the stretchers
        between them do not fuse into frames.
      samples: dense surface samples that index the mesh's faces for point assignment.
      hidden_candidates: candidate faces for a point off the union's surface
        (:func:`nearest_faces`).
      revolved_handles: in every connected piece that is a body of revolution about z, the
        segments inside its radial profile become one body and what sticks out of it the
        handles (:func:`split_revolved_handles`): mugs modelled as one smooth surface.
    """

    crease_angle_deg: float = 40.0
    min_area_fraction: float = 0.005
    merge_floors: bool = True
    sheet_ratio: float | None = None
    ground_margin: float = 0.02
    samples: int = 20000
    hidden_candidates: int = 128
    revolved_handles: bool = False


#: Per-class crease settings (see :func:`crease_config_for`).
CREASE_CLASS_CONFIGS: dict[str, CreaseConfig] = {
    # A chair back is posts, rails and slats meeting at creases, one ground-truth part.
    "chair": CreaseConfig(sheet_ratio=1.6),
    # A mug is a body of revolution and handles, which may join it without a crease.
    "mug": CreaseConfig(revolved_handles=True),
}


def crease_config_for(label: str | None) -> CreaseConfig:
    """The crease settings used for objects of class ``label`` (``None``: the defaults)."""
    return CREASE_CLASS_CONFIGS.get(label, CreaseConfig()) if label is not None else CreaseConfig()


def _edge_lengths(mesh: trimesh.Trimesh) -> np.ndarray:
    ev = mesh.face_adjacency_edges
    return np.linalg.norm(mesh.vertices[ev[:, 0]] - mesh.vertices[ev[:, 1]], axis=1)


def crease_components(mesh: trimesh.Trimesh, *, min_angle_deg: float) -> np.ndarray:
    """Faces of ``mesh`` grouped into the regions left when concave creases are cut.

    An edge is cut when it is concave and sharper than ``min_angle_deg``; the components of the
    face-adjacency graph without the cut edges are the regions. Returns ``[F] int32``, ids
    contiguous.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(mesh.faces)
    adj = mesh.face_adjacency
    if len(adj) == 0:
        return np.arange(n, dtype=np.int32)
    cut = ~mesh.face_adjacency_convex & (mesh.face_adjacency_angles > np.radians(min_angle_deg))
    keep = adj[~cut]
    graph = coo_matrix((np.ones(len(keep)), (keep[:, 0], keep[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    return relabel_contiguous(comp)


def _shared_boundary(mesh: trimesh.Trimesh, comp: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``[K, K]`` total length of the mesh edges joining every two components."""
    k = int(comp.max()) + 1
    adj = mesh.face_adjacency
    a, b = comp[adj[:, 0]], comp[adj[:, 1]]
    cross = a != b
    shared = np.zeros((k, k))
    np.add.at(shared, (a[cross], b[cross]), lengths[cross])
    return shared + shared.T


def merge_small_components(
    mesh: trimesh.Trimesh, comp: np.ndarray, *, min_area: float
) -> np.ndarray:
    """Merge components of ``comp: [F]`` with area below ``min_area`` (smallest first) into the
    neighbour they share the longest boundary with. Returns contiguous ``[F] int32``."""
    comp = relabel_contiguous(comp)
    lengths = _edge_lengths(mesh)
    while True:
        area = np.bincount(comp, weights=mesh.area_faces)
        shared = _shared_boundary(mesh, comp, lengths)
        small = [c for c in np.argsort(area, kind="stable") if area[c] < min_area]
        small = [c for c in small if shared[c].max() > 0]
        if not small:
            return comp
        c = small[0]
        comp = relabel_contiguous(np.where(comp == c, int(np.argmax(shared[c])), comp))


def merge_pocket_floors(mesh: trimesh.Trimesh, comp: np.ndarray) -> np.ndarray:
    """Merge flat components that lie at the bottom of a pocket into the part they belong to.

    ``comp: [F]``. A pocket floor is a flat component (one plane) whose every neighbour stands
    in front of that plane: the inner bottom of a mug (cut from the inner wall by the concave
    fold between them), the underside of a table top inside the ring of its aprons. It merges
    into the component with most area in the same plane facing the same way (the rest of the
    top's underside), or when there is none into its longest-boundary neighbour (the mug's
    wall). A leg's foot or a seat's top is joined to its sides by convex edges and is never a
    separate flat component. Returns contiguous ``[F] int32``.
    """
    comp = relabel_contiguous(comp)
    lengths = _edge_lengths(mesh)
    normals = np.asarray(mesh.face_normals)
    centres = np.asarray(mesh.triangles_center)
    area_f = np.asarray(mesh.area_faces)
    tol = 1e-4 * float(np.linalg.norm(mesh.extents))
    changed = True
    while changed:
        changed = False
        k = int(comp.max()) + 1
        if k < 2:
            return comp
        shared = _shared_boundary(mesh, comp, lengths)
        area = np.bincount(comp, weights=area_f, minlength=k)
        for c in np.argsort(area, kind="stable"):
            faces = comp == c
            nsum = (normals[faces] * area_f[faces, None]).sum(axis=0)
            if np.linalg.norm(nsum) < 0.999 * area[c]:
                continue  # not flat
            n = nsum / np.linalg.norm(nsum)
            p0 = centres[faces][0]
            nbrs = np.flatnonzero(shared[c] > 0)
            if nbrs.size == 0:
                continue
            offset = (centres - p0) @ n  # [F] height above the floor's plane
            in_front = all(
                np.average(offset[comp == j], weights=area_f[comp == j]) > tol for j in nbrs
            )
            if not in_front:
                continue
            coplanar = (np.abs(offset) <= tol) & (normals @ n > 0.999) & ~faces
            same_plane = np.bincount(comp[coplanar], weights=area_f[coplanar], minlength=k)
            if same_plane.max() > 0:
                target = int(np.argmax(same_plane))
            else:
                target = int(nbrs[np.argmax(shared[c, nbrs])])
            comp = relabel_contiguous(np.where(faces, target, comp))
            changed = True
            break
    return comp


def _thickness(vertices: np.ndarray) -> float:
    """Extent of ``vertices: [V, 3]`` along their least principal axis."""
    centred = vertices - vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    proj = centred @ vt[-1]
    return float(proj.max() - proj.min())


def merge_sheet_components(
    mesh: trimesh.Trimesh, comp: np.ndarray, *, ratio: float, ground_margin: float
) -> np.ndarray:
    """Greedily merge touching components whose union is a thin sheet.

    ``comp: [F]``. Two touching components merge when the thickness of their union (extent
    along its least principal axis) is at most ``ratio`` times the larger of their own
    thicknesses: the posts, top rail and slats of a chair back lie in one slab, while a leg and
    the seat it meets, or a back and an armrest, do not. The thinnest union goes first.
    Components reaching within ``ground_margin`` times the object's height of its lowest point
    (legs standing on the ground) never merge. Returns contiguous ``[F] int32``.
    """
    comp = relabel_contiguous(comp)
    lengths = _edge_lengths(mesh)
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices)
    z = verts[:, 2]
    ground = z.min() + ground_margin * (z.max() - z.min())
    cache: dict[tuple[bytes, bytes], float] = {}
    while True:
        k = int(comp.max()) + 1
        if k < 2:
            return comp
        shared = _shared_boundary(mesh, comp, lengths)
        members = [np.unique(faces[comp == c]) for c in range(k)]
        grounded = [bool(z[m].min() <= ground) for m in members]
        thick = [_thickness(verts[m]) for m in members]
        best, best_pair = np.inf, None
        for a, b in zip(*np.nonzero(np.triu(shared) > 0), strict=True):
            if grounded[a] or grounded[b]:
                continue
            key = (members[a].tobytes(), members[b].tobytes())
            if key not in cache:
                joint = _thickness(verts[np.union1d(members[a], members[b])])
                cache[key] = joint / max(thick[a], thick[b], 1e-12)
            if cache[key] < best:
                best, best_pair = cache[key], (a, b)
        if best_pair is None or best > ratio:
            return comp
        comp = relabel_contiguous(np.where(comp == best_pair[1], best_pair[0], comp))


def crease_face_segments(mesh: trimesh.Trimesh, config: CreaseConfig) -> np.ndarray:
    """The crease segmentation of the faces of ``mesh``: ``[F] int32`` contiguous ids.

    Concave creases cut (:func:`crease_components`), small components merged
    (:func:`merge_small_components`), pocket floors merged (:func:`merge_pocket_floors`), thin
    sheets merged (:func:`merge_sheet_components`), small components merged again.
    """
    comp = crease_components(mesh, min_angle_deg=config.crease_angle_deg)
    min_area = config.min_area_fraction * float(mesh.area)
    comp = merge_small_components(mesh, comp, min_area=min_area)
    if config.merge_floors:
        comp = merge_pocket_floors(mesh, comp)
    if config.sheet_ratio is not None:
        comp = merge_sheet_components(
            mesh, comp, ratio=config.sheet_ratio, ground_margin=config.ground_margin
        )
    if config.revolved_handles:
        comp = split_revolved_handles(mesh, comp, face_pieces(mesh))
    return comp


def crease_surface_segments(obj_or_mesh: Any, config: CreaseConfig) -> tuple[Any, np.ndarray]:
    """``(mesh, comp [F])``: the surface :func:`segment_crease` segments
    (:func:`segmentation_surface`) and the crease segment of each of its faces
    (:func:`crease_face_segments`, glued pieces made one; ids not relabelled)."""
    surface = segmentation_surface(obj_or_mesh)
    return surface.mesh, merge_glued(crease_face_segments(surface.mesh, config), surface.glued)


def segment_crease(
    obj_or_mesh: Any, points: np.ndarray, config: CreaseConfig | None = None
) -> np.ndarray:
    """Crease segmentation of ``points: [N, 3]`` sampled on ``obj_or_mesh``. ``[N] int32``.

    Parts of a CAD-like union of primitives meet at concave creases, while a part's own surface
    has convex or smooth edges only. Steps: boolean union of the parts (:func:`union_mesh`);
    faces grouped by cutting concave creases and merging (:func:`crease_face_segments`); every
    point takes the segment of the face it lies on (:func:`nearest_faces`, which also places
    points on hidden faces). ``config=None`` uses ``crease_config_for(obj.label)``.
    """
    config = crease_config_for(getattr(obj_or_mesh, "label", None)) if config is None else config
    mesh, comp = crease_surface_segments(obj_or_mesh, config)
    _, face = nearest_faces(
        mesh, points, samples=config.samples, hidden_candidates=config.hidden_candidates
    )
    return relabel_contiguous(comp[face])
