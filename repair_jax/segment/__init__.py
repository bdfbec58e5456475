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

Also :func:`adjusted_rand_index`, the agreement measure used to score a segmentation against
the ground truth (numpy, no scikit-learn).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError


def adjusted_rand_index(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index (Hubert & Arabie 1985) of two labelings of the same points.

    ``labels_true, labels_pred: [N] int`` (any integer values). 1.0 for identical partitions up
    to a renaming of the labels, about 0.0 for independent ones (can be negative). When both
    labelings put every point in one cluster (or each point alone), the index is 1.0.
    """
    a = np.asarray(labels_true).reshape(-1)
    b = np.asarray(labels_pred).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"labelings differ in length: {a.shape[0]} vs {b.shape[0]}")
    n = a.shape[0]
    if n < 2:
        return 1.0
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1), dtype=np.int64)
    np.add.at(table, (ai, bi), 1)

    def pairs(x: np.ndarray) -> float:
        x = x.astype(np.float64)
        return float(np.sum(x * (x - 1.0) / 2.0))

    index = pairs(table)
    sum_a = pairs(table.sum(axis=1))
    sum_b = pairs(table.sum(axis=0))
    total = n * (n - 1) / 2.0
    expected = sum_a * sum_b / total
    maximum = (sum_a + sum_b) / 2.0
    if maximum == expected:  # both trivial (one cluster each, or all singletons)
        return 1.0
    return float((index - expected) / (maximum - expected))


def relabel_contiguous(part_ids: np.ndarray) -> np.ndarray:
    """Map the ids in ``part_ids: [N] int`` to ``0..K-1`` in increasing order. ``[N] int32``."""
    _, inverse = np.unique(np.asarray(part_ids).reshape(-1), return_inverse=True)
    return inverse.astype(np.int32)


@dataclasses.dataclass(frozen=True)
class CoacdConfig:
    """Settings of the CoACD backend (decomposition, point assignment, merging).

    The search settings default to light values measured at well under a second per
    procedural object on one core (CoACD's own defaults take 15-42 s per object).

    Attributes:
      threshold: CoACD concavity threshold; larger gives fewer, coarser hulls.
      mcts_iterations, mcts_nodes, mcts_max_depth: CoACD's Monte-Carlo tree search effort.
      resolution: CoACD's sampling resolution for the concavity metric.
      preprocess_mode: ``"off"`` (input is the watertight union), ``"on"`` or ``"auto"``.
      max_convex_hull: upper bound on hulls CoACD returns (-1: no bound).
      seed: CoACD's random seed (fixed so results are reproducible).
      min_part_fraction: a segment holding fewer than this fraction of the points is merged
        into the neighbouring hull its points are closest to.
      split_creases: cut hulls along the planes where one part meets another
        (:func:`crease_planes`); CoACD's convex pieces need not end there (a chair's back leg
        and the back above it form one convex column).
      max_concave_fraction: touching segments are merged while at most this fraction of the
        neighbour pairs joining them straddle a concave crease (:func:`merge_smooth_neighbours`).
        ``None`` turns the merge off.
      split_components: split segments into the pieces left when their concave neighbour pairs
        are cut (:func:`split_concave_components`), before merging.
      nearest_boundary: assign a point to the hull whose boundary is nearest rather than the
        one it is deepest in (see :func:`assign_points`).
      min_convexity: finally merge touching segments whose union is nearly convex
        (:func:`merge_convex_neighbours`); ``None``: off.
      ignore_hidden: leave points that are not on the union's surface (sampled on a part's
        hidden faces) out of the neighbour graph that drives the merges.
      wall_margin: a crease wall acts on points whose projection falls in its rectangle grown by
        this many point spacings (negative: shrunk, so a wall does not cut the part it ends at).
      crease_angle_deg: a fold counts as a crease when the normals differ by more than this.
      neighbours: nearest neighbours per point in the contact graph.
    """

    threshold: float = 0.1
    mcts_iterations: int = 15
    mcts_nodes: int = 8
    mcts_max_depth: int = 2
    resolution: int = 300
    preprocess_mode: str = "off"
    max_convex_hull: int = -1
    seed: int = 0
    min_part_fraction: float = 0.01
    split_creases: bool = True
    max_concave_fraction: float | None = 0.1
    crease_angle_deg: float = 30.0
    split_components: bool = False
    wall_margin: float = -0.5
    nearest_boundary: bool = True
    ignore_hidden: bool = True
    min_convexity: float | None = 0.9
    neighbours: int = 8


#: Per-class settings (see :func:`config_for`); classes not listed use ``CoacdConfig()``.
#: Version of the automatic segmentations (CoACD post-processing, crease rules). Cached datasets
#: and test sets carry it in their keys: bump it whenever the same settings would give other
#: segments, so a stale cache is rebuilt instead of silently reused.
ALGORITHM_VERSION = 2

CLASS_CONFIGS: dict[str, CoacdConfig] = {
    # A mug's body is one hollow part that CoACD cuts into many hulls and whose curved walls
    # have no flat crease walls: no plane split, and pieces merge up to a larger crease fraction
    # (the inside of the bottom meets the wall at a concave fold, the outside at a convex one);
    # no convex-union merge (the hull of the handle's points overlaps the body's).
    "mug": CoacdConfig(split_creases=False, max_concave_fraction=0.3, min_convexity=None),
    # Furniture: finer hulls (threshold 0.05) give the crease split and the merges more room.
    "chair": CoacdConfig(threshold=0.05, min_convexity=0.8),
    "table": CoacdConfig(threshold=0.05, min_convexity=0.8),
}


def config_for(label: str | None) -> CoacdConfig:
    """The CoACD settings used for objects of class ``label`` (``None``: the defaults)."""
    return CLASS_CONFIGS.get(label, CoacdConfig()) if label is not None else CoacdConfig()


# ------------------------------------------------------------------------------------------
# Mesh preparation and decomposition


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

    Raises ValueError for an empty mesh or non-finite vertices. A single watertight mesh is
    returned as is.
    """
    meshes = _as_meshes(obj_or_mesh)
    if not meshes:
        raise ValueError("segment: the object has no meshes")
    for i, m in enumerate(meshes):
        if len(m.faces) == 0:
            raise ValueError(f"segment: part mesh {i} is empty (no faces)")
        if not np.all(np.isfinite(m.vertices)):
            raise ValueError(f"segment: part mesh {i} has non-finite vertices")
    if len(meshes) == 1 and meshes[0].is_watertight:
        return meshes[0]
    merged = trimesh.boolean.union(meshes, engine="manifold")
    if len(merged.faces) == 0:
        raise ValueError("segment: the boolean union of the parts is empty")
    return merged


