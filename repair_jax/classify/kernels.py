"""Graph kernels for graphs with continuous node attributes (part graphs), vectorised numpy.

- :class:`AttributedGraph` and :func:`validate_graph`: the graph type and its checks.
- :func:`graphhopper_kernel`: GraphHopper (Feragen et al. 2013), GraKeL's ``GraphHopper``.
- :func:`shortest_path_attr_kernel`: shortest-path kernel on attributes (Borgwardt & Kriegel
  2005), GraKeL's ``ShortestPathAttr``.
- :func:`median_sq_distance`: the scale of the gaussian node kernels' gammas.

Wasserstein Weisfeiler-Lehman is in :mod:`repair_jax.classify.wwl`.

Graphs are undirected and unweighted (path length = number of hops). The GraphHopper and
shortest-path kernels of a whole set are computed at once: every graph is padded on the host to
the set's largest node count (padded nodes carry zero path counts, so they add nothing) and the
sums over node pairs become matrix products over all graphs of a block, which is where the speed
over GraKeL's per-pair Python loops comes from.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np


class AttributedGraph(NamedTuple):
    """An undirected graph with continuous node attributes.

    Fields:
      adjacency: ``[n, n] bool``, symmetric, no self-loops.
      features: ``[n, d] float``, finite.
    """

    adjacency: np.ndarray
    features: np.ndarray


def validate_graph(graph, *, min_nodes: int = 1) -> AttributedGraph:
    """Checks a graph and returns it as ``AttributedGraph(bool [n, n], float64 [n, d])``.

    Args:
      graph: an ``AttributedGraph`` or an ``(adjacency, features)`` pair.
      min_nodes: the smallest node count accepted (kernels accept 1; classification of part
        graphs asks for 2, a one-node "graph" being a single part).

    Raises:
      ValueError: naming the problem (shape, asymmetry, self-loops, NaN/inf features, too few
        nodes).
    """
    try:
        adjacency, features = graph
    except (TypeError, ValueError):
        raise ValueError(
            "a graph must be an AttributedGraph or an (adjacency, features) pair"
        ) from None
    adj = np.asarray(adjacency)
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1]:
        raise ValueError(f"adjacency must be a square [n, n] matrix, got shape {adj.shape}")
    n = adj.shape[0]
    if n < max(min_nodes, 1):
        raise ValueError(f"the graph has {n} node(s); at least {max(min_nodes, 1)} are needed")
    if adj.dtype != bool:
        if not np.issubdtype(adj.dtype, np.number) or not np.all(np.isin(adj, (0, 1))):
            raise ValueError("adjacency must be boolean or 0/1 (unweighted graphs)")
        adj = adj.astype(bool)
    if not np.array_equal(adj, adj.T):
        raise ValueError("adjacency must be symmetric (undirected graphs)")
    if adj.diagonal().any():
        raise ValueError("adjacency has self-loops (non-zero diagonal)")
    feats = np.asarray(features)
    if feats.ndim != 2 or feats.shape[0] != n:
        raise ValueError(f"features must have shape [n={n}, d], got {feats.shape}")
    if feats.shape[1] < 1:
        raise ValueError("features must have at least one column")
    if not np.issubdtype(feats.dtype, np.number):
        raise ValueError(f"features must be numeric, got dtype {feats.dtype}")
    feats = feats.astype(np.float64)
    if not np.all(np.isfinite(feats)):
        bad = int(np.sum(~np.all(np.isfinite(feats), axis=1)))
        raise ValueError(f"features of {bad} node(s) contain NaN or inf")
    return AttributedGraph(adj, feats)


def _validate_set(graphs, name: str, dim: int | None = None) -> list[AttributedGraph]:
    if isinstance(graphs, AttributedGraph) or not isinstance(graphs, Sequence):
        raise ValueError(f"{name} must be a sequence of graphs")
    if len(graphs) == 0:
        raise ValueError(f"{name} is empty")
    out = []
    for i, g in enumerate(graphs):
        try:
            g = validate_graph(g)
        except ValueError as err:
            raise ValueError(f"{name}[{i}]: {err}") from None
        if dim is None:
            dim = g.features.shape[1]
        elif g.features.shape[1] != dim:
            raise ValueError(
                f"{name}[{i}] has {g.features.shape[1]}-d features, the others {dim}-d"
            )
        out.append(g)
    return out


def validate_graph_sets(graphs_a, graphs_b):
    """Both sets validated (:func:`validate_graph`; ``graphs_b`` None stays None), their features
    of one width: ``(list of AttributedGraph, list or None)``."""
    a = _validate_set(graphs_a, "graphs_a")
    if graphs_b is None:
        return a, None
    return a, _validate_set(graphs_b, "graphs_b", a[0].features.shape[1])


# ---------------------------------------------------------------------------------------------
# Shortest paths
# ---------------------------------------------------------------------------------------------


def shortest_path_counts(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hop distances and numbers of shortest paths between all node pairs.

    Uses walk counts: the number of walks of length ``dist(s, t)`` from ``s`` to ``t`` equals the
    number of shortest ``s``-``t`` paths.

    Args:
      adjacency: ``[n, n] bool``.

    Returns:
      ``(dist [n, n] int64, sigma [n, n] float64)``; ``dist = -1`` and ``sigma = 0`` between
      disconnected nodes, ``dist = 0`` and ``sigma = 1`` on the diagonal.
    """
    n = adjacency.shape[0]
    a = adjacency.astype(np.float64)
    dist = np.full((n, n), -1, np.int64)
    sigma = np.zeros((n, n))
    walks = np.eye(n)
    for k in range(n):
        new = (walks > 0) & (dist < 0)
        dist[new] = k
        sigma[new] = walks[new]
        if (dist >= 0).all():
            break
        walks = walks @ a
    return dist, sigma


