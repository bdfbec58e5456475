"""Segmented point clouds as fixed-budget part tensors, on the host in numpy.

``pad_parts(points, part_ids, max_parts=P, points_per_part=N, seed=...)`` turns a cloud with a
part id per point into a :class:`PartBatch` of fixed shapes, so that a jitted model sees the same
shapes for every object and never recompiles. ``stack_batches`` adds a leading batch dimension.

Resampling convention: a part with at least ``N`` points keeps ``N`` of them drawn without
replacement (``point_mask`` all True). A part with fewer keeps all its points in the first slots
and fills the rest by cycling through them again: those copies are real coordinates (safe for any
arithmetic) but have ``point_mask`` False, so masked poolings and losses see each point once.
Padded parts (``part_mask`` False) are all zeros with ``point_mask`` False.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree


@dataclasses.dataclass(frozen=True)
class Budgets:
    """The fixed sizes of a segmented object's tensors and how its parts are padded: the one
    budgets type of datasets, the repair task, its checkpoints and inference.

    Attributes:
      num_points: ``M``, points sampled on the whole object's surface.
      max_parts: ``P``, the part (segment) budget; padded parts have ``part_mask`` False.
      points_per_part: ``N``, the point budget of every part (see :func:`pad_parts`).
      adjacency: the part graph: ``"full"`` (every pair of real parts) or ``"contact"`` (parts
        whose padded points come within ``contact_tol``; :func:`padded_part_adjacency`).
      contact_tol: contact distance of the ``"contact"`` graph, object units (objects are about
        unit size).
      merge_excess: with more than ``P`` parts, merge the smallest into their nearest neighbour
        (:func:`merge_smallest_parts`) instead of raising. The repair test protocol, inference and
        the datasets merge; checkpoints written before this field existed load with True.
    """

    num_points: int = 4096
    max_parts: int = 16
    points_per_part: int = 256
    adjacency: str = "full"
    contact_tol: float = 0.03
    merge_excess: bool = True


class PartBatch(NamedTuple):
    """Parts of one object (or a batch, with a leading ``[B]`` on every field).

    Fields (single object; ``P = max_parts``, ``N = points_per_part``):
      points: ``[P, N, 3] float32`` part points in object coordinates (not centred).
      point_mask: ``[P, N] bool`` True for a real, distinct point of the part.
      part_mask: ``[P] bool`` True for a real part; parts ``0..num_parts-1`` are real.
      centers: ``[P, 3] float32`` mean of each part's masked points; zeros for padding.
      adjacency: ``[P, P] bool`` part graph, symmetric, no self loops, False for padding.
      num_parts: ``[] int32`` number of real parts.
      point_index: ``[P, N] int32`` index of each slot's point in the input cloud; -1 for padded
        parts (copies in a short part repeat their source's index).
    """

    points: np.ndarray
    point_mask: np.ndarray
    part_mask: np.ndarray
    centers: np.ndarray
    adjacency: np.ndarray
    num_parts: np.ndarray
    point_index: np.ndarray


def _check_cloud(points: np.ndarray, part_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(points)
    ids = np.asarray(part_ids)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"pad_parts: points must have shape [M, 3], got {pts.shape}")
    if ids.shape != (pts.shape[0],):
        raise ValueError(
            f"pad_parts: part_ids must have shape [{pts.shape[0]}] (one per point), got {ids.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise ValueError("pad_parts: points contain NaN or inf")
    if not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"pad_parts: part_ids must be integers, got {ids.dtype}")
    _, contiguous = np.unique(ids, return_inverse=True)
    return pts.astype(np.float64), contiguous.astype(np.int64)


def contact_tolerance(points: np.ndarray, factor: float = 3.0) -> float:
    """``factor`` x the median nearest-neighbour distance of ``points: [N, 3]``: a contact distance
    that follows the sampling density (used where no fixed ``contact_tol`` is given)."""
    pts = np.asarray(points, np.float64)
    if len(pts) < 2:
        raise ValueError("contact_tolerance needs at least 2 points")
    dist, _ = cKDTree(pts).query(pts, k=2)
    return float(factor * np.median(dist[:, 1]))


def part_adjacency(
    points: np.ndarray,
    part_ids: np.ndarray,
    *,
    contact_tol: float | None = None,
    num_parts: int | None = None,
) -> np.ndarray:
    """Contact graph: parts ``a != b`` touch when a point of ``a`` lies within ``contact_tol`` of a
    point of ``b`` (euclidean). The one contact graph of the library (repair and classification).

    Args:
      points: ``[M, 3]`` float, finite.
      part_ids: ``[M]`` int in ``0..K-1``.
      contact_tol: contact distance (object units); None: :func:`contact_tolerance` of ``points``.
      num_parts: ``K`` (default ``max(part_ids) + 1``); parts without points have no edges.
    Returns:
      ``[K, K] bool``, symmetric, no self-loops.
    """
    pts = np.asarray(points, np.float64)
    ids = np.asarray(part_ids).reshape(-1)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) != len(ids):
        raise ValueError(f"points [M, 3] and part_ids [M] expected, got {pts.shape}, {ids.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or inf")
    k = (int(ids.max()) + 1 if len(ids) else 0) if num_parts is None else int(num_parts)
    tol = contact_tolerance(pts) if contact_tol is None else float(contact_tol)
    if not tol > 0:
        raise ValueError(f"contact_tol must be positive, got {tol}")
    adj = np.zeros((k, k), bool)
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
    if len(pairs):
        a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
        adj[a, b] = True
        adj[b, a] = True
    np.fill_diagonal(adj, False)
    return adj


def merge_smallest_parts(points: np.ndarray, part_ids: np.ndarray, max_parts: int) -> np.ndarray:
    """Merge the smallest part into the part nearest to it until at most ``max_parts`` remain.

    ``points: [M, 3]``, ``part_ids: [M]`` in ``0..K-1``. Nearest: the smallest distance from any of
    the small part's points to the other part's points. Returns contiguous ``[M] int64``.
    """
    ids = np.unique(np.asarray(part_ids), return_inverse=True)[1]
    while ids.max() + 1 > max_parts:
        counts = np.bincount(ids)
        small = int(np.argmin(counts))
        mine = ids == small
        dist, nearest = cKDTree(points[~mine]).query(points[mine])
        target = int(ids[~mine][nearest[np.argmin(dist)]])
        ids = np.unique(np.where(mine, target, ids), return_inverse=True)[1]
    return ids


def fit_part_budget(
    points: np.ndarray, part_ids: np.ndarray, *, max_parts: int, merge_excess: bool
) -> np.ndarray:
    """Contiguous part ids ``[M] int64`` (``0..K-1`` in increasing order of the input ids) with
    ``K <= max_parts``: the smallest parts merged (:func:`merge_smallest_parts`) when
    ``merge_excess``, else ``ValueError`` for too many parts. ``points: [M, 3]`` float.

    The ids :func:`pad_parts` pads, so a caller can map every input point to its padded part.
    """
    ids = np.unique(np.asarray(part_ids), return_inverse=True)[1].astype(np.int64).reshape(-1)
    k = int(ids.max()) + 1 if ids.size else 0
    if k <= max_parts:
        return ids
    if not merge_excess:
        raise ValueError(
            f"pad_parts: the object has {k} parts, more than the budget max_parts={max_parts} "
            "(raise the budget or pass merge_excess=True to merge the smallest parts)"
        )
    return merge_smallest_parts(np.asarray(points, np.float64), ids, max_parts)


def pad_parts(
    points: np.ndarray,
    part_ids: np.ndarray,
    *,
    max_parts: int,
    points_per_part: int,
    seed: int,
    adjacency: str = "contact",
    contact_tol: float = 0.03,
    merge_excess: bool = False,
) -> PartBatch:
    """One segmented cloud as a :class:`PartBatch` of fixed budget ``[max_parts, points_per_part]``.

    Args:
      points: ``[M, 3]`` float, the object's points.
      part_ids: ``[M]`` int, a part per point (any integer ids; relabelled ``0..K-1`` in
        increasing order).
      max_parts: ``P``, the part budget.
      points_per_part: ``N``, the point budget of every part.
      seed: seed of the resampling (deterministic: same inputs and seed, same batch).
      adjacency: ``"contact"`` (parts within ``contact_tol``) or ``"full"`` (every pair of real
        parts).
      contact_tol: contact distance in object units (objects are about unit size).
      merge_excess: with more than ``P`` parts, merge the smallest into their nearest neighbour
        instead of raising.

    Raises:
      ValueError: bad shapes or values, fewer than ``N`` points in the whole cloud, or more than
        ``P`` parts without ``merge_excess``.
    """
    if max_parts < 1 or points_per_part < 1:
        raise ValueError(
            f"pad_parts: budgets must be positive, got max_parts={max_parts}, "
            f"points_per_part={points_per_part}"
        )
    if adjacency not in ("contact", "full"):
        raise ValueError(f"pad_parts: adjacency must be 'contact' or 'full', got {adjacency!r}")
    pts, ids = _check_cloud(points, part_ids)
    if pts.shape[0] < points_per_part:
        raise ValueError(
            f"pad_parts: the cloud has {pts.shape[0]} points, fewer than the budget of "
            f"{points_per_part} points per part"
        )
    ids = fit_part_budget(pts, ids, max_parts=max_parts, merge_excess=merge_excess)
    k = int(ids.max()) + 1

    rng = np.random.default_rng(seed)
    n = points_per_part
    out_points = np.zeros((max_parts, n, 3), np.float32)
    point_mask = np.zeros((max_parts, n), bool)
    point_index = np.full((max_parts, n), -1, np.int32)
    centers = np.zeros((max_parts, 3), np.float32)
    for p in range(k):
        members = np.flatnonzero(ids == p)
        if members.size >= n:
            chosen = np.sort(rng.choice(members, size=n, replace=False))
            point_mask[p] = True
        else:
            chosen = members[np.arange(n) % members.size]
            point_mask[p, : members.size] = True
        point_index[p] = chosen
        out_points[p] = pts[chosen]
        centers[p] = pts[chosen[point_mask[p]]].mean(axis=0)

    adj = np.zeros((max_parts, max_parts), bool)
    if adjacency == "full":
        adj[:k, :k] = True
        np.fill_diagonal(adj, False)
    else:
        adj[:k, :k] = part_adjacency(pts, ids, contact_tol=contact_tol, num_parts=k)
    part_mask = np.arange(max_parts) < k
    return PartBatch(
        points=out_points,
        point_mask=point_mask,
        part_mask=part_mask,
        centers=centers,
        adjacency=adj,
        num_parts=np.asarray(k, np.int32),
        point_index=point_index,
    )


def padded_part_adjacency(
    points: np.ndarray,
    point_mask: np.ndarray,
    part_mask: np.ndarray,
    *,
    adjacency: str,
    contact_tol: float,
) -> np.ndarray:
    """The part graph of one padded object, from its padded points (e.g. after a damage moved
    some of them).

    Args:
      points: ``[P, N, 3]`` float; point_mask: ``[P, N]`` bool; part_mask: ``[P]`` bool.
      adjacency: ``"full"`` (every pair of real parts) or ``"contact"``
        (:func:`part_adjacency` over the real points, ``contact_tol`` apart).
      contact_tol: contact distance (object units).

    Returns:
      ``[P, P] bool``, symmetric, no self loops, False for padded parts.
    """
    p = part_mask.shape[0]
    if adjacency == "full":
        adj = part_mask[:, None] & part_mask[None, :]
        np.fill_diagonal(adj, False)
        return adj
    if adjacency != "contact":
        raise ValueError(f"adjacency must be 'contact' or 'full', got {adjacency!r}")
    ids = np.broadcast_to(np.arange(p)[:, None], point_mask.shape)
    sel = point_mask & part_mask[:, None]
    return part_adjacency(points[sel], ids[sel], contact_tol=contact_tol, num_parts=p)


def stack_batches(batches: list[PartBatch]) -> PartBatch:
    """Stack single-object batches of one budget into ``[B, ...]`` fields."""
    if not batches:
        raise ValueError("stack_batches: no batches")
    shapes = {tuple(b.points.shape) for b in batches}
    if len(shapes) > 1:
        raise ValueError(f"stack_batches: batches have different budgets {sorted(shapes)}")
    return PartBatch(*(np.stack(field) for field in zip(*batches, strict=True)))


def chunks(batch, size: int):
    """Split stacked arrays into ``(chunk, real)`` pieces of exactly ``size`` objects (the last
    padded with empty objects, ``real`` counting the genuine ones): one shape, one compilation.

    ``batch`` is a :class:`RepairBatch` (chunks are RepairBatches) or a list of arrays with a
    common leading ``[B]`` (chunks are lists).
    """
    total = batch[0].shape[0]
    rebuild = type(batch)._make if hasattr(batch, "_make") else list
    for start in range(0, total, size):
        chunk = [f[start : start + size] for f in batch]
        short = size - chunk[0].shape[0]
        if short:
            chunk = [np.concatenate([c, np.zeros((short, *c.shape[1:]), c.dtype)]) for c in chunk]
        yield rebuild(chunk), size - short
