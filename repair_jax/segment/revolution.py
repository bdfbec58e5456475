"""Handles of mugs modelled as one surface: a body of revolution about the up axis (z) and the
pieces that stick out of its radial profile (:func:`revolved_protrusions`,
:func:`split_revolved_handles`).

A handle that joins the body smoothly leaves no concave crease to cut, but it stands out of the
body's radius at its height, in a few angular sectors only. The body's profile ``r(z)`` is the
median over angular sectors of the largest radius in each; faces beyond it are handles.
"""

from __future__ import annotations

import numpy as np
import trimesh

from repair_jax.segment.labels import relabel_contiguous


def _face_components(mesh: trimesh.Trimesh, mask: np.ndarray) -> np.ndarray:
    """``[F] int32`` connected components of the faces in ``mask: [F] bool`` (-1 outside)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(mesh.faces)
    adj = mesh.face_adjacency
    adj = adj[mask[adj[:, 0]] & mask[adj[:, 1]]]
    graph = coo_matrix((np.ones(len(adj)), (adj[:, 0], adj[:, 1])), shape=(n, n))
    comp = connected_components(graph, directed=False)[1]
    out = np.full(n, -1, np.int32)
    out[mask] = relabel_contiguous(comp[mask])
    return out


def radial_profile(
    points: np.ndarray, *, sectors: int, bins: int, tolerance: float, iterations: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The radial profile of ``points: [S, 3]`` about a vertical axis.

    Returns ``centre: [2]`` (the axis, mean xy of the points within the profile), ``edges:
    [bins + 1]`` heights, ``profile: [bins]`` (the median over non-empty angular sectors of the
    largest radius in each; bins with fewer than half the sectors filled take the nearest filled
    bin's value) and the fraction of filled ``(bin, sector)`` cells whose largest radius is
    within ``tolerance`` (relative) of the profile: near 1 for a body of revolution.
    """
    z = points[:, 2]
    edges = np.linspace(z.min(), z.max() + 1e-9, bins + 1)
    zbin = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, bins - 1)
    centre = np.median(points[:, :2], axis=0)
    for _ in range(iterations):
        offset = points[:, :2] - centre
        radius = np.linalg.norm(offset, axis=1)
        sector = ((np.arctan2(offset[:, 1], offset[:, 0]) + np.pi) / (2 * np.pi) * sectors).astype(
            int
        ) % sectors
        cell_max = np.zeros((bins, sectors))
        np.maximum.at(cell_max, (zbin, sector), radius)
        filled = cell_max > 0
        profile = np.array(
            [
                np.median(row[f]) if f.sum() * 2 >= sectors else np.nan
                for row, f in zip(cell_max, filled, strict=True)
            ]
        )
        known = np.flatnonzero(~np.isnan(profile))
        if known.size == 0:
            return centre, edges, np.full(bins, np.inf), 0.0
        nearest = known[np.argmin(np.abs(np.arange(bins)[:, None] - known[None, :]), axis=1)]
        profile = profile[nearest]
        inside = radius <= profile[zbin] * (1 + tolerance)
        centre = points[inside, :2].mean(axis=0)
    near = np.abs(cell_max - profile[:, None]) <= tolerance * profile[:, None]
    return centre, edges, profile, float(near[filled].mean())


def revolved_protrusions(
    mesh: trimesh.Trimesh,
    faces: np.ndarray,
    *,
    sectors: int = 24,
    bins: int = 24,
    tolerance: float = 0.12,
    min_revolved: float = 0.7,
    min_area_fraction: float = 0.01,
    samples: int = 6000,
    seed: int = 0,
) -> np.ndarray | None:
    """Handles sticking out of a body of revolution, among ``faces: [F] bool`` of ``mesh``.

    The faces' surface is sampled (``samples``) and its :func:`radial_profile` measured; unless
    at least ``min_revolved`` of its cells follow the profile it is no body of revolution and
    ``None`` is returned. Else faces whose centre lies farther than ``1 + tolerance`` times the
    profile at its height are protruding; their connected components of at least
    ``min_area_fraction`` of the area are the handles. Returns ``[F] int32``: the handle index
    of every face, -1 for the body (and faces outside ``faces``).
    """
    sub = mesh.submesh([np.flatnonzero(faces)], append=True)
    pts, _ = trimesh.sample.sample_surface(sub, samples, seed=seed)
    centre, edges, profile, revolved = radial_profile(
        np.asarray(pts), sectors=sectors, bins=bins, tolerance=tolerance
    )
    if revolved < min_revolved:
        return None
    c = np.asarray(mesh.triangles_center)
    zbin = np.clip(np.searchsorted(edges, c[:, 2], side="right") - 1, 0, bins - 1)
    radius = np.linalg.norm(c[:, :2] - centre, axis=1)
    out = _face_components(mesh, faces & (radius > profile[zbin] * (1 + tolerance)))
    area = np.asarray(mesh.area_faces)
    total = area[faces].sum()
    for h in range(int(out.max()) + 1):
        if area[out == h].sum() < min_area_fraction * total:
            out[out == h] = -1
    out[out >= 0] = relabel_contiguous(out[out >= 0]) if (out >= 0).any() else out[out >= 0]
    return out


def split_revolved_handles(
    mesh: trimesh.Trimesh, comp: np.ndarray, pieces: np.ndarray
) -> np.ndarray:
    """A mug's segments from ``comp: [F]``, piece by piece (``pieces: [F]``, the connected pieces
    of ``mesh``). In a piece that is a body of revolution (:func:`revolved_protrusions`), the
    segments mostly (by area) inside the profile become one body and every handle one segment;
    a handle that a segment already holds (at least half that segment's area protrudes) joins
    that segment. Pieces that are no body of revolution keep ``comp``; so does a partition that
    does not change (with its ids). Contiguous ``[F] int32``.
    """
    comp = relabel_contiguous(comp)
    out = comp.copy()
    area = np.asarray(mesh.area_faces)
    k = int(comp.max()) + 1
    next_id = k
    for piece in range(int(pieces.max()) + 1):
        faces = pieces == piece
        handles = revolved_protrusions(mesh, faces)
        if handles is None:
            continue
        prot = handles >= 0
        held = np.bincount(comp[prot], weights=area[prot], minlength=k) >= 0.5 * np.bincount(
            comp, weights=area, minlength=k
        )
        body = faces & ~held[comp]
        out[body] = next_id
        next_id += 1
        for h in range(int(handles.max()) + 1):
            in_h = handles == h
            owner = int(np.argmax(np.bincount(comp[in_h], weights=area[in_h], minlength=k)))
            if held[owner]:
                out[in_h & body] = owner
            else:
                out[in_h & body] = next_id
                next_id += 1
    out = relabel_contiguous(out)
    same = len(np.unique(np.stack([comp, out]), axis=1).T) == k == int(out.max()) + 1
    return comp if same else out  # the same partition keeps its ids