def coacd_hulls(mesh: trimesh.Trimesh, config: CoacdConfig) -> list[np.ndarray]:
    """Convex pieces of a watertight ``mesh`` from CoACD: a list of hull vertices ``[V_k, 3]``."""
    import coacd

    coacd.set_log_level("error")
    cmesh = coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
    parts = coacd.run_coacd(
        cmesh,
        threshold=config.threshold,
        max_convex_hull=config.max_convex_hull,
        preprocess_mode=config.preprocess_mode,
        resolution=config.resolution,
        mcts_nodes=config.mcts_nodes,
        mcts_iterations=config.mcts_iterations,
        mcts_max_depth=config.mcts_max_depth,
        seed=config.seed,
    )
    hulls = [np.asarray(v, np.float64) for v, _ in parts]
    return [h for h in hulls if len(h) >= 4]


# ------------------------------------------------------------------------------------------
# Convex hull geometry


def _hull(vertices: np.ndarray) -> ConvexHull | None:
    try:
        return ConvexHull(vertices)
    except (QhullError, ValueError):
        try:  # flat or degenerate piece: joggle the input
            return ConvexHull(vertices, qhull_options="QJ")
        except (QhullError, ValueError):
            return None


def hull_planes(vertices: np.ndarray) -> np.ndarray:
    """Face planes of the convex hull of ``vertices: [V, 3]``: ``[F, 4]`` rows ``(n, b)``.

    A point ``x`` is inside when ``n . x + b <= 0`` for every row (``n`` has unit length), so
    ``max_f (n_f . x + b_f)`` is the signed distance inside the hull and a lower bound on the
    distance outside it. An empty ``[0, 4]`` array for a degenerate piece.
    """
    hull = _hull(np.asarray(vertices, np.float64))
    if hull is None:
        return np.zeros((0, 4))
    return np.asarray(hull.equations)


