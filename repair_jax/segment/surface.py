"""The surface the automatic segmentations cut: the boolean union of the parts when they are
volumes, else a cleaned concatenation of their connected pieces (:func:`segmentation_surface`).

Real meshes are often no volumes: open planes and tubes, boxes without end caps, inside-out or
non-manifold parts, vertices split along UV seams. Such a mesh still segments: separate
connected pieces are separate segments anyway, so the surface is the pieces side by side, each
welded and consistently oriented, and the backends cut every piece on its own.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import trimesh

from repair_jax.objects import signed_volume
from repair_jax.segment.mesh import _as_meshes, union_mesh


@dataclasses.dataclass(frozen=True)
class SegmentationSurface:
    """The mesh a backend segments, and how it was made.

    Attributes:
      mesh: the surface; every point sampled on the object lies on (or, for the union, inside
        the solid near) one of its faces.
      union: True when ``mesh`` is the boolean union of all parts (every part a volume); False
        for the fallback, where its connected pieces are the cleaned pieces of the parts, side
        by side (no vertex shared between pieces).
      repairs: what the fallback did, short human lines (empty for the union).
      glued: ``[F] int32`` for the fallback: the glue group of every face of ``mesh``. Pieces of
        one part that share an edge (closed wedges glued along non-manifold edges, the way a
        solid body is built from blocks) are one group; every other piece its own. ``None`` for
        the union.
    """

    mesh: trimesh.Trimesh
    union: bool
    repairs: tuple[str, ...] = ()
    glued: np.ndarray | None = None


def merge_glued(comp: np.ndarray, glued: np.ndarray | None) -> np.ndarray:
    """``comp: [F]`` segment ids with every glue group of :attr:`SegmentationSurface.glued`
    made one segment (a body built of glued blocks is one part). ``[F] int64``, not relabelled."""
    comp = np.asarray(comp, np.int64).copy()
    if glued is None:
        return comp
    for group in np.unique(glued):
        faces = np.flatnonzero(glued == group)
        ids = np.unique(comp[faces])
        if len(ids) > 1:
            comp[np.isin(comp, ids)] = ids[0]
    return comp


def _glue_groups(faces: np.ndarray, piece_of: np.ndarray) -> np.ndarray:
    """``[K] int64``: the glue group of each of the ``K`` pieces (``piece_of: [F]`` over
    ``faces: [F, 3]``): pieces that share an edge (only possible across a non-manifold edge,
    since pieces are split there) are joined, transitively (connected components of the graph
    between pieces and the edges they hold)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    k = int(piece_of.max()) + 1 if len(piece_of) else 0
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    edge_id = np.unique(edges, axis=0, return_inverse=True)[1].reshape(-1)
    n = k + int(edge_id.max()) + 1 if len(edge_id) else k
    graph = coo_matrix((np.ones(len(edge_id)), (np.repeat(piece_of, 3), k + edge_id)), (n, n))
    return connected_components(graph, directed=False)[1][:k].astype(np.int64)


