"""The CoACD backend: approximate convex decomposition of the union, points assigned to hulls,
hulls cut along crease walls and merged again (:func:`segment_coacd`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import trimesh

from repair_jax.segment.crease import CreaseConfig, crease_face_segments
from repair_jax.segment.labels import relabel_contiguous
from repair_jax.segment.merges import (
    concave_pairs,
    merge_convex_neighbours,
    merge_small_segments,
    merge_smooth_neighbours,
    split_concave_components,
)
from repair_jax.segment.mesh import (
    convex_hull,
    nearest_faces,
    neighbour_pairs,
    surface_distance_and_normals,
)
from repair_jax.segment.surface import face_pieces, merge_glued, segmentation_surface
from repair_jax.segment.walls import crease_planes, split_by_planes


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


def hull_planes(vertices: np.ndarray) -> np.ndarray:
    """Face planes of the convex hull of ``vertices: [V, 3]``: ``[F, 4]`` rows ``(n, b)``.

    A point ``x`` is inside when ``n . x + b <= 0`` for every row (``n`` has unit length), so
    ``max_f (n_f . x + b_f)`` is the signed distance inside the hull and a lower bound on the
    distance outside it. An empty ``[0, 4]`` array for a degenerate piece.
    """
    hull = convex_hull(np.asarray(vertices, np.float64))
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


def segment_coacd(
    obj_or_mesh: Any, points: np.ndarray, config: CoacdConfig | None = None
) -> np.ndarray:
    """CoACD segmentation of ``points: [N, 3]`` sampled on ``obj_or_mesh``. ``[N] int32``.

    The surface is :func:`segmentation_surface`: the union of the parts when they are volumes,
    segmented as a whole (:func:`segment_coacd_mesh`); otherwise the cleaned pieces of the
    parts, every point going to the piece it lies on and every piece segmented on its own
    (:func:`_segment_pieces`), so that open, inside-out and non-manifold parts segment too.
    """
    config = config_for(getattr(obj_or_mesh, "label", None)) if config is None else config
    pts = np.asarray(points, np.float64)
    surface = segmentation_surface(obj_or_mesh)
    if surface.union:
        return segment_coacd_mesh(surface.mesh, pts, config)
    return _segment_pieces(surface.mesh, pts, config, surface.glued)


def _segment_pieces(
    mesh: trimesh.Trimesh, pts: np.ndarray, config: CoacdConfig, glued: np.ndarray | None = None
) -> np.ndarray:
    """Every point to the connected piece of ``mesh`` it lies on; each closed piece holding
    enough points segmented by :func:`segment_coacd_mesh`, an open piece closed first by
    CoACD's own manifold preprocessing (voxels), a piece it cannot close kept whole. Pieces of
    one glue group (``glued: [F]``, :func:`~repair_jax.segment.surface.merge_glued`) end as one
    segment."""
    pieces = face_pieces(mesh)
    _, face = nearest_faces(mesh, pts)  # points are on their faces (plane rule for ties)
    point_piece = pieces[face]
    min_points = max(1, int(np.ceil(config.min_part_fraction * len(pts))))
    ids = np.zeros(len(pts), np.int64)
    next_id = 0
    for piece in np.unique(point_piece):
        members = np.flatnonzero(point_piece == piece)
        sub = mesh.submesh([np.flatnonzero(pieces == piece)], append=True)
        local = np.zeros(len(members), np.int64)
        if len(members) >= 2 * min_points and sub.is_volume:
            local = segment_coacd_mesh(sub, pts[members], config, min_points=min_points)
        elif len(members) >= 2 * min_points:
            # An open piece: CoACD needs a closed one. Its crease regions instead.
            comp = crease_face_segments(sub, CreaseConfig())
            local = comp[nearest_faces(sub, pts[members])[1]]
        ids[members] = next_id + local
        next_id += int(local.max()) + 1
    return relabel_contiguous(merge_glued(ids, None if glued is None else glued[face]))


def segment_coacd_mesh(
    mesh: trimesh.Trimesh,
    points: np.ndarray,
    config: CoacdConfig,
    *,
    min_points: int | None = None,
) -> np.ndarray:
    """CoACD segmentation of ``points: [N, 3]`` on one surface ``mesh`` (watertight unless
    ``config.preprocess_mode`` closes it). ``[N] int32``.

    Steps: CoACD hulls; each point to the hull whose boundary is nearest;
    hulls cut along crease walls (:func:`crease_planes`, when ``config.split_creases``); a
    neighbour graph over the points on the union's surface (hidden points left out); small
    pieces merged into neighbours; touching pieces without a concave crease between them merged
    (:func:`merge_smooth_neighbours`, when ``config.max_concave_fraction`` is set); touching
    pieces whose union is nearly convex merged (:func:`merge_convex_neighbours`). Pieces on
    opposite sides of a crease wall are never merged. ``min_points`` (default: the
    ``config.min_part_fraction`` of the points) is the smallest segment kept.
    """
    pts = np.asarray(points, np.float64)
    hulls = coacd_hulls(mesh, config)
    if not hulls:
        return np.zeros(len(pts), np.int32)
    if min_points is None:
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