def signed_distances(points: np.ndarray, planes: list[np.ndarray]) -> np.ndarray:
    """Half-space signed distance of ``points: [N, 3]`` to each hull. ``[N, H]`` float64.

    ``planes[h]: [F_h, 4]`` from :func:`hull_planes`; a degenerate hull gets ``+inf``.
    """
    pts = np.asarray(points, np.float64)
    out = np.full((pts.shape[0], len(planes)), np.inf)
    for h, eq in enumerate(planes):
        if len(eq):
            out[:, h] = np.max(pts @ eq[:, :3].T + eq[:, 3], axis=1)
    return out


# ------------------------------------------------------------------------------------------
# Point assignment and merging


def assign_points(
    points: np.ndarray,
    hulls: list[np.ndarray],
    *,
    min_points: int = 1,
    nearest_boundary: bool = False,
) -> np.ndarray:
    """Assign each point to the hull it is in (or nearest to); merge hulls with few points.

    ``points: [N, 3]``, ``hulls[h]: [V_h, 3]`` hull vertices. A hull that ends up with fewer than
    ``min_points`` points is dropped (smallest first) and its points go to their next-nearest
    hull. With ``nearest_boundary`` a point goes to the hull whose boundary is nearest
    (``|signed distance|``): surface points lie on their own hull's boundary, while points on a
    part's hidden faces (a leg's top inside the seat) lie inside the other part's hull but on
    the boundary of their own. Returns ``[N] int32`` hull indices (not yet contiguous).
    """
    planes = [hull_planes(h) for h in hulls]
    dist = signed_distances(points, planes)
    if nearest_boundary:
        dist = np.abs(dist)
    alive = np.array([len(p) > 0 for p in planes])
    if not alive.any():
        return np.zeros(len(points), np.int32)
    while True:
        masked = np.where(alive[None, :], dist, np.inf)
        ids = np.argmin(masked, axis=1)
        counts = np.bincount(ids, minlength=len(hulls))
        small = np.flatnonzero(alive & (counts < min_points))
        if small.size == 0 or alive.sum() == 1:
            return ids.astype(np.int32)
        # Drop the smallest live hull (empty ones all at once) and assign again.
        empty = small[counts[small] == 0]
        drop = empty if empty.size else small[np.argmin(counts[small])][None]
        alive[drop] = False
        if not alive.any():
            alive[np.argmax(counts)] = True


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


