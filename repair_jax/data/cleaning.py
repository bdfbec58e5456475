"""Cleaning a file's triangles into part meshes, and the ``LoadReport`` that says what was done.

The steps, in order (``repair_jax.data.meshio.load_mesh_parts`` runs them):

1. vertices are welded by position (corners split by normals or UVs become one vertex);
2. degenerate faces are dropped: a repeated vertex, or a height below ``DEGENERATE_HEIGHT`` times
   the mesh's scale (unless that would open the surface at a T-junction);
3. the faces are grouped into parts: file groups, connected pieces (faces joined through shared
   edges of the welded mesh), or both;
4. per part, repeated faces are dropped (one copy kept); a coincident pair of opposite faces (the
   wall two closed pieces share) is dropped when removing it turns non-manifold edges into
   ordinary ones without opening any edge; every closed piece gets a consistent winding and is
   turned outside-out when its signed volume is negative; parts left without faces are dropped.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import trimesh

from repair_jax.objects import DEGENERATE_HEIGHT, signed_volume


@dataclasses.dataclass(frozen=True, eq=False)
class MeshSoup:
    """The triangles of a file before any cleaning.

    Attributes:
      vertices: ``[V, 3] float64`` positions as read.
      faces: ``[F, 3] int64`` indices into ``vertices``.
      face_group: ``[F] int64`` index of each face's group in ``group_names``.
      group_names: ``[G]`` one name per group occurrence (``g``/``o`` line or scene geometry).
      group_aliases: ``[G]`` every name the group's line gave (``()`` for the implicit group of
        OBJ faces before any ``g``/``o`` line, which is not reported when empty).
      notes: what the reader read leniently.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_group: np.ndarray
    group_names: tuple[str, ...]
    group_aliases: tuple[tuple[str, ...], ...]
    notes: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class LoadReport:
    """What loading a file repaired, and what it left as it is.

    Attributes:
      path: the file.
      parts: the part mode (``"groups" | "components" | "group_components"``).
      part_names: the parts of the loaded object, in order.
      vertices_merged: vertices removed by welding equal positions.
      degenerate_faces: faces dropped for a repeated vertex or zero height.
      duplicate_faces: repeated faces dropped (one copy kept).
      internal_faces: coincident opposite faces dropped (walls shared by two closed pieces).
      flipped: ``(part, closed pieces turned outside-out)`` per part with any.
      rewound: parts whose closed pieces had an inconsistent winding, made consistent.
      empty_groups: groups (``g``/``o`` occurrences) without faces, dropped.
      multi_name_groups: group lines that named several groups, as ``"first (also a, b)"``;
        their faces are kept under the first name.
      split_groups: ``(group, pieces)`` for every group split into connected pieces.
      open_parts: ``(part, boundary edges)`` for every part with edges used by one face only.
      nonmanifold_parts: ``(part, edges used by more than two faces)`` for every part with any.
        A part in neither list is watertight.
      notes: what the reader read leniently (ignored normals, n-gons).
    """

    path: str
    parts: str
    part_names: tuple[str, ...]
    vertices_merged: int = 0
    degenerate_faces: int = 0
    duplicate_faces: int = 0
    internal_faces: int = 0
    flipped: tuple[tuple[str, int], ...] = ()
    rewound: tuple[str, ...] = ()
    empty_groups: tuple[str, ...] = ()
    multi_name_groups: tuple[str, ...] = ()
    split_groups: tuple[tuple[str, int], ...] = ()
    open_parts: tuple[tuple[str, int], ...] = ()
    nonmanifold_parts: tuple[tuple[str, int], ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def repaired(self) -> bool:
        """Whether cleaning changed anything."""
        counts = (self.vertices_merged, self.degenerate_faces, self.duplicate_faces)
        return any(counts) or bool(self.internal_faces or self.flipped or self.rewound)

    def __str__(self) -> str:
        lines = [f"{self.path}: {len(self.part_names)} parts ({self.parts})"]
        fixes = [
            f"{self.vertices_merged} vertices merged" if self.vertices_merged else "",
            f"{self.degenerate_faces} degenerate faces dropped" if self.degenerate_faces else "",
            f"{self.duplicate_faces} duplicate faces dropped" if self.duplicate_faces else "",
            f"{self.internal_faces} internal faces dropped" if self.internal_faces else "",
            "inside-out: " + _pairs(self.flipped) if self.flipped else "",
            "winding fixed: " + ", ".join(self.rewound) if self.rewound else "",
        ]
        lines.append("  repaired: " + ("; ".join(f for f in fixes if f) or "nothing"))
        structure = [
            "empty groups dropped: " + ", ".join(self.empty_groups) if self.empty_groups else "",
            "multi-name groups: " + ", ".join(self.multi_name_groups)
            if self.multi_name_groups
            else "",
            "split into pieces: " + _pairs(self.split_groups) if self.split_groups else "",
        ]
        lines += ["  " + s for s in structure if s]
        if self.open_parts:
            lines.append("  open (boundary edges): " + _pairs(self.open_parts))
        if self.nonmanifold_parts:
            lines.append("  non-manifold (edges): " + _pairs(self.nonmanifold_parts))
        if not (self.open_parts or self.nonmanifold_parts):
            lines.append("  every part is watertight")
        lines += ["  note: " + n for n in self.notes]
        return "\n".join(lines)


def _pairs(pairs) -> str:
    return ", ".join(f"{name} {count}" for name, count in pairs)


def weld_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices at the same position (to 1e-10 of the largest extent) made one.

    Args:
      vertices: ``[V, 3] float`` finite positions.
      faces: ``[F, 3] int`` indices into ``vertices``.
    Returns:
      ``(unique [U, 3] float64, faces [F, 3] int64 into unique)``, unique in first-seen order.
    """
    if len(vertices) == 0:
        return np.zeros((0, 3)), faces.astype(np.int64)
    extent, reach = float(np.ptp(vertices, axis=0).max()), float(np.abs(vertices).max())
    quantum = max(extent * 1e-10, reach * 1e-15, 1e-300)  # keys stay well inside int64
    keys = np.round(vertices / quantum).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # keep the file's vertex order
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return vertices[first[order]], rank[inverse.reshape(-1)][faces].astype(np.int64)


def degenerate_to_drop(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Degenerate faces of ``faces [F, 3]`` (into ``vertices [V, 3]``) that can go.

    A face with a repeated vertex always goes. A sliver (three distinct vertices, height at most
    ``DEGENERATE_HEIGHT`` times the largest extent) goes unless it shares an edge with exactly
    one other face: such a sliver closes a T-junction, and dropping it would open the surface.

    Returns:
      ``(drop [F] bool, slivers kept)``.
    """
    if len(faces) == 0:
        return np.zeros(0, dtype=bool), 0
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
    repeated |= faces[:, 0] == faces[:, 2]
    tri = vertices[faces]
    twice_area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    scale = float(np.ptp(vertices[faces.reshape(-1)], axis=0).max())
    sliver = ~repeated & (twice_area <= DEGENERATE_HEIGHT * scale * longest)
    if not sliver.any():
        return repeated, 0
    _, counts, edge_of = _edge_counts(faces[~repeated])
    closing = np.zeros(len(faces), dtype=bool)
    closing[~repeated] = np.any(counts[edge_of.reshape(-1, 3)] == 2, axis=1)
    kept = sliver & closing
    return repeated | (sliver & ~closing), int(kept.sum())


def face_components(faces: np.ndarray) -> list[np.ndarray]:
    """Pieces of ``faces [F, 3]`` joined through shared edges (non-manifold edges included), as
    sorted face-index arrays, ordered by their first face (the file's order)."""
    if len(faces) == 0:
        return []
    _, counts, edge_of = _edge_counts(faces)
    n = len(faces)
    rows = np.repeat(np.arange(n), 3)  # face i -- node n + edge: faces meet through edges
    graph = scipy.sparse.coo_matrix(
        (np.ones(3 * n), (rows, n + edge_of)), shape=(n + len(counts),) * 2
    )
    _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    face_labels = labels[:n]
    _, first, inverse = np.unique(face_labels, return_index=True, return_inverse=True)
    order = np.argsort(np.argsort(first))[inverse.reshape(-1)]  # pieces by first face
    by_piece = np.argsort(order, kind="stable")
    return np.split(by_piece, np.cumsum(np.bincount(order))[:-1])


def _edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edges of ``faces [F, 3]``: (unique [E, 2], face use counts [E], inverse [3F])."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    return unique, counts, inverse.reshape(-1)


def edge_defects(faces: np.ndarray) -> tuple[int, int]:
    """``(boundary, non-manifold)``: edges of ``faces [F, 3]`` used by one face, and by more than
    two (both 0 for a watertight surface)."""
    if len(faces) == 0:
        return 0, 0
    counts = _edge_counts(faces)[1]
    return int(np.sum(counts == 1)), int(np.sum(counts > 2))


def drop_repeated_faces(faces: np.ndarray) -> tuple[np.ndarray, int, int]:
    """``faces [F, 3]`` without repeats: ``(kept faces, duplicates dropped, internal dropped)``.

    Same-orientation copies keep their first copy. Coincident opposite pairs are dropped, a
    connected cluster of them at a time, only where that leaves no edge used once and makes at
    least one edge used by more than two faces an ordinary (two-face) edge: the wall between two
    closed pieces, not a double-sided sheet.
    """
    if len(faces) == 0:
        return faces, 0, 0
    start = np.argmin(faces, axis=1)[:, None]
    rotated = np.take_along_axis(faces, (start + np.arange(3)) % 3, axis=1)
    _, first = np.unique(rotated, axis=0, return_index=True)
    kept = faces[np.sort(first)]
    duplicates = len(faces) - len(kept)
    _, inverse, counts = np.unique(
        np.sort(kept, axis=1), axis=0, return_inverse=True, return_counts=True
    )
    paired = np.flatnonzero(counts[inverse.reshape(-1)] > 1)
    if len(paired) == 0:
        return kept, duplicates, 0
    drop = np.zeros(len(kept), dtype=bool)
    _, use, edge_of = _edge_counts(kept)
    for cluster in face_components(kept[paired]):
        faces_in = paired[cluster]
        removed = np.bincount(edge_of.reshape(-1, 3)[faces_in].reshape(-1), minlength=len(use))
        after = use - removed
        touched = removed > 0
        if np.any(after[touched] == 1) or not np.any((use > 2) & (after == 2)):
            continue
        drop[faces_in] = True
        use = after
    return kept[~drop], duplicates, int(drop.sum())


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    return signed_volume(vertices[faces])


def orient_closed_pieces(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int, bool]:
    """Every closed piece of ``faces [F, 3]`` consistently wound and facing out.

    Returns:
      ``(faces [F, 3], pieces turned outside-out, whether any winding was made consistent)``.
      Open pieces are left as they are (their inside is undefined).
    """
    faces = faces.copy()
    flipped, rewound = 0, False
    for piece in face_components(faces):
        sub = faces[piece]
        _, counts, _ = _edge_counts(sub)
        if np.any(counts != 2):
            continue
        directed = sub[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        if len(np.unique(directed, axis=0)) != len(directed):
            mesh = trimesh.Trimesh(vertices, sub, process=False)
            trimesh.repair.fix_winding(mesh)
            sub, rewound = np.asarray(mesh.faces), True
        if _signed_volume(vertices, sub) < 0:
            sub, flipped = sub[:, ::-1], flipped + 1
        faces[piece] = sub
    return faces, flipped, rewound
