"""Per-segment descriptors of one segmented cloud, all segments at once (host numpy).

The node features of :func:`repair_jax.classify.part_features.object_graph`: the VFH of every
segment (:func:`segment_vfh`, what :func:`repair_jax.classify.descriptors.vfh` gives for one
segment with its normals oriented by :func:`orient_segment_normals`) and the placement of every
segment (:func:`segment_placement`). The points are sorted by segment once
(:func:`sort_segments`) and every elementwise step runs over all points together; only the
reductions whose rounding depends on the order of a sum (means, BLAS products, the eigenvectors
of a 2x2 scatter) are still taken segment by segment, on arrays of the same shape, strides and
values as the one-segment functions use, so the results are *bitwise* those of calling the
one-segment functions on each segment in turn (``tests/classify/test_segment_features.py`` checks
it against the one-segment reference).

Conventions: ``points, normals: [N, 3]`` (z up), ``segment_ids: [N] int`` contiguous ``0..K-1``
with every id used; outputs are per segment ``[K, ...]`` in id order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from repair_jax.classify import descriptors

#: Normals with ``|n_z|`` below this are horizontal for :func:`orient_segment_normals`: float32
#: sampling of a vertical face gives ``|n_z|`` of order 1e-7, and a yaw changes its sign at random.
HORIZONTAL_NZ = 1e-4
_UP = np.array([0.0, 0.0, 1.0])  # VFH's viewpoint direction (a viewpoint far along +z)


class SortedSegments(NamedTuple):
    """The points of a cloud grouped by segment.

    Fields:
      order: ``[N] int64`` point indices, segment 0's first (each segment's in increasing order,
        the indices ``np.flatnonzero(segment_ids == k)`` would give).
      starts: ``[K + 1] int64`` segment ``k`` is ``order[starts[k]:starts[k + 1]]``.
      segment: ``[N] int64`` the segment of every sorted point (``segment_ids[order]``).
    """

    order: np.ndarray
    starts: np.ndarray
    segment: np.ndarray

    @property
    def num_segments(self) -> int:
        return len(self.starts) - 1

    @property
    def counts(self) -> np.ndarray:
        """``[K] int64`` points per segment."""
        return np.diff(self.starts)

    def slices(self):
        """``slice`` of every segment in the sorted arrays, in id order."""
        return [slice(a, b) for a, b in zip(self.starts[:-1], self.starts[1:], strict=True)]


def sort_segments(segment_ids: np.ndarray) -> SortedSegments:
    """:class:`SortedSegments` of ``segment_ids: [N] int`` (contiguous ``0..K-1``).

    Raises:
      ValueError: no points, negative ids, a segment without points.
    """
    ids = np.asarray(segment_ids).reshape(-1)
    if ids.size == 0:
        raise ValueError("no points: every part is empty")
    if ids.min() < 0:
        raise ValueError("segment ids must be non-negative")
    counts = np.bincount(ids)
    empty = np.flatnonzero(counts == 0)
    if empty.size:
        raise ValueError(f"part(s) {empty.tolist()} have no points (of {len(counts)} parts)")
    order = np.argsort(ids, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts)])
    return SortedSegments(order, starts, ids[order].astype(np.int64))


def _means(x: np.ndarray, segs: SortedSegments) -> np.ndarray:
    """``[K, d]`` the mean over axis 0 of every segment's rows of ``x: [N, d]`` (sorted), taken
    segment by segment, as ``x[s].mean(0)`` takes it (numpy's summation order depends on the
    length of the sum; ``mean`` is this sum over the count)."""
    sums = np.stack([np.add.reduce(x[s], axis=0) for s in segs.slices()])
    return sums / segs.counts[:, None]


def orient_segment_normals(points: np.ndarray, normals: np.ndarray, segs: SortedSegments):
    """Every segment's normals oriented the same way in any frame: towards the viewpoint (+z,
    VFH's own rule) unless horizontal (:data:`HORIZONTAL_NZ`), then away from the segment's
    vertical centroid axis, their z set to exactly 0. VFH's own orientation flips horizontal
    normals by the sign of a rounding error, which a turn about z changes (measured: VFH bins
    moved by up to 60 of 100), and ``n_z = 0`` lies on the edge of two viewpoint bins.

    ``points, normals: [N, 3]`` sorted by segment (``[order]``); returns ``[N, 3] float64``.
    """
    n = np.asarray(normals, np.float64)
    flat = np.abs(n[:, 2]) < HORIZONTAL_NZ
    n = np.where(flat[:, None], n * [1.0, 1.0, 0.0], n)  # exactly horizontal: the viewpoint
    axis = _means(points[:, :2], segs)[segs.segment]
    outward = np.sum((points[:, :2] - axis) * n[:, :2], axis=1)  # bin edge
    key = np.where(flat, outward, n[:, 2])
    return np.where((key < 0)[:, None], -n, n)


def _pair_features(p1, n1, p2, n2, segs: SortedSegments):
    """:func:`repair_jax.classify.descriptors._pair_features` of every point ``p2, n2: [N, 3]``
    with its segment's ``p1, n1: [N, 3]`` (centroid and mean normal, repeated per point)."""

    def dot(dp):  # a BLAS product per segment, as the one-segment function takes it
        return np.concatenate([dp[s] @ n1[s.start] for s in segs.slices()])

    return descriptors._pair_features(p1, n1, p2, n2, dot=dot)


