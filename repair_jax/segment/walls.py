"""Crease walls of the CoACD backend: the flat walls where one part meets another at a concave
fold, and the cut of point segments along them."""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from repair_jax.segment.labels import relabel_contiguous


@dataclasses.dataclass(frozen=True)
class CreasePlanes:
    """Walls where one part meets another (from :func:`crease_planes`).

    Attributes:
      planes: ``[C, 4]`` rows ``(n, b)`` with ``|n| = 1``; ``n . x + b > 0`` in front of the wall
        (outside the solid the wall belongs to).
      basis: ``[C, 2, 3]`` two unit vectors spanning each plane.
      lo, hi: ``[C, 2]`` the wall's bounding rectangle in that basis; a plane acts only on points
        whose projection falls inside it (grown by a margin), not on the whole space.
    """

    planes: np.ndarray
    basis: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @property
    def count(self) -> int:
        return int(self.planes.shape[0])

    def sides(self, points: np.ndarray, *, eps: float, margin: float) -> np.ndarray:
        """Side of every plane for ``points: [N, 3]``: ``[N, C] int8``.

        ``+1`` in front (farther than ``eps``), ``-1`` on or behind the wall, ``0`` where the
        point's projection lies outside the wall's rectangle grown by ``margin``.
        """
        pts = np.asarray(points, np.float64)
        dist = pts @ self.planes[:, :3].T + self.planes[:, 3]  # [N, C]
        uv = np.einsum("nd,ckd->nck", pts, self.basis)  # [N, C, 2]
        inside = np.all((uv >= self.lo - margin) & (uv <= self.hi + margin), axis=2)
        side = np.where(dist > eps, 1, -1).astype(np.int8)
        return np.where(inside, side, 0).astype(np.int8)


def _plane_basis(n: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(n, u)])


def crease_planes(
    mesh: trimesh.Trimesh, *, min_angle_deg: float = 30.0, min_area_fraction: float = 0.02
) -> CreasePlanes:
    """Walls along which one part meets another, from the concave edges of ``mesh``.

    At every concave edge sharper than ``min_angle_deg`` (a leg meeting the underside of a seat,
    a back standing on it) the larger of the two flat regions (coplanar facets) beside it is the
    wall: the member that ends there is cut by the wall it meets. Walls smaller than
    ``min_area_fraction`` of the mesh area (the strips of a faceted cylinder) are ignored.
    Coplanar walls are merged into one plane whose rectangle covers them all.
    """
    empty = CreasePlanes(np.zeros((0, 4)), np.zeros((0, 2, 3)), np.zeros((0, 2)), np.zeros((0, 2)))
    adj = mesh.face_adjacency
    if len(adj) == 0:
        return empty
    concave = ~mesh.face_adjacency_convex & (mesh.face_adjacency_angles > np.radians(min_angle_deg))
    if not concave.any():
        return empty
    n_facets = len(mesh.facets)
    facet_of = np.arange(len(mesh.faces)) + n_facets  # faces in no facet: their own region
    for i, f in enumerate(mesh.facets):
        facet_of[f] = i
    area = np.concatenate([np.asarray(mesh.facets_area), mesh.area_faces])
    normal = np.concatenate([np.asarray(mesh.facets_normal).reshape(-1, 3), mesh.face_normals])
    f1, f2 = facet_of[adj[concave, 0]], facet_of[adj[concave, 1]]
    wall = np.unique(np.where(area[f1] >= area[f2], f1, f2))
    wall = wall[area[wall] >= min_area_fraction * mesh.area]
    if wall.size == 0:
        return empty
    groups: dict[tuple, list[int]] = {}
    for w in wall:
        faces = mesh.facets[w] if w < n_facets else np.array([w - n_facets])
        n = normal[w]
        b = -float(np.dot(n, mesh.triangles[faces[0], 0]))
        groups.setdefault(tuple(np.round(np.append(n, b), 3)), []).extend(faces.tolist())
    planes, bases, los, his = [], [], [], []
    for faces in groups.values():
        faces = np.asarray(faces)
        n = mesh.face_normals[faces[0]]
        corners = mesh.triangles[faces].reshape(-1, 3)
        basis = _plane_basis(n)
        uv = corners @ basis.T
        planes.append(np.append(n, -np.mean(corners @ n)))
        bases.append(basis)
        los.append(uv.min(axis=0))
        his.append(uv.max(axis=0))
    return CreasePlanes(np.array(planes), np.array(bases), np.array(los), np.array(his))


def split_by_planes(ids: np.ndarray, sides: np.ndarray, *, min_points: int) -> np.ndarray:
    """Cut every segment that a crease wall crosses into the two sides of the wall.

    ``ids: [N]``, ``sides: [N, C] int8`` from :meth:`CreasePlanes.sides`. A segment is cut only
    when at least ``min_points`` of its points lie on each side (points outside the wall's
    rectangle stay). Returns contiguous ``[N] int32``.
    """
    ids = relabel_contiguous(ids)
    for c in range(sides.shape[1]):
        front, back = sides[:, c] > 0, sides[:, c] < 0
        next_id = int(ids.max()) + 1
        for seg in range(next_id):
            in_seg = ids == seg
            if np.sum(front & in_seg) >= min_points and np.sum(back & in_seg) >= min_points:
                ids = np.where(in_seg & front, next_id, ids)
                next_id += 1
    return relabel_contiguous(ids)
