"""Mesh and point operations shared by the segmentation backends: the union of an object's parts,
convex hulls, the face of the union a point lies on (and its distance to the surface), and
nearest-neighbour pairs of points."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError


def _as_meshes(obj_or_mesh: Any) -> list[trimesh.Trimesh]:
    """The part meshes of a PartedObject-like object, a list of meshes, or a single mesh."""
    if isinstance(obj_or_mesh, trimesh.Trimesh):
        return [obj_or_mesh]
    meshes = getattr(obj_or_mesh, "meshes", obj_or_mesh)
    if isinstance(meshes, trimesh.Trimesh):
        return [meshes]
    if not isinstance(meshes, Sequence) or not all(isinstance(m, trimesh.Trimesh) for m in meshes):
        raise ValueError(
            "segment: expected a PartedObject, a trimesh.Trimesh or a list of them, got "
            f"{type(obj_or_mesh).__name__}"
        )
    return list(meshes)


def union_mesh(obj_or_mesh: Any) -> trimesh.Trimesh:
    """One watertight mesh of all parts: the boolean union with the manifold engine.

    Raises ValueError for an empty mesh, non-finite vertices, or parts that are not volumes
    (open, inconsistently wound or of no volume: the boolean union needs closed solids), naming
    the parts. A single watertight mesh is returned as is.
    """
    meshes = _as_meshes(obj_or_mesh)
    where = getattr(obj_or_mesh, "name", "") or "object"
    names = getattr(obj_or_mesh, "part_names", None) or ()
    if not meshes:
        raise ValueError(f"segment: {where}: no meshes")
    for i, m in enumerate(meshes):
        part = f"{i} ({names[i]!r})" if i < len(names) else str(i)
        if len(m.faces) == 0:
            raise ValueError(f"segment: {where}: part mesh {part} is empty (no faces)")
        if not np.all(np.isfinite(m.vertices)):
            raise ValueError(f"segment: {where}: part mesh {part} has non-finite vertices")
    if len(meshes) == 1 and meshes[0].is_watertight:
        return meshes[0]
    open_parts = [i for i, m in enumerate(meshes) if not m.is_volume]
    if open_parts:  # trimesh's own check, with the parts named
        which = ", ".join(f"{i} ({names[i]!r})" if i < len(names) else str(i) for i in open_parts)
        raise ValueError(
            f"segment: {where}: part mesh(es) {which} of {len(meshes)} not a volume (not "
            "watertight, inconsistently wound or of no volume); the union needs closed "
            "meshes for the boolean union (segment() falls back to segmentation_surface)"
        )
    merged = trimesh.boolean.union(meshes, engine="manifold")
    if len(merged.faces) == 0:
        raise ValueError("segment: the boolean union of the parts is empty")
    return merged


def convex_hull(vertices: np.ndarray) -> ConvexHull | None:
    """scipy's convex hull of ``vertices: [V, 3]``; a flat or degenerate set is joggled
    (``QJ``); ``None`` when even that fails."""
    try:
        return ConvexHull(vertices)
    except (QhullError, ValueError):
        try:  # flat or degenerate piece: joggle the input
            return ConvexHull(vertices, qhull_options="QJ")
        except (QhullError, ValueError):
            return None


def hull_volume(points: np.ndarray) -> float:
    """Volume of the convex hull of ``points: [V, 3]`` (0.0 for a flat or tiny set)."""
    if len(points) < 4:
        return 0.0
    hull = convex_hull(np.asarray(points, np.float64))
    return 0.0 if hull is None else float(hull.volume)


def nearest_faces(
    mesh: trimesh.Trimesh,
    points: np.ndarray,
    *,
    samples: int = 20000,
    candidates: int = 4,
    hidden_candidates: int = 128,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """The face of ``mesh`` each of ``points: [N, 3]`` lies on, and its distance to the surface.

    Candidate faces are those under a point's nearest of ``samples`` dense surface samples; the
    exact point-triangle distance picks the nearest. A point off the surface (farther than
    ``1e-5`` of the mesh size: sampled on a part's face hidden inside another part, like the
    piece of a leg inside the seat) goes instead to the candidate face (of
    ``hidden_candidates``) whose plane passes closest to it, ties broken by distance: a hidden
    piece of a leg's side continues the plane of the leg's visible side, the hidden patch of
    the seat's underside continues the underside. Returns ``distance: [N] float64`` and
    ``face: [N] int64``.

    Limitation: a hidden point deep inside another part, farther from the visible continuation
    of its own plane than the radius its ``hidden_candidates`` nearest samples cover, may have
    no face of its own part among the candidates and then goes to the part it is inside;
    which of those points do depends on the dense samples (so on the union's triangulation).
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    dense, dense_face = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    tree = cKDTree(dense)

    def candidate_distances(p: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        k = min(k, samples)
        _, nearest = tree.query(p, k=k)
        cand = dense_face[nearest.reshape(len(p), k)]
        rep = np.repeat(p, k, axis=0)
        closest = trimesh.triangles.closest_point(mesh.triangles[cand.reshape(-1)], rep)
        return cand, np.linalg.norm(closest - rep, axis=1).reshape(len(p), k)

    cand, dist = candidate_distances(pts, candidates)
    rows = np.arange(len(pts))
    pick = np.argmin(dist, axis=1)
    face, distance = cand[rows, pick], dist[rows, pick]
    hidden = np.flatnonzero(distance > 1e-5 * float(np.linalg.norm(mesh.extents)))
    if hidden.size and hidden_candidates > 0:
        hp = pts[hidden]
        cand, dist = candidate_distances(hp, hidden_candidates)
        normals = mesh.face_normals[cand]  # [H, k, 3]
        corner = mesh.triangles[cand, 0]  # [H, k, 3]
        plane = np.abs(np.sum((hp[:, None, :] - corner) * normals, axis=-1))
        score = plane + 1e-3 * dist
        face[hidden] = cand[np.arange(len(hidden)), np.argmin(score, axis=1)]
    return distance, face


def surface_distance_and_normals(
    mesh: trimesh.Trimesh,
    points: np.ndarray,
    *,
    samples: int = 20000,
    candidates: int = 4,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of ``points: [N, 3]`` to the surface of ``mesh`` and the normal there.

    :func:`nearest_faces` without the hidden-point rule: the nearest of a point's candidate
    faces. Returns ``distance: [N]`` and the outward normal of the nearest face ``[N, 3]``. A
    point sampled on a part's hidden face (a leg's top inside the seat, the part of a handle
    inside a mug's wall) is off the union's surface: its distance is > 0.
    """
    distance, face = nearest_faces(
        mesh, points, samples=samples, candidates=candidates, hidden_candidates=0, seed=seed
    )
    return distance, np.asarray(mesh.face_normals[face], np.float64)


def neighbour_pairs(points: np.ndarray, k: int, max_dist: float) -> np.ndarray:
    """Pairs ``[M, 2]`` (i < j) of each point with its ``k`` nearest neighbours within range."""
    from scipy.spatial import cKDTree

    k = min(k + 1, len(points))
    dist, nbr = cKDTree(points).query(points, k=k)
    i = np.repeat(np.arange(len(points)), k - 1)
    j = nbr[:, 1:].reshape(-1)
    ok = dist[:, 1:].reshape(-1) <= max_dist
    pairs = np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1)[ok]
    return np.unique(pairs, axis=0)