def _histograms(bins: np.ndarray, segment: np.ndarray, width: int, total) -> np.ndarray:
    """``[K, width]`` counts of ``bins: [n] int`` (in ``[0, width)``) per segment (``segment:
    [n]``, of the same points), times ``VFH_HIST_SUM / total`` (``total: [K]``; a segment with
    ``total == 0`` has no bins and gets zeros)."""
    counts = np.bincount(segment * width + bins, minlength=len(total) * width)
    counts = counts.reshape(-1, width)
    return counts * descriptors.VFH_HIST_SUM / np.maximum(total, 1)[:, None]


def segment_vfh(points: np.ndarray, normals: np.ndarray, segs: SortedSegments) -> np.ndarray:
    """VFH of every segment: ``[K, 308] float32``, row ``k`` equal to
    ``descriptors.vfh(p_k, n_k, orient_normals=False)`` for segment ``k``'s points and its
    normals oriented by :func:`orient_segment_normals` (viewpoint far along +z, distances over
    the segment's largest centroid distance).

    ``points, normals: [N, 3]`` in the input's order (``segs`` sorts them).

    Raises:
      ValueError: a segment of fewer than 3 points (the features need them), a zero normal.
    """
    counts = segs.counts
    if counts.min() < 3:
        k = int(np.flatnonzero(counts < 3)[0])
        raise ValueError(f"segment {k} has {counts[k]} point(s); the features need at least 3")
    pts = np.asarray(points)[segs.order].astype(np.float64)
    nrm = orient_segment_normals(pts, np.asarray(normals)[segs.order], segs)
    length = np.linalg.norm(nrm, axis=1)
    if np.any(length < 1e-12):
        raise ValueError(f"vfh: {int(np.sum(length < 1e-12))} normal(s) have zero length")
    nrm = nrm / length[:, None]
    centroid = _means(pts, segs)
    mean_normal = _means(nrm, segs)
    for k, n_c in enumerate(mean_normal):
        n_c_len = np.linalg.norm(n_c)  # a BLAS dot, as vfh takes it
        mean_normal[k] = n_c / n_c_len if n_c_len > 1e-6 else _UP
    seg = segs.segment
    f1, f2, f3, f4, valid = _pair_features(centroid[seg], mean_normal[seg], pts, nrm, segs)
    nf = descriptors.VFH_BINS_F
    far = np.maximum.reduceat(f4, segs.starts[:-1])
    bins = [
        np.floor(nf * (f1 + np.pi) / (2 * np.pi)),
        np.floor(nf * (f2 + 1.0) * 0.5),
        np.floor(nf * (f3 + 1.0) * 0.5),
        np.floor(nf * f4[valid] / far[seg[valid]]),
    ]
    num_valid = np.bincount(seg[valid], minlength=len(counts))
    hist = []
    for k, b in enumerate(bins):
        b = b if k == 3 else b[valid]
        b = np.clip(b, 0, nf - 1).astype(np.int64)
        hist.append(_histograms(b, seg[valid], nf, num_valid))
    alpha = (nrm @ _UP + 1.0) * 0.5  # nrm . (0, 0, 1) is n_z exactly, in any summation order
    fi = np.clip(np.floor(alpha * descriptors.VFH_BINS_VP), 0, descriptors.VFH_BINS_VP - 1)
    hist.append(_histograms(fi.astype(np.int64), seg, descriptors.VFH_BINS_VP, counts))
    return np.concatenate(hist, axis=1).astype(np.float32)


def segment_placement(points: np.ndarray, segs: SortedSegments) -> np.ndarray:
    """Where each segment sits in the object and how big it is, in any frame: ``[K, 6]
    float32``.

    Columns, lengths over the object's height ``H`` (z extent): centroid height above the lowest
    point; distance of the centroid from the object's vertical centroid axis; z extent; the
    extents along the two horizontal principal axes of the segment (large, small); the segment's
    share of the points. Invariant to translation, uniform scale and turns about z.
    ``points: [N, 3]`` (z up) in the input's order.
    """
    pts = np.asarray(points, np.float64)
    lo_z = pts[:, 2].min()
    height = max(float(np.ptp(pts[:, 2])), 1e-9)
    axis = pts[:, :2].mean(0)
    q = pts[segs.order]
    centroid = _means(q, segs)
    xy = q[:, :2] - _means(q[:, :2], segs)[segs.segment]
    slices = segs.slices()
    scatter = np.stack([xy[s].T @ xy[s] for s in slices])  # BLAS products, segment by segment
    _, vecs = np.linalg.eigh(scatter)  # each 2x2 alone, as one call on it gives
    proj = np.concatenate([xy[s] @ vecs[k] for k, s in enumerate(slices)])
    starts = segs.starts[:-1]

    def extent(x):  # np.ptp of every segment
        return np.maximum.reduceat(x, starts) - np.minimum.reduceat(x, starts)

    extents = np.sort(extent(proj), axis=1)[:, ::-1]
    z_extent = extent(q[:, 2])
    out = np.stack(
        [
            (centroid[:, 2] - lo_z) / height,
            [np.linalg.norm(c[:2] - axis) / height for c in centroid],  # BLAS dots
            z_extent / height,
            extents[:, 0] / height,
            extents[:, 1] / height,
            segs.counts / len(pts),
        ],
        axis=1,
    )
    return out.astype(np.float32)
