"""Splitting and merging point segments over a neighbour graph (the CoACD backend's
post-processing): concave pairs, concave components, smooth, small and convex merges."""

from __future__ import annotations

import numpy as np

from repair_jax.segment.labels import relabel_contiguous
from repair_jax.segment.mesh import hull_volume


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
            side = _majority_sides(ids, separated, k)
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


def _majority_sides(ids: np.ndarray, separated: np.ndarray, k: int) -> np.ndarray:
    """``[K, C]`` the side of every crease wall most of each segment's points are on (sign of
    the sum of ``separated: [N, C]`` over the segment; 0 if none)."""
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
