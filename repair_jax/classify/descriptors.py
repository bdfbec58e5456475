"""Global shape descriptors of point clouds: ESF (640 bins) and VFH (308 bins), in numpy.

Both follow the Point Cloud Library's implementations (``pcl/features/impl/esf.hpp`` and
``pcl/features/impl/vfh.hpp``) closely; every place where ours differs is listed in the function's
docstring. They are pure functions of their inputs (ESF draws its random triplets from
``numpy.random.default_rng(seed)``, so it is deterministic by seed, where PCL seeds ``rand()``
with the clock).

- :func:`esf` -- Ensemble of Shape Functions (Wohlkinger & Vincze 2011).
- :func:`vfh` -- Viewpoint Feature Histogram (Rusu et al. 2010).

Points with face normals, the input :func:`vfh` expects, come from
:func:`repair_jax.data.sampling.sample_surface_points` (``with_normals=True``).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

# ESF constants (pcl/features/esf.h): a GRIDSIZE^3 occupancy grid, 64 bins per histogram.
ESF_GRID_SIZE = 64
ESF_GRID_HALF = ESF_GRID_SIZE // 2
ESF_BINS = 64
ESF_DIM = 10 * ESF_BINS
# The ten ESF histograms, in output order (each ESF_BINS wide), and PCL's weight for each.
ESF_LAYOUT = (
    "a3_in",
    "a3_out",
    "a3_mix",
    "d3_in",
    "d3_out",
    "d3_mix",
    "d2_in",
    "d2_out",
    "d2_mix",
    "d2_ratio",
)
# PCL's ``weights[10]`` with the extra 0.5 it applies to d2_in and d2_ratio folded in.
_ESF_WEIGHTS = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 0.5, 2.0, 2.0, 1.0])

# VFH constants (pcl/features/vfh.h).
VFH_BINS_F = 45
VFH_BINS_VP = 128
VFH_DIM = 4 * VFH_BINS_F + VFH_BINS_VP
VFH_LAYOUT = ("f1", "f2", "f3", "f4", "viewpoint")
VFH_HIST_SUM = 100.0  # each of the five sub-histograms sums to this


def _check_points(points, name: str, min_points: int) -> np.ndarray:
    """``points: [N, 3]`` -> float64 array, or a ValueError naming the problem."""
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape [N, 3], got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {arr.shape[0]}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        bad = int(np.sum(~np.all(np.isfinite(arr), axis=1)))
        raise ValueError(f"{name} contains {bad} point(s) with NaN or inf coordinates")
    return arr


# ---------------------------------------------------------------------------------------------
# ESF
# ---------------------------------------------------------------------------------------------


def _esf_voxel_index(p: np.ndarray) -> np.ndarray:
    """PCL's voxel index of grid-unit coordinates: ``floor(x)+32`` if ``x<0``, else ``ceil(x)+31``.

    ``p: [..., 3] float64`` in ``[-32, 32]`` -> ``[..., 3] int64`` in ``[0, 63]``.
    """
    idx = np.where(p < 0.0, np.floor(p) + ESF_GRID_HALF, np.ceil(p) + ESF_GRID_HALF - 1)
    return np.clip(idx, 0, ESF_GRID_SIZE - 1).astype(np.int64)


def _esf_trace_lines(lut: np.ndarray, start: np.ndarray, end: np.ndarray, chunk: int = 8192):
    """PCL's ``lci``: 3D Bresenham from ``start`` towards ``end`` through the occupancy grid.

    PCL steps ``L - 1`` times along the dominant axis (length ``L``) from the start voxel and
    visits ``max(L, 1)`` voxels (the end voxel itself only when ``L <= 1``). Its integer error
    terms put axis ``a`` (length ``l_a``) after ``k`` steps at offset
    ``max(0, ceil((2 l_a k - L) / (2 L)))`` (for the dominant axis this is ``k``), the closed form
    used here so that all lines and steps are traced at once.

    Args:
      lut: ``[64, 64, 64] bool`` occupancy grid.
      start, end: ``[M, 3] int64`` voxel indices.
      chunk: lines traced per vectorised block (bounds memory to a few ``chunk * 64`` arrays).

    Returns:
      ``(label [M] int64, ratio [M] float64, n_in [M] int64, n_visited [M] int64)`` where label is
      0 (line inside: ``n_in >= n_visited - 1``), 1 (outside: ``n_in <= 7``) or 2 (mixed), and
      ratio is ``n_in / n_visited``.
    """
    flat = lut.reshape(-1)
    strides = np.array([ESF_GRID_SIZE * ESF_GRID_SIZE, ESF_GRID_SIZE, 1])
    d = end - start
    length = np.abs(d)
    n_visited = np.maximum(length.max(axis=1), 1)
    n_in = np.zeros(start.shape[0], np.int64)
    # A step of +-1 along axis a moves the flat grid index by +-stride_a. The offset
    # max(0, ceil((2 l k - L) / (2 L))) equals floor((2 l k + L - 1) / (2 L)) >= 0; it is computed
    # in float32 as floor(num * (1 / (2 L)) + 1e-4), exact since num < 2^14 and a non-integer
    # quotient has a fractional part in [1 / (2 L), 1 - 1 / (2 L)] with 2 L <= 128.
    step = (np.where(d < 0, -1, 1) * strides).astype(np.float32)
    start_flat = (start * strides).sum(axis=1).astype(np.float32)
    rate = (2 * length).astype(np.float32)
    bias = (n_visited - 1).astype(np.float32)
    inv = (1.0 / (2 * n_visited)).astype(np.float32)
    order = np.argsort(n_visited, kind="stable")  # similar lengths share a block
    for lo in range(0, start.shape[0], chunk):
        sel = order[lo : lo + chunk]
        k = np.arange(int(n_visited[sel].max()), dtype=np.float32)[None, :]  # [1, K]
        index = np.broadcast_to(start_flat[sel, None], (sel.size, k.shape[1])).copy()
        for a in range(3):
            offset = np.floor((rate[sel, a, None] * k + bias[sel, None]) * inv[sel, None] + 1e-4)
            index += step[sel, a, None] * offset  # [m, K]
        visited = k < n_visited[sel, None]
        occupied = flat[np.where(visited, index, 0).astype(np.int32)]
        n_in[sel] = np.sum(occupied & visited, axis=1)
    label = np.where(n_in >= n_visited - 1, 0, np.where(n_in <= 7, 1, 2))
    ratio = n_in / n_visited
    return label, ratio, n_in, n_visited


def _pcl_round(x: np.ndarray) -> np.ndarray:
    """``pcl_round`` for non-negative values: ``floor(x + 0.5)`` as int64."""
    return np.floor(x + 0.5).astype(np.int64)


def _esf_triplets(rng: np.random.Generator, pts: np.ndarray, num_samples: int):
    """PCL's rejection sampling of point triplets, vectorised: distinct indices and a triangle
    whose squared area (Heron, grid units) exceeds 0.001.

    Returns ``(i1, i2, i3) [num_samples] int64`` and the squared areas ``[num_samples]``.
    """
    n = pts.shape[0]
    chosen, areas2, have = [], [], 0
    for _ in range(50):
        m = 2 * (num_samples - have) + 64
        idx = rng.integers(0, n, size=(m, 3))
        ok = (idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2])
        p1, p2, p3 = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
        a = np.linalg.norm(p2 - p1, axis=1)
        b = np.linalg.norm(p3 - p1, axis=1)
        c = np.linalg.norm(p2 - p3, axis=1)
        s = 0.5 * (a + b + c)
        area2 = s * (s - a) * (s - b) * (s - c)
        ok &= area2 > 0.001
        chosen.append(idx[ok])
        areas2.append(area2[ok])
        have += int(ok.sum())
        if have >= num_samples:
            break
    if have < num_samples:
        raise ValueError(
            f"esf: could only draw {have} of {num_samples} non-degenerate point triplets; the "
            "cloud is (nearly) collinear or has too few distinct points"
        )
    idx = np.concatenate(chosen)[:num_samples]
    return idx[:, 0], idx[:, 1], idx[:, 2], np.concatenate(areas2)[:num_samples]


def esf(points, *, seed: int = 0, num_samples: int = 20000) -> np.ndarray:
    """Ensemble of Shape Functions of a point cloud (PCL's ``ESFEstimation``), 640 bins.

    The cloud is centred on its centroid and scaled so that its farthest point lies at 32 grid
    units; every point marks its 3x3x3 voxel neighbourhood in a 64^3 occupancy grid. For
    ``num_samples`` random triplets of distinct points (non-degenerate triangles only) the three
    connecting lines are traced through the grid (3D Bresenham) and labelled *in* (all but at most
    one visited voxel occupied), *out* (at most 7 occupied) or *mixed*. Then, as in PCL:

    - D2: the three point distances, binned by ``round(d / max_d * 63)`` into in/out/mixed
      histograms; D2 ratio: the occupied fraction of every mixed line, ``round(ratio * 63)``.
    - A3: the three angles ``acos(|cos|)`` in ``[0, pi/2]``, ``round(angle / (pi/2) * 63)``, each
      weighted by the visited-voxel count of its opposite side / 32; the triangle is *out* if its
      lines cross <= 21 occupied voxels in all, *in* if fewer than 4 of their voxels are empty,
      *mixed* otherwise.
    - D3: ``sqrt(area)`` (PCL's ``sqrt(sqrt(heron))``), ``round(d3 / max_d3 * 63)``, with the
      triangle's in/out/mixed label.

    Bin layout (``ESF_LAYOUT``), 64 bins each, in PCL's order: ``a3_in, a3_out, a3_mix, d3_in,
    d3_out, d3_mix, d2_in, d2_out, d2_mix, d2_ratio``, multiplied by PCL's weights
    ``(0.5, 0.5, 0.5, 0.5, 0.5, 1, 0.5, 2, 2, 1)`` and normalised so the 640 values sum to 1.

    Differences from PCL: triplets come from ``numpy.random.default_rng(seed)`` (PCL: ``rand()``
    seeded with the clock); they are drawn in vectorised batches with the same rejection rules
    (distinct indices, squared area > 0.001 grid units^2), which keeps the distribution PCL samples
    from; ``|cos|`` is clipped to 1 before ``acos`` (PCL's "TODO: .dot gives nan's"); a cloud from
    which no non-degenerate triplets can be drawn raises a ValueError (PCL loops forever).

    Args:
      points: ``[N, 3]`` float, N >= 3, finite.
      seed: seed of the triplet sampler.
      num_samples: number of triplets (PCL: 20000).

    Returns:
      ``[640] float32``, non-negative, summing to 1.
    """
    pts = _check_points(points, "esf: points", 3)
    if num_samples < 1:
        raise ValueError(f"esf: num_samples must be >= 1, got {num_samples}")
    bins = ESF_BINS
    centred = pts - pts.mean(axis=0)
    radius = np.linalg.norm(centred, axis=1).max()
    if radius <= 0.0:
        raise ValueError("esf: all points coincide")
    local = centred * (ESF_GRID_HALF / radius)

    # voxelize9: every point's 3x3x3 neighbourhood is occupied.
    lut = np.zeros((ESF_GRID_SIZE,) * 3, bool)
    vox = _esf_voxel_index(local)
    lut[vox[:, 0], vox[:, 1], vox[:, 2]] = True
    lut = ndimage.binary_dilation(lut, structure=np.ones((3, 3, 3), bool))

    rng = np.random.default_rng(seed)
    i1, i2, i3, area2 = _esf_triplets(rng, local, num_samples)
    p1, p2, p3 = local[i1], local[i2], local[i3]

    # A3: angles at p1 (v21, v31), p3 (v23, v31), p2 (v23, v21) as in PCL.
    def unit(v):
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    v21, v31, v23 = unit(p2 - p1), unit(p3 - p1), unit(p2 - p3)

    def angle_bin(u, v):
        cos = np.minimum(np.abs(np.sum(u * v, axis=1)), 1.0)
        return _pcl_round(np.arccos(cos) / (0.5 * np.pi) * (bins - 1))

    th1, th2, th3 = angle_bin(v21, v31), angle_bin(v23, v31), angle_bin(v23, v21)

    # D2 and the line labels, lines 1->2, 1->3, 2->3 for every triplet.
    v1, v2, v3 = vox[i1], vox[i2], vox[i3]
    starts = np.concatenate([v1, v1, v2])
    ends = np.concatenate([v2, v3, v3])
    label, ratio, n_in, n_vis = _esf_trace_lines(lut, starts, ends)
    d2 = np.concatenate(
        [
            np.linalg.norm(p1 - p2, axis=1),
            np.linalg.norm(p1 - p3, axis=1),
            np.linalg.norm(p2 - p3, axis=1),
        ]
    )
    s = num_samples
    pcnt1, pcnt2, pcnt3 = n_vis[:s], n_vis[s : 2 * s], n_vis[2 * s :]
    vxl_sum = n_in[:s] + n_in[s : 2 * s] + n_in[2 * s :]
    p_cnt = pcnt1 + pcnt2 + pcnt3

    # Triangle label: 0 out, 1 in, 2 mixed (PCL's wt_d3 of 0, 1, ratio).
    tri = np.where(vxl_sum <= 21, 0, np.where(p_cnt - vxl_sum < 4, 1, 2))

    hist = np.zeros((10, bins))
    tri_row = {1: 0, 0: 1, 2: 2}  # in, out, mix rows of A3 (and +3 for D3)
    for t, row in tri_row.items():
        sel = tri == t
        for th, w in ((th1, pcnt3), (th2, pcnt1), (th3, pcnt2)):
            np.add.at(hist[row], th[sel], w[sel] / 32.0)
    d3 = np.sqrt(np.sqrt(area2))
    d3_bin = _pcl_round(d3 / d3.max() * (bins - 1))
    for t, row in tri_row.items():
        hist[3 + row] += np.bincount(d3_bin[tri == t], minlength=bins)[:bins]
    d2_bin = _pcl_round(d2 / d2.max() * (bins - 1))
    for lab, row in ((0, 6), (1, 7), (2, 8)):
        hist[row] += np.bincount(d2_bin[label == lab], minlength=bins)[:bins]
    ratio_bin = _pcl_round(ratio[label == 2] * (bins - 1))
    hist[9] += np.bincount(ratio_bin, minlength=bins)[:bins]

    hist *= _ESF_WEIGHTS[:, None]
    hist = hist.reshape(-1)
    return (hist / hist.sum()).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# VFH
# ---------------------------------------------------------------------------------------------


def _pair_features(p1, n1, p2, n2, dot=None):
    """PCL's ``computePairFeatures`` between one point/normal and many, vectorised.

    Args:
      p1, n1: ``[3]`` the reference point and normal (VFH: centroid and mean normal), or
        ``[N, 3]``: each point's own reference (with ``dot``).
      p2, n2: ``[N, 3]`` the other points and their normals.
      dot: ``dot(dp) -> [N]``, the products ``dp . n1`` (None: ``dp @ n1``, for ``[3]``
        references); a caller with per-point references passes how it takes them (their
        rounding depends on the product's shape).

    Returns:
      ``(f1, f2, f3, f4, valid)``, each ``[N]``: f1 in ``[-pi, pi]``, f2 and f3 in ``[-1, 1]``,
      f4 the distance; ``valid`` is False where PCL returns false (zero distance or a
      degenerate Darboux frame).
    """
    dp = p2 - p1
    f4 = np.linalg.norm(dp, axis=1)
    safe = np.where(f4 > 0, f4, 1.0)
    angle1 = (dp @ n1 if dot is None else dot(dp)) / safe
    angle2 = np.sum(n2 * dp, axis=1) / safe
    swap = np.arccos(np.clip(np.abs(angle1), 0, 1)) > np.arccos(np.clip(np.abs(angle2), 0, 1))
    u = np.where(swap[:, None], n2, n1)
    other = np.where(swap[:, None], n1, n2)
    dp = np.where(swap[:, None], -dp, dp)
    f3 = np.where(swap, -angle2, angle1)
    v = np.cross(dp, u)
    v_norm = np.linalg.norm(v, axis=1)
    valid = (f4 > 0) & (v_norm > 0)
    v = v / np.where(v_norm > 0, v_norm, 1.0)[:, None]
    w = np.cross(u, v)
    f2 = np.sum(v * other, axis=1)
    f1 = np.arctan2(np.sum(w * other, axis=1), np.sum(u * other, axis=1))
    return f1, f2, f3, f4, valid


def vfh(
    points,
    normals,
    *,
    viewpoint=None,
    orient_normals: bool = True,
    normalize_distances: bool = True,
) -> np.ndarray:
    """Viewpoint Feature Histogram of points with normals (PCL's ``VFHEstimation``), 308 bins.

    The extended FPFH part pairs the centroid ``c`` and the mean normal ``n_c`` with every point
    ``(p_i, n_i)`` through PCL's ``computePairFeatures`` (Darboux frame ``u = n_c``,
    ``v = (p_i - c) x u / |.|``, ``w = u x v``; the pair is swapped so the point whose normal is
    closer to the connecting line is the source): ``f1 = atan2(w.n_i, u.n_i)`` in ``[-pi, pi]``,
    ``f2 = v.n_i`` and ``f3 = u.(p_i - c)/|p_i - c|`` in ``[-1, 1]``, ``f4 = |p_i - c|``. The
    viewpoint part bins ``(n_i . d + 1) / 2`` for ``d`` the unit direction from the centroid to the
    viewpoint.

    Bin layout (``VFH_LAYOUT``): ``f1 [45], f2 [45], f3 [45], f4 [45], viewpoint [128]``; each of
    the five sub-histograms sums to ``VFH_HIST_SUM`` = 100 (PCL's ``normalize_bins``).
    Binning: f1 ``floor(45 (f1 + pi) / (2 pi))``; f2, f3 ``floor(45 (f + 1) / 2)``; f4
    ``floor(45 f4 / max_i |p_i - c|)``; viewpoint ``floor(128 (n.d + 1) / 2)``; all clipped to the
    valid range, as in PCL.

    Differences from PCL (1.x defaults), chosen so the descriptor is usable on closed meshes:

    - ``orient_normals`` (default True): each normal is first flipped to face the viewpoint, what
      PCL's ``NormalEstimation`` does to sensor normals before VFH. Outward normals of a closed
      surface average to zero, which would leave PCL's Darboux frame undefined.
    - The mean normal is scaled to unit length (PCL uses the raw average); if it vanishes, the
      viewpoint direction is used.
    - ``viewpoint=None`` (default) means a viewpoint infinitely far along +z, ``d = (0, 0, 1)``
      for every cloud; PCL's default is the point ``(0, 0, 0)``. Pass a ``[3]`` point for PCL's
      behaviour (it must differ from the centroid by more than 1e-6 cloud radii).
    - The f4 (distance) component is filled and normalised by the largest centroid distance
      (PCL: ``setFillSizeComponent(true)``, ``setNormalizeDistance(true)``), so VFH is scale
      invariant; with ``normalize_distances=False`` it uses PCL's ``round(100 f4)`` bins.
    - Sub-histograms are normalised by the number of valid pairs (PCL: ``100 / (N - 1)`` per
      pair, so its sums are ~100 rather than exactly 100). Input normals are scaled to unit length.

    Args:
      points: ``[N, 3]`` float, N >= 2, finite.
      normals: ``[N, 3]`` float, finite, non-zero.
      viewpoint: ``None`` or ``[3]`` float (see above).
      orient_normals: flip normals towards the viewpoint first.
      normalize_distances: f4 relative to the largest centroid distance.

    Returns:
      ``[308] float32``, non-negative, each sub-histogram summing to 100 (total 500); f1-f4 are
      all zero in the degenerate case where no point gives a valid pair (PCL skips those too).
    """
    pts = _check_points(points, "vfh: points", 2)
    nrm = np.asarray(normals)
    if nrm.shape != pts.shape:
        raise ValueError(f"vfh: normals must have the shape of points {pts.shape}, got {nrm.shape}")
    nrm = _check_points(nrm, "vfh: normals", 2)
    length = np.linalg.norm(nrm, axis=1)
    if np.any(length < 1e-12):
        raise ValueError(f"vfh: {int(np.sum(length < 1e-12))} normal(s) have zero length")
    nrm = nrm / length[:, None]

    centroid = pts.mean(axis=0)
    if viewpoint is None:
        d_vp = np.array([0.0, 0.0, 1.0])
        to_vp = np.broadcast_to(d_vp, pts.shape)
    else:
        vp = np.asarray(viewpoint, np.float64)
        if vp.shape != (3,) or not np.all(np.isfinite(vp)):
            raise ValueError(f"vfh: viewpoint must be a finite [3] point or None, got {vp}")
        d = vp - centroid
        scale = max(float(np.linalg.norm(pts - centroid, axis=1).max()), 1e-30)
        if np.linalg.norm(d) <= 1e-6 * scale:
            raise ValueError("vfh: the viewpoint coincides with the centroid")
        d_vp = d / np.linalg.norm(d)
        to_vp = vp - pts
    if orient_normals:
        nrm = np.where((np.sum(nrm * to_vp, axis=1) < 0)[:, None], -nrm, nrm)

    n_c = nrm.mean(axis=0)
    n_c_len = np.linalg.norm(n_c)
    n_c = n_c / n_c_len if n_c_len > 1e-6 else d_vp

    f1, f2, f3, f4, valid = _pair_features(centroid, n_c, pts, nrm)
    nf = VFH_BINS_F
    hist = np.zeros(VFH_DIM)
    if valid.any():
        idx = [
            np.floor(nf * (f1 + np.pi) / (2 * np.pi)),
            np.floor(nf * (f2 + 1.0) * 0.5),
            np.floor(nf * (f3 + 1.0) * 0.5),
        ]
        if normalize_distances:
            idx.append(np.floor(nf * f4 / f4.max()))
        else:
            idx.append(_pcl_round(f4 * 100))
        for k, ix in enumerate(idx):
            ix = np.clip(ix[valid], 0, nf - 1).astype(np.int64)
            hist[k * nf : (k + 1) * nf] = np.bincount(ix, minlength=nf) * VFH_HIST_SUM / valid.sum()
    alpha = (nrm @ d_vp + 1.0) * 0.5
    fi = np.clip(np.floor(alpha * VFH_BINS_VP), 0, VFH_BINS_VP - 1).astype(np.int64)
    hist[4 * nf :] = np.bincount(fi, minlength=VFH_BINS_VP) * VFH_HIST_SUM / pts.shape[0]
    return hist.astype(np.float32)


def smooth_vfh(hists: np.ndarray, sigma: float) -> np.ndarray:
    """``hists: [K, VFH_DIM]`` VFH histograms with each sub-histogram blurred by a gaussian of
    ``sigma`` bins (the viewpoint block by ``sigma * VFH_BINS_VP / VFH_BINS_F`` of its finer
    bins: the same angular width): ``[K, VFH_DIM] float32``. ``f1`` (an angle in
    ``[-pi, pi)``) wraps around; the others reflect at their ends, so every sub-histogram keeps
    its sum. A normal tilted by a few degrees then moves a part's histogram a little instead
    of to other bins altogether (a real stool's legs, tilted 4-9 degrees, were as far from
    every procedural leg as a seat from a leg). ``sigma <= 0``: the histograms unchanged."""
    x = np.asarray(hists, np.float64)
    if sigma <= 0:
        return x.astype(np.float32)
    out = np.empty_like(x)
    nf = VFH_BINS_F
    for k in range(4):
        block = slice(k * nf, (k + 1) * nf)
        mode = "wrap" if k == 0 else "reflect"
        out[:, block] = ndimage.gaussian_filter1d(x[:, block], sigma, axis=1, mode=mode)
    vp = slice(4 * nf, VFH_DIM)
    out[:, vp] = ndimage.gaussian_filter1d(
        x[:, vp], sigma * VFH_BINS_VP / nf, axis=1, mode="reflect"
    )
    return out.astype(np.float32)