def face_pieces(mesh: trimesh.Trimesh) -> np.ndarray:
    """``[F] int32`` the connected piece (over shared edges) of every face of ``mesh``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(mesh.faces)
    adj = mesh.face_adjacency
    graph = coo_matrix((np.ones(len(adj)), (adj[:, 0], adj[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1].astype(np.int32)


def _object_name(obj_or_mesh: Any) -> str:
    return getattr(obj_or_mesh, "name", "") or "object"


def _part_label(obj_or_mesh: Any, index: int) -> str:
    names = getattr(obj_or_mesh, "part_names", None) or ()
    return f"{index} ({names[index]!r})" if index < len(names) else str(index)


def checked_parts(obj_or_mesh: Any) -> list[tuple[int, trimesh.Trimesh]]:
    """The non-empty part meshes with their indices; a ValueError naming the object and the part
    for non-finite vertices, or when no part has a face."""
    meshes = _as_meshes(obj_or_mesh)
    where = _object_name(obj_or_mesh)
    for i, m in enumerate(meshes):
        if not np.all(np.isfinite(np.asarray(m.vertices))):
            raise ValueError(
                f"segment: {where}: part {_part_label(obj_or_mesh, i)} has non-finite vertices"
            )
    parts = [(i, m) for i, m in enumerate(meshes) if len(m.faces) > 0]
    if not parts:
        raise ValueError(f"segment: {where}: no part has a face ({len(meshes)} empty part(s))")
    return parts


def outward_score(mesh: trimesh.Trimesh) -> float:
    """How much the normals of ``mesh`` point away from its centroid: the area-weighted mean of
    ``n . (c - centroid)``. Positive for an outward-facing tube, open box or cup; negative for
    the same surfaces inside out. The signed volume for closed meshes, a proxy for open ones."""
    if mesh.is_watertight:
        return signed_volume(mesh.triangles)
    centre = np.asarray(mesh.triangles_center)
    offset = centre - np.average(centre, axis=0, weights=mesh.area_faces)
    return float(np.sum(mesh.area_faces * np.sum(mesh.face_normals * offset, axis=1)))


def clean_pieces(mesh: trimesh.Trimesh, *, with_glue: bool = False):
    """``mesh`` welded by position (normals and UVs ignored), degenerate and duplicate faces
    dropped, split into connected pieces (a non-manifold edge separates pieces), each
    consistently wound and facing outward (:func:`outward_score`). An open piece whose every
    vertex also belongs to other pieces is an internal wall (two wedges' shared face, inside
    the solid) and is dropped; no holes are filled. ``with_glue=True`` returns
    ``(pieces, glue [K] int64)``, the glue group of each kept piece (:func:`_glue_groups`)."""
    m = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    keep = m.nondegenerate_faces() & _first_of_duplicates(m.faces)
    m.update_faces(keep)
    m.remove_unreferenced_vertices()
    piece_of = face_pieces(m)
    faces = np.asarray(m.faces)
    groups = _glue_groups(faces, piece_of)
    pieces, glue = [], []
    for index in range(int(piece_of.max()) + 1 if len(faces) else 0):
        members = np.flatnonzero(piece_of == index)
        piece = m.submesh([members], append=True, repair=False)
        others = np.unique(faces[piece_of != index])
        if not piece.is_watertight and np.isin(faces[members], others).all():
            continue  # an internal wall
        if piece.area <= 0:
            continue
        trimesh.repair.fix_winding(piece)
        # New meshes, not invert(): cached face normals can outlive an in-place flip.
        piece = trimesh.Trimesh(piece.vertices.copy(), piece.faces.copy(), process=False)
        if outward_score(piece) < 0:
            piece = trimesh.Trimesh(piece.vertices, piece.faces[:, ::-1], process=False)
        pieces.append(piece)
        glue.append(int(groups[index]))
    return (pieces, np.asarray(glue, np.int64)) if with_glue else pieces


def _first_of_duplicates(faces: np.ndarray) -> np.ndarray:
    """``[F] bool``: False for a face that repeats an earlier face's vertex set."""
    key = np.sort(np.asarray(faces), axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    keep = np.zeros(len(faces), bool)
    keep[first] = True
    return keep


def _fallback_surface(obj_or_mesh: Any, parts: list[tuple[int, trimesh.Trimesh]], reason: str):
    """The cleaned pieces of all parts side by side (:func:`clean_pieces`), no union."""
    pieces, glue, repairs = [], [], [f"no boolean union ({reason})"]
    for i, mesh in parts:
        cleaned, groups = clean_pieces(mesh, with_glue=True)
        # Glue groups are per part: numbered on from the previous parts' groups.
        local = np.unique(groups, return_inverse=True)[1].reshape(-1)
        glue.extend((local + (max(glue) + 1 if glue else 0)).tolist())
        n_open = sum(not p.is_watertight for p in cleaned)
        if n_open:
            repairs.append(
                f"part {_part_label(obj_or_mesh, i)}: {n_open} of {len(cleaned)} piece(s) open"
            )
        pieces.extend(cleaned)
    if not pieces:
        raise ValueError(
            f"segment: {_object_name(obj_or_mesh)}: no faces left after cleaning (all degenerate)"
        )
    face_glue = np.repeat(np.asarray(glue, np.int64), [len(p.faces) for p in pieces])
    if len(np.unique(glue)) < len(glue):
        repairs.append(f"{len(glue) - len(np.unique(glue))} piece(s) glued to another (one body)")
    return SegmentationSurface(_side_by_side(pieces), False, tuple(repairs), face_glue)


def _side_by_side(pieces: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """One mesh of ``pieces`` that shares no vertex between them (no welding across pieces)."""
    offsets = np.cumsum([0] + [len(p.vertices) for p in pieces[:-1]])
    vertices = np.concatenate([p.vertices for p in pieces])
    faces = np.concatenate([p.faces + o for p, o in zip(pieces, offsets, strict=True)])
    return trimesh.Trimesh(vertices, faces, process=False)


def _is_manifold(mesh: trimesh.Trimesh) -> bool:
    """Every edge shared by exactly two faces (``F`` faces of a closed 2-manifold have
    ``3F / 2`` adjacent pairs; an edge of 3 or more faces drops out of the adjacency)."""
    return mesh.is_watertight and 2 * len(mesh.face_adjacency) == 3 * len(mesh.faces)


def segmentation_surface(obj_or_mesh: Any) -> SegmentationSurface:
    """The surface to segment: the parts' boolean union (:func:`union_mesh`) when every part is
    a positively oriented, manifold volume and the union works, else the fallback: every part
    welded, cleaned and split into outward-wound pieces (:func:`clean_pieces`), all pieces side
    by side without a union (measured better on real meshes than fusing the closed pieces).
    Never needs a volume; raises ValueError naming the object and the part only for
    non-finite vertices or an object without faces."""
    parts = checked_parts(obj_or_mesh)
    meshes = [m for _, m in parts]
    oriented = all(_is_manifold(m) and m.is_volume for m in meshes)
    if oriented:
        try:
            return SegmentationSurface(union_mesh(meshes), True)
        except Exception as exc:  # noqa: BLE001 - any engine failure goes to the fallback
            return _fallback_surface(obj_or_mesh, parts, f"{type(exc).__name__}: {exc}")
    return _fallback_surface(obj_or_mesh, parts, "not every part is a closed, outward volume")