def _pad(graphs: list[AttributedGraph], n_max: int) -> np.ndarray:
    """Node features padded with zeros: ``[G, n_max, d] float64``."""
    out = np.zeros((len(graphs), n_max, graphs[0].features.shape[1]))
    for i, g in enumerate(graphs):
        out[i, : g.features.shape[0]] = g.features
    return out


def _node_kernel(x: np.ndarray, y: np.ndarray, node_kernel: str, gamma: float) -> np.ndarray:
    """``x: [P, d]``, ``y: [Q, d]`` -> ``[P, Q]`` linear ``x.y`` or gaussian
    ``exp(-gamma |x - y|^2)``."""
    dot = x @ y.T
    if node_kernel == "linear":
        return dot
    sq = np.sum(x * x, axis=1)[:, None] + np.sum(y * y, axis=1)[None, :] - 2.0 * dot
    return np.exp(-gamma * np.maximum(sq, 0.0))


def _check_node_kernel(node_kernel: str, gamma: float) -> None:
    if node_kernel not in ("gaussian", "linear"):
        raise ValueError(f"node_kernel must be 'gaussian' or 'linear', got {node_kernel!r}")
    if not (np.isfinite(gamma) and gamma > 0):
        raise ValueError(f"gamma must be a positive finite number, got {gamma}")


def _check_variant(max_hops: int | None, node_weighting: str, node_kernel: str) -> None:
    if max_hops is not None and (int(max_hops) != max_hops or max_hops < 0):
        raise ValueError(f"max_hops must be None or a non-negative integer, got {max_hops!r}")
    if node_weighting not in ("uniform", "density"):
        raise ValueError(f"node_weighting must be 'uniform' or 'density', got {node_weighting!r}")
    if node_weighting == "density" and node_kernel != "gaussian":
        raise ValueError("node_weighting='density' needs the gaussian node kernel")


def node_density_weights(graph, gamma: float) -> np.ndarray:
    """Duplicate-discounting node weights of one graph, ``w_v = 1 / sum_{u in G} exp(-gamma
    |x_v - x_u|^2)``: ``[n] float64`` in ``(0, 1]``.

    The sum is the number of nodes of the graph that look like ``v`` (1 for a unique node), so a
    part that occurs ``r`` times as exact copies carries total weight 1, as a single part does:
    with these weights the R-convolution sums over nodes compare *which* kinds of parts (and
    paths between them) a graph has rather than how many copies (burstiness normalisation, the
    kernel counterpart of the graph network's max pooling). The weights depend on the graph
    alone, so a kernel weighted by them stays PSD.
    """
    g = validate_graph(graph)
    if not (np.isfinite(gamma) and gamma > 0):
        raise ValueError(f"gamma must be a positive finite number, got {gamma}")
    return 1.0 / _node_kernel(g.features, g.features, "gaussian", gamma).sum(axis=1)