def surface_distance_and_normals(
    mesh: trimesh.Trimesh,
    points: np.ndarray,
    *,
    samples: int = 20000,
    candidates: int = 4,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of ``points: [N, 3]`` to the surface of ``mesh`` and the normal there.

    The candidate faces of a point are those under its ``candidates`` nearest of ``samples``
    dense surface samples; the exact point-triangle distance to each is taken (no spatial index
    beyond scipy's k-d tree). Returns ``distance: [N]`` and the outward normal of the nearest
    face ``[N, 3]``. A point sampled on a part's hidden face (a leg's top inside the seat, the
    part of a handle inside a mug's wall) is off the union's surface: its distance is > 0.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    dense, face = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    k = min(candidates, samples)
    _, nearest = cKDTree(dense).query(pts, k=k)
    cand = face[nearest.reshape(len(pts), k)]  # [N, k]
    rep = np.repeat(pts, k, axis=0)
    closest = trimesh.triangles.closest_point(mesh.triangles[cand.reshape(-1)], rep)
    dist = np.linalg.norm(closest - rep, axis=1).reshape(len(pts), k)
    best = cand[np.arange(len(pts)), np.argmin(dist, axis=1)]
    return dist.min(axis=1), np.asarray(mesh.face_normals[best], np.float64)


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


def concave_pairs(
    points: np.ndarray, normals: np.ndarray, pairs: np.ndarray, *, min_angle_deg: float
) -> np.ndarray:
    """Which neighbour pairs straddle a concave crease (LCCP criterion). ``[M] bool``.

    For points ``x_i, x_j`` with normals ``n_i, n_j`` the surface between them is concave when
    ``(n_i - n_j) . (x_i - x_j) < 0``; it counts only when the normals differ by more than
    ``min_angle_deg`` (the inside of a mug's curved wall is concave but smooth).
    """
    i, j = pairs[:, 0], pairs[:, 1]
    d = points[i] - points[j]
    cos = np.sum(normals[i] * normals[j], axis=1)
    bent = cos < np.cos(np.radians(min_angle_deg))
    return bent & (np.sum((normals[i] - normals[j]) * d, axis=1) < 0.0)


def split_concave_components(
    ids: np.ndarray, pairs: np.ndarray, concave: np.ndarray, *, min_points: int
) -> np.ndarray:
    """Split a segment whose points fall apart into pieces once concave creases are cut.

    ``ids: [N]``, ``pairs: [M, 2]`` neighbour pairs, ``concave: [M] bool``. Inside every segment
    the neighbour graph without its concave pairs is split into connected components; every
    component of at least ``min_points`` points becomes a segment (a CoACD hull holding the end
    of a mug's handle and a patch of the wall splits in two). Smaller components stay.
    Returns contiguous ``[N] int32``.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ids = relabel_contiguous(ids)
    n = len(ids)
    keep = ~concave & (ids[pairs[:, 0]] == ids[pairs[:, 1]])
    i, j = pairs[keep, 0], pairs[keep, 1]
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    out = ids.copy()
    next_id = int(ids.max()) + 1
    for seg in range(next_id):
        members = np.flatnonzero(ids == seg)
        labels, counts = np.unique(comp[members], return_counts=True)
        big = labels[counts >= min_points]
        if big.size < 2:
            continue
        # The largest component keeps the id; other large ones get new ids.
        for lab in big[np.argsort(-counts[counts >= min_points])][1:]:
            out[members[comp[members] == lab]] = next_id
            next_id += 1
    return relabel_contiguous(out)


def merge_smooth_neighbours(
    ids: np.ndarray,
    pairs: np.ndarray,
    concave: np.ndarray,
    *,
    max_concave_fraction: float,
    separated: np.ndarray | None = None,
) -> np.ndarray:
    """Greedily merge touching segments that meet without a concave crease.

    ``ids: [N]`` segment per point, ``pairs: [M, 2]`` neighbour pairs, ``concave: [M] bool``.
    Two segments touch when a pair joins them; their crease score is the fraction of the pairs
    joining them that are concave. The pair of segments with the lowest score (most contact
    breaking ties) is merged while its score is ``<= max_concave_fraction``: pieces that CoACD
    cut out of one smooth part (a mug's wall) rejoin, a leg stays apart from the seat.
    ``separated: [N, C] int8`` (optional, :meth:`CreasePlanes.sides`): segments whose points lie
    mostly on opposite sides of some crease wall are never merged.
    Returns contiguous ``[N] int32``.
    """
    ids = relabel_contiguous(ids)
    while True:
        k = int(ids.max()) + 1
        a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
        cross = a != b
        if k < 2 or not cross.any():
            return ids
        lo, hi = np.minimum(a, b)[cross], np.maximum(a, b)[cross]
        key = lo * k + hi
        total = np.bincount(key, minlength=k * k)
        bad = np.bincount(key, weights=concave[cross].astype(np.float64), minlength=k * k)
        touching = np.flatnonzero(total)
        score = bad[touching] / total[touching]
        if separated is not None and separated.shape[1]:
            cols = [
                np.bincount(ids, weights=s.astype(np.float64), minlength=k) for s in separated.T
            ]
            side = np.sign(np.stack(cols, axis=1))  # [K, C] majority side, 0 if none
            lo_t, hi_t = np.divmod(touching, k)
            apart = np.any(side[lo_t] * side[hi_t] < 0, axis=1)
            score = np.where(apart, np.inf, score)
        order = np.lexsort((-total[touching], score))
        best = touching[order[0]]
        if not score[order[0]] <= max_concave_fraction:
            return ids
        keep, drop = divmod(int(best), k)
        ids = relabel_contiguous(np.where(ids == drop, keep, ids))


def merge_small_segments(ids: np.ndarray, pairs: np.ndarray, min_points: int) -> np.ndarray:
    """Merge every segment with fewer than ``min_points`` points into the neighbour it touches most.

    ``ids: [N]``, ``pairs: [M, 2]`` neighbour pairs. A small segment touching nothing is left.
    Returns contiguous ``[N] int32``.
    """
    ids = relabel_contiguous(ids)
    while True:
        counts = np.bincount(ids)
        order = np.argsort(counts, kind="stable")
        for seg in order:
            if counts[seg] >= min_points:
                return ids
            a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
            other = np.concatenate([b[(a == seg) & (b != seg)], a[(b == seg) & (a != seg)]])
            if other.size:
                target = int(np.argmax(np.bincount(other)))
                ids = relabel_contiguous(np.where(ids == seg, target, ids))
                break
        else:
            return ids


def hull_volume(points: np.ndarray) -> float:
    """Volume of the convex hull of ``points: [V, 3]`` (0.0 for a flat or tiny set)."""
    if len(points) < 4:
        return 0.0
    hull = _hull(np.asarray(points, np.float64))
    return 0.0 if hull is None else float(hull.volume)


def _majority_sides(ids: np.ndarray, separated: np.ndarray, k: int) -> np.ndarray:
    cols = [np.bincount(ids, weights=s.astype(np.float64), minlength=k) for s in separated.T]
    return np.sign(np.stack(cols, axis=1)) if cols else np.zeros((k, 0))


def merge_convex_neighbours(
    points: np.ndarray,
    ids: np.ndarray,
    pairs: np.ndarray,
    *,
    min_convexity: float,
    separated: np.ndarray | None = None,
) -> np.ndarray:
    """Greedily merge touching segments whose union is nearly convex.

    ``points: [N, 3]``, ``ids: [N]``, ``pairs: [M, 2]`` neighbour pairs. The convexity of two
    segments is ``(vol(hull a) + vol(hull b)) / vol(hull(a u b))`` over their points: about 1 for
    two pieces of one box, small for a seat and a back. The most convex touching pair is merged
    while its convexity is ``>= min_convexity``; segments on opposite sides of a crease wall
    (``separated``, see :func:`merge_smooth_neighbours`) are never merged.
    Returns contiguous ``[N] int32``.
    """
    ids = relabel_contiguous(ids)
    cache: dict[tuple, float] = {}
    while True:
        k = int(ids.max()) + 1
        a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
        cross = a != b
        if k < 2 or not cross.any():
            return ids
        touching = np.unique(np.stack([np.minimum(a, b), np.maximum(a, b)], 1)[cross], axis=0)
        side = _majority_sides(ids, separated, k) if separated is not None else None
        groups = [points[ids == i] for i in range(k)]
        keys = [tuple(np.flatnonzero(ids == i)[:3]) + (len(g),) for i, g in enumerate(groups)]
        best, best_pair = -1.0, None
        for lo, hi in touching:
            if side is not None and np.any(side[lo] * side[hi] < 0):
                continue
            key = (keys[lo], keys[hi])
            if key not in cache:
                joint = hull_volume(np.concatenate([groups[lo], groups[hi]]))
                parts = hull_volume(groups[lo]) + hull_volume(groups[hi])
                cache[key] = parts / joint if joint > 0 else 0.0
            if cache[key] > best:
                best, best_pair = cache[key], (lo, hi)
        if best_pair is None or best < min_convexity:
            return ids
        ids = relabel_contiguous(np.where(ids == best_pair[1], best_pair[0], ids))


def segment_coacd(
    obj_or_mesh: Any, points: np.ndarray, config: CoacdConfig | None = None
) -> np.ndarray:
    """CoACD segmentation of ``points: [N, 3]`` sampled on ``obj_or_mesh``. ``[N] int32``.

    Steps: union of the parts; CoACD hulls; each point to the hull whose boundary is nearest;
    hulls cut along crease walls (:func:`crease_planes`, when ``config.split_creases``); a
    neighbour graph over the points on the union's surface (hidden points left out); small
    pieces merged into neighbours; touching pieces without a concave crease between them merged
    (:func:`merge_smooth_neighbours`, when ``config.max_concave_fraction`` is set); touching
    pieces whose union is nearly convex merged (:func:`merge_convex_neighbours`). Pieces on
    opposite sides of a crease wall are never merged.
    """
    config = config_for(getattr(obj_or_mesh, "label", None)) if config is None else config
    pts = np.asarray(points, np.float64)
    mesh = union_mesh(obj_or_mesh)
    hulls = coacd_hulls(mesh, config)
    if not hulls:
        return np.zeros(len(pts), np.int32)
    min_points = max(1, int(np.ceil(config.min_part_fraction * len(pts))))
    ids = relabel_contiguous(
        assign_points(pts, hulls, min_points=min_points, nearest_boundary=config.nearest_boundary)
    )
    scale = float(np.linalg.norm(np.ptp(pts, axis=0)))
    eps = 1e-4 * scale
    spacing = float(np.sqrt(mesh.area / len(pts)))
    separated = None
    if config.split_creases:
        walls = crease_planes(mesh, min_angle_deg=config.crease_angle_deg)
        separated = walls.sides(pts, eps=eps, margin=config.wall_margin * spacing)
        ids = split_by_planes(ids, separated, min_points=min_points)
    if config.max_concave_fraction is not None or config.split_creases:
        pairs = neighbour_pairs(pts, config.neighbours, 4.0 * spacing)
        dist, normals = surface_distance_and_normals(mesh, pts)
        if config.ignore_hidden:
            # Points on hidden faces sit inside the other part: they would join the two parts
            # smoothly. They keep the label of their hull but take no part in the merges.
            visible = dist <= eps
            pairs = pairs[visible[pairs[:, 0]] & visible[pairs[:, 1]]]
        ids = merge_small_segments(ids, pairs, min_points)
        if config.max_concave_fraction is not None:
            concave = concave_pairs(pts, normals, pairs, min_angle_deg=config.crease_angle_deg)
            if config.split_components:
                ids = split_concave_components(ids, pairs, concave, min_points=min_points)
            ids = merge_smooth_neighbours(
                ids,
                pairs,
                concave,
                max_concave_fraction=config.max_concave_fraction,
                separated=separated,
            )
        if config.min_convexity is not None:
            ids = merge_convex_neighbours(
                pts, ids, pairs, min_convexity=config.min_convexity, separated=separated
            )
    return ids


# ------------------------------------------------------------------------------------------
# Crease backend: cut the union's surface at its concave creases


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
    """

    crease_angle_deg: float = 40.0
    min_area_fraction: float = 0.005
    merge_floors: bool = True
    sheet_ratio: float | None = None
    ground_margin: float = 0.02
    samples: int = 20000
    hidden_candidates: int = 128


#: Per-class crease settings (see :func:`crease_config_for`).
CREASE_CLASS_CONFIGS: dict[str, CreaseConfig] = {
    # A chair back is posts, rails and slats meeting at creases, one ground-truth part.
    "chair": CreaseConfig(sheet_ratio=1.6),
}


def crease_config_for(label: str | None) -> CreaseConfig:
    """The crease settings used for objects of class ``label`` (``None``: the defaults)."""
    return CREASE_CLASS_CONFIGS.get(label, CreaseConfig()) if label is not None else CreaseConfig()


#: The backend recommended per class (measured in ``docs/segmentation``); ``method="auto"``.
RECOMMENDED_METHODS: dict[str, str] = {"chair": "crease", "table": "crease", "mug": "crease"}


def recommended_method(label: str | None) -> str:
    """The segmentation backend recommended for class ``label`` (``"crease"`` when unknown)."""
    return RECOMMENDED_METHODS.get(label, "crease") if label is not None else "crease"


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
    return comp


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
    mesh = union_mesh(obj_or_mesh)
    comp = crease_face_segments(mesh, config)
    _, face = nearest_faces(
        mesh, points, samples=config.samples, hidden_candidates=config.hidden_candidates
    )
    return relabel_contiguous(comp[face])


def segment(
    obj_or_mesh: Any,
    points: np.ndarray,
    *,
    method: str = "gt",
    gt_part_ids: np.ndarray | None = None,
    config: CoacdConfig | CreaseConfig | None = None,
) -> np.ndarray:
    """Part ids for the points of an object. The one entry point for every backend.

    Args:
      obj_or_mesh: a ``PartedObject`` (its ``meshes`` are used), a list of part meshes or one
        ``trimesh.Trimesh``. Ignored by ``"gt"``.
      points: ``[N, 3]`` float, points sampled on the object's surface.
      method: ``"gt"`` (needs ``gt_part_ids``), ``"coacd"``, ``"crease"`` (concave creases of
        the union, :func:`segment_crease`) or ``"auto"`` (the backend of
        :func:`recommended_method` for the object's class).
      gt_part_ids: ``[N] int``, the ground-truth part of every point (from sampling).
      config: :class:`CoacdConfig` for ``"coacd"``, :class:`CreaseConfig` for ``"crease"``;
        ``None`` uses the per-class settings (``config_for(obj.label)``,
        ``crease_config_for(obj.label)``) for a PartedObject, else the defaults.

    Returns:
      ``[N] int32`` part ids ``0..K-1``, contiguous (every id holds at least one point).
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"segment: points must have shape [N, 3], got {pts.shape}")
    if pts.shape[0] == 0:
        raise ValueError("segment: no points")
    if not np.all(np.isfinite(pts)):
        raise ValueError("segment: points contain NaN or inf")
    if method == "gt":
        if gt_part_ids is None:
            raise ValueError("segment: method='gt' needs gt_part_ids")
        gt = np.asarray(gt_part_ids).reshape(-1)
        if gt.shape[0] != pts.shape[0]:
            raise ValueError(
                f"segment: gt_part_ids has {gt.shape[0]} entries for {pts.shape[0]} points"
            )
        return relabel_contiguous(gt)
    if method == "auto":
        method = recommended_method(getattr(obj_or_mesh, "label", None))
    expected = {"coacd": CoacdConfig, "crease": CreaseConfig}.get(method)
    if expected is None:
        raise ValueError(
            f"segment: unknown method {method!r}; expected 'gt', 'coacd', 'crease' or 'auto'"
        )
    if config is not None and not isinstance(config, expected):
        raise ValueError(
            f"segment: method={method!r} needs a {expected.__name__}, got {type(config).__name__}"
        )
    if method == "coacd":
        return segment_coacd(obj_or_mesh, pts, config)
    return segment_crease(obj_or_mesh, pts, config)


# ------------------------------------------------------------------------------------------
# Evaluation against the ground truth

#: The settings measured in the issue (union + light CoACD, no crease split, no merge): "before".
BASELINE_CONFIG = CoacdConfig(
    split_creases=False, max_concave_fraction=None, min_convexity=None, nearest_boundary=False
)


def _method_and_config(spec: Any) -> tuple[str, Any]:
    """``(method, config)`` for one entry of ``evaluate_segmentation``'s ``configs``."""
    if spec is None:
        return "coacd", None
    if isinstance(spec, CoacdConfig):
        return "coacd", spec
    if isinstance(spec, CreaseConfig):
        return "crease", spec
    if isinstance(spec, str) and spec in ("coacd", "crease", "auto"):
        return spec, None
    raise ValueError(
        "evaluate_segmentation: a config must be None, a CoacdConfig, a CreaseConfig or one of "
        f"'coacd', 'crease', 'auto'; got {spec!r}"
    )


#: What ``evaluate_segmentation`` compares by default: the per-class CoACD settings (before the
#: crease backend) against the recommended backend per class (after).
DEFAULT_COMPARISON: dict[str, Any] = {"coacd-tuned": None, "recommended": "auto"}


def evaluate_segmentation(
    labels: Sequence[str],
    count: int,
    seed: int,
    *,
    num_points: int = 2048,
    configs: dict[str, Any] | None = None,
) -> dict[str, dict[str, dict[str, float]]]:
    """Segmentations of procedural objects scored against their ground-truth parts.

    Object ``i`` of class ``label`` is ``shapes.generate_many(label, count, seed)[i]``, sampled
    with ``num_points`` points (seed ``i``). ``configs`` maps a name to what is run: a
    :class:`CoacdConfig` or :class:`CreaseConfig` (that backend with those settings), ``None``
    (CoACD with the per-class settings of :func:`config_for`) or a method name ``"coacd"``,
    ``"crease"``, ``"auto"`` (per-class settings). Default: :data:`DEFAULT_COMPARISON`.

    Returns ``{config name: {label: {"ari_mean", "ari_min", "parts_gt", "parts_pred",
    "abs_part_error", "seconds_per_object"}}}`` (part counts are means over objects).
    """
    import time

    from repair_jax.data import sampling, shapes

    configs = DEFAULT_COMPARISON if configs is None else configs
    runs = {name: _method_and_config(spec) for name, spec in configs.items()}
    out: dict[str, dict[str, dict[str, float]]] = {name: {} for name in configs}
    for label in labels:
        objects = shapes.generate_many(label, count, seed)
        clouds = [sampling.sample_surface_points(o, num_points, i) for i, o in enumerate(objects)]
        for name, (method, cfg) in runs.items():
            aris, k_gt, k_pred, secs = [], [], [], []
            for obj, (pts, gt) in zip(objects, clouds, strict=True):
                start = time.perf_counter()
                ids = segment(obj, pts, method=method, config=cfg)
                secs.append(time.perf_counter() - start)
                aris.append(adjusted_rand_index(gt, ids))
                k_gt.append(int(gt.max()) + 1)
                k_pred.append(int(ids.max()) + 1)
            out[name][label] = {
                "ari_mean": float(np.mean(aris)),
                "ari_min": float(np.min(aris)),
                "parts_gt": float(np.mean(k_gt)),
                "parts_pred": float(np.mean(k_pred)),
                "abs_part_error": float(np.mean(np.abs(np.subtract(k_pred, k_gt)))),
                "seconds_per_object": float(np.mean(secs)),
            }
    return out


def segmentation_table(results: dict[str, dict[str, dict[str, float]]]) -> str:
    """A Markdown table of :func:`evaluate_segmentation` results, one row per config and class."""
    lines = [
        "| settings | class | ARI mean | ARI min | parts gt | parts found | abs part error"
        " | s/object |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, per_class in results.items():
        for label, r in per_class.items():
            lines.append(
                f"| {name} | {label} | {r['ari_mean']:.3f} | {r['ari_min']:.3f} | "
                f"{r['parts_gt']:.1f} | {r['parts_pred']:.1f} | {r['abs_part_error']:.1f} | "
                f"{r['seconds_per_object']:.2f} |"
            )
    return "\n".join(lines) + "\n"