def _weights(graphs: list[AttributedGraph], node_weighting: str, gamma: float, n_max: int):
    """``[G, n_max]`` node weights (zero on padding)."""
    out = np.zeros((len(graphs), n_max))
    for i, g in enumerate(graphs):
        n = g.features.shape[0]
        out[i, :n] = 1.0 if node_weighting == "uniform" else node_density_weights(g, gamma)
    return out


def _blocks(n_rows: int, per_row: int, budget: int = 1 << 23):
    """Row slices whose ``rows * per_row`` stays under ``budget`` elements."""
    step = max(1, budget // max(per_row, 1))
    return [slice(i, min(i + step, n_rows)) for i in range(0, n_rows, step)]


# ---------------------------------------------------------------------------------------------
# GraphHopper
# ---------------------------------------------------------------------------------------------


def graphhopper_path_matrix(adjacency: np.ndarray) -> np.ndarray:
    """GraphHopper's ``M`` matrices of one graph (Feragen et al. 2013).

    ``M[v, a, b]`` counts the shortest paths (over all ordered endpoint pairs ``(s, t)``,
    including the one-node paths ``s = t``, each of the ``sigma(s, t)`` shortest paths counted)
    that have ``b`` hops and visit ``v`` as their ``a``-th node (``a = 0`` is ``s``):
    ``sum_{s,t} sigma(s,v) sigma(v,t) [d(s,v) = a] [d(s,v) + d(v,t) = d(s,t) = b]``.

    Args:
      adjacency: ``[n, n] bool``.

    Returns:
      ``[n, delta, delta] float64`` with ``delta`` = the largest finite hop distance + 1.
    """
    dist, sigma = shortest_path_counts(adjacency)
    n = dist.shape[0]
    delta = int(dist.max()) + 1
    # s, v, t over all triples: v lies on a shortest s-t path iff d(s,v) + d(v,t) = d(s,t).
    d_sv = dist[:, :, None]
    d_vt = dist[None, :, :]
    d_st = dist[:, None, :]
    on_path = (d_sv >= 0) & (d_vt >= 0) & (d_sv + d_vt == d_st)
    count = sigma[:, :, None] * sigma[None, :, :]
    s, v, t = np.nonzero(on_path)
    m = np.zeros((n, delta, delta))
    np.add.at(m, (v, dist[s, v], dist[s, t]), count[s, v, t])
    return m


def graphhopper_kernel(
    graphs_a: Sequence,
    graphs_b: Sequence | None = None,
    *,
    node_kernel: str = "gaussian",
    gamma: float = 1.0,
    by_length: bool = False,
    max_hops: int | None = None,
    node_weighting: str = "uniform",
) -> np.ndarray:
    """GraphHopper kernel matrix, ``k(G, H) = sum_{v in G, w in H} <M_G[v], M_H[w]> k_node(v, w)``.

    ``M`` is :func:`graphhopper_path_matrix` (zero-padded to a common ``delta``, which leaves the
    inner products unchanged); ``k_node`` is ``exp(-gamma |x_v - x_w|^2)`` ("gaussian") or
    ``x_v . x_w`` ("linear"). Equals GraKeL's ``GraphHopper(kernel_type=("gaussian", gamma))``
    (resp. ``"linear"``) without normalisation.

    Args:
      graphs_a: ``A`` graphs (``AttributedGraph`` or ``(adjacency, features)`` pairs).
      graphs_b: ``B`` graphs with the same feature dimension, or None for ``graphs_a``.
      node_kernel: "gaussian" or "linear".
      gamma: gaussian node-kernel width.
      by_length: also resolve the sum by path length: return ``[A, B, delta]`` whose slice
        ``[..., b]`` is the kernel over the paths of exactly ``b`` hops only (``M[:, :, b]``),
        ``delta`` = the largest hop distance of either set + 1; its sum over the last axis is
        the plain kernel.
      max_hops: None (GraKeL's kernel): all shortest paths; an integer ``h``: only the paths of
        at most ``h`` hops (``M[:, :h + 1, :h + 1]``; ``h = 1``: every node with its incident
        edges), a kernel on local substructures whose feature space does not grow new path
        lengths when parts are repeated around a hub.
      node_weighting: "uniform" (GraKeL) or "density": node ``v``'s ``M_v`` scaled by
        :func:`node_density_weights` (gaussian node kernel only).

    Returns:
      ``[A, B] float64`` (symmetric PSD when ``graphs_b`` is None), or ``[A, B, delta]`` (every
      slice symmetric PSD) with ``by_length``.
    """
    _check_node_kernel(node_kernel, gamma)
    _check_variant(max_hops, node_weighting, node_kernel)
    ga, gb = validate_graph_sets(graphs_a, graphs_b)
    ms_a = [graphhopper_path_matrix(g.adjacency) for g in ga]
    ms_b = ms_a if gb is None else [graphhopper_path_matrix(g.adjacency) for g in gb]
    gb = ga if gb is None else gb
    n_max = max(g.features.shape[0] for g in ga + gb)
    delta = max(m.shape[1] for m in ms_a + ms_b)
    if max_hops is not None:
        delta = min(delta, int(max_hops) + 1)

    def stack(ms, graphs):
        out = np.zeros((len(ms), n_max, delta, delta))
        for i, m in enumerate(ms):
            d = min(delta, m.shape[1])
            out[i, : m.shape[0], :d, :d] = m[:, :d, :d]
        out *= _weights(graphs, node_weighting, gamma, n_max)[:, :, None, None]
        return out.reshape(len(ms) * n_max, delta, delta)

    m_a, m_b = stack(ms_a, ga), stack(ms_b, gb)
    x_a = _pad(ga, n_max).reshape(len(ga) * n_max, -1)
    x_b = _pad(gb, n_max).reshape(len(gb) * n_max, -1)
    n_out = delta if by_length else 1
    out = np.empty((len(ga), len(gb), n_out))
    # [(g v), a, b] -> per length b: [(g v), a] (by_length) or all at once: [(g v), (a b)]
    if by_length:
        parts_a = [m_a[:, :, b] for b in range(delta)]
        parts_b = [m_b[:, :, b] for b in range(delta)]
    else:
        parts_a, parts_b = [m_a.reshape(len(m_a), -1)], [m_b.reshape(len(m_b), -1)]
    for rows in _blocks(len(ga), n_max * n_max * len(gb)):
        r = slice(rows.start * n_max, rows.stop * n_max)
        k_node = _node_kernel(x_a[r], x_b, node_kernel, gamma)
        for b, (pa, pb) in enumerate(zip(parts_a, parts_b, strict=True)):
            prod = (pa[r] @ pb.T) * k_node
            out[rows, :, b] = prod.reshape(rows.stop - rows.start, n_max, len(gb), n_max).sum(
                axis=(1, 3)
            )
    return out if by_length else out[:, :, 0]


# ---------------------------------------------------------------------------------------------
# Shortest-path kernel on attributes
# ---------------------------------------------------------------------------------------------


def shortest_path_attr_kernel(
    graphs_a: Sequence,
    graphs_b: Sequence | None = None,
    *,
    node_kernel: str = "gaussian",
    gamma: float = 1.0,
    by_length: bool = False,
    max_hops: int | None = None,
    node_weighting: str = "uniform",
) -> np.ndarray:
    """Shortest-path kernel on node attributes (GraKeL's ``ShortestPathAttr``).

    ``k(G, H) = sum_{(i, j), (k, m)} [d_G(i, j) = d_H(k, m)] k_node(i, k) k_node(j, m)`` over
    ordered pairs of distinct, connected nodes ``i != j`` of ``G`` and ``k != m`` of ``H``
    (shortest-path lengths in hops compared by a delta kernel). Computed per length ``l`` as
    ``sum_{i,j,k,m} S_l[i, j] T_l[k, m] K[i, k] K[j, m]`` with one-hot length matrices
    ``S_l, T_l`` and the node-kernel matrix ``K``, i.e. ``O(L n^3)`` products per pair instead
    of GraKeL's ``O(n^4)`` Python loop.

    ``node_kernel="linear"`` (``x . y``) is GraKeL's default ``metric=np.dot``; "gaussian"
    (``exp(-gamma |x - y|^2)``) matches GraKeL with that metric passed in.

    Args:
      graphs_a: ``A`` graphs; graphs_b: ``B`` graphs or None for ``graphs_a``.
      node_kernel: "gaussian" or "linear"; gamma: gaussian width.
      by_length: return ``[A, B, L]`` whose slice ``[..., l - 1]`` is the sum over node pairs
        ``l`` hops apart only (``L`` = the largest hop distance of either set); its sum over the
        last axis is the plain kernel.
      max_hops: None (GraKeL's kernel): node pairs at any distance; an integer ``h >= 1``: only
        pairs at most ``h`` hops apart (``h = 1``: the edges).
      node_weighting: "uniform" (GraKeL) or "density": the pair ``(i, j)`` weighted by
        ``w_i w_j`` (:func:`node_density_weights`; gaussian node kernel only).

    Returns:
      ``[A, B] float64`` (symmetric PSD when ``graphs_b`` is None), or ``[A, B, L]`` (every
      slice symmetric PSD) with ``by_length``.
    """
    _check_node_kernel(node_kernel, gamma)
    _check_variant(max_hops, node_weighting, node_kernel)
    if max_hops is not None and max_hops < 1:
        raise ValueError("the shortest-path kernel needs max_hops >= 1 (pairs of distinct nodes)")
    ga, gb = validate_graph_sets(graphs_a, graphs_b)
    dists_a = [shortest_path_counts(g.adjacency)[0] for g in ga]
    dists_b = dists_a if gb is None else [shortest_path_counts(g.adjacency)[0] for g in gb]
    gb = ga if gb is None else gb
    n = max(g.features.shape[0] for g in ga + gb)
    n_len = max(1, max(int(d.max()) for d in dists_a + dists_b))
    if max_hops is not None:
        n_len = min(n_len, int(max_hops))

    def one_hot(dists, graphs):
        out = np.zeros((len(dists), n_len, n, n))
        w = _weights(graphs, node_weighting, gamma, n)
        for i, d in enumerate(dists):
            gi, gj = np.nonzero((d > 0) & (d <= n_len))
            out[i, d[gi, gj] - 1, gi, gj] = w[i, gi] * w[i, gj]
        return out

    s_a, s_b = one_hot(dists_a, ga), one_hot(dists_b, gb)  # [G, L, n, n], symmetric in the last two
    x_a = _pad(ga, n).reshape(len(ga) * n, -1)
    x_b = _pad(gb, n).reshape(len(gb) * n, -1)
    nb = len(gb)
    out = np.empty((len(ga), nb, n_len))
    for rows in _blocks(len(ga), n_len * n * n * nb):
        g = rows.stop - rows.start
        k = _node_kernel(x_a[rows.start * n : rows.stop * n], x_b, node_kernel, gamma)
        k = k.reshape(g, n, nb, n)  # K[g, i, h, k]
        # left[g, l, j, h, k] = sum_i S_g[l, i, j] K[g, i, h, k]
        left = s_a[rows] @ k.reshape(g, 1, n, nb * n)  # S symmetric: S^T = S
        left = left.reshape(g, n_len, n, nb, n)
        # right[g, l, j, h, k] = sum_m T_h[l, k, m] K[g, j, h, m]
        kt = k.transpose(2, 0, 1, 3).reshape(nb, 1, g * n, n)  # [h, 1, (g j), m]
        right = (kt @ s_b).reshape(nb, n_len, g, n, n)  # T symmetric -> [h, l, g, j, k]
        out[rows] = np.einsum("gljhk,hlgjk->ghl", left, right, optimize=True)
    return out if by_length else out.sum(axis=2)


def median_sq_distance(x: np.ndarray, max_rows: int = 2000, seed: int = 0) -> float:
    """Median squared euclidean distance between distinct rows of ``x: [n, d]`` (a subsample
    of ``max_rows`` rows); the scale of RBF/gaussian gammas (``gamma = factor / median``)."""
    x = np.asarray(x, np.float64)
    if len(x) < 2:
        raise ValueError("median_sq_distance needs at least 2 rows")
    if len(x) > max_rows:
        x = x[np.random.default_rng(seed).choice(len(x), max_rows, replace=False)]
    sq = np.sum(x * x, 1)
    d = np.maximum(sq[:, None] + sq[None] - 2 * x @ x.T, 0.0)[np.triu_indices(len(x), 1)]
    med = float(np.median(d))
    return med if med > 0 else float(np.mean(d)) or 1.0


def rbf_kernel(x: np.ndarray, y: np.ndarray, gamma: float) -> np.ndarray:
    """``exp(-gamma |x_i - y_j|^2)``, ``x: [A, d]``, ``y: [B, d]`` -> ``[A, B] float64``: the
    gaussian node kernel of the graph kernels, here for whole-object vectors (the global SVM)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    return _node_kernel(x, y, "gaussian", gamma)
