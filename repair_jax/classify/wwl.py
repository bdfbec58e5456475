"""Wasserstein Weisfeiler-Lehman (Togninalli et al. 2019) for graphs with continuous node
attributes, with an exact uniform-weight EMD (:func:`wasserstein_uniform`).

- :func:`continuous_wl_features`: the continuous WL node embeddings.
- :func:`wwl_distance_matrix`: exact WWL distances between two sets of graphs.
- :func:`wwl_kernel`: ``exp(-gamma D)`` of such distances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment, linprog
from scipy.spatial.distance import cdist

from repair_jax.classify.kernels import validate_graph, validate_graph_sets


def continuous_wl_features(graph, *, iterations: int = 3) -> np.ndarray:
    """Continuous WL embeddings of a graph's nodes (Togninalli et al. 2019, eq. 5).

    ``h^{k+1}(v) = 0.5 (h^k(v) + mean_{u in N(v)} h^k(u))``, ``h^0`` = the node features;
    an isolated node keeps ``h^k(v)`` (the reference code halves it instead).

    Args:
      graph: an ``AttributedGraph`` (or pair), ``n`` nodes with ``d``-d features.
      iterations: ``H >= 0``.

    Returns:
      ``[n, d (H + 1)] float64``, iterations ``0..H`` concatenated.
    """
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    g = validate_graph(graph)
    a = g.adjacency.astype(np.float64)
    deg = a.sum(axis=1)
    isolated = deg == 0
    avg = a / np.where(isolated, 1.0, deg)[:, None]
    avg[isolated, isolated] = 1.0  # mean over an empty neighbourhood := the node itself
    h = g.features
    out = [h]
    for _ in range(iterations):
        h = 0.5 * (h + avg @ h)
        out.append(h)
    return np.concatenate(out, axis=1)


def wasserstein_uniform(x: np.ndarray, y: np.ndarray, *, max_replicated: int = 2048) -> float:
    """Exact earth mover's distance between point sets with uniform weights, euclidean cost.

    ``min_P sum_{ij} P_ij |x_i - y_j|`` over ``P >= 0`` with row sums ``1/n`` and column sums
    ``1/m``. For ``n = m`` an optimal ``P`` is a permutation (Birkhoff), found by
    ``linear_sum_assignment``. Otherwise, scaled by ``L = lcm(n, m)`` the marginals are integers
    ``L/n`` and ``L/m``, the transport polytope has integer vertices, and replicating every point
    of ``x`` ``L/n`` times and of ``y`` ``L/m`` times gives an ``L x L`` assignment problem with the
    same optimum; beyond ``max_replicated`` it solves the LP with ``scipy.optimize.linprog``.

    Args:
      x: ``[n, d]``; y: ``[m, d]``.

    Returns:
      the distance (float).
    """
    n, m = x.shape[0], y.shape[0]
    cost = cdist(x, y)
    if n == m:
        r, c = linear_sum_assignment(cost)
        return float(cost[r, c].sum() / n)
    lcm = n * m // math.gcd(n, m)
    if lcm <= max_replicated:
        big = np.repeat(np.repeat(cost, lcm // n, axis=0), lcm // m, axis=1)
        r, c = linear_sum_assignment(big)
        return float(big[r, c].sum() / lcm)
    # P flattened row-major: row sums and column sums as equality constraints.
    a_eq = np.concatenate(
        [np.kron(np.eye(n), np.ones((1, m))), np.kron(np.ones((1, n)), np.eye(m))]
    )
    b_eq = np.concatenate([np.full(n, 1.0 / n), np.full(m, 1.0 / m)])
    res = linprog(cost.reshape(-1), A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    if not res.success:
        raise RuntimeError(f"wasserstein_uniform: linprog failed: {res.message}")
    return float(res.fun)


def wwl_distance_matrix(
    graphs_a: Sequence, graphs_b: Sequence | None = None, *, iterations: int = 3
) -> np.ndarray:
    """Wasserstein Weisfeiler-Lehman distances between graphs with continuous attributes.

    ``D(G, H)`` = :func:`wasserstein_uniform` between the :func:`continuous_wl_features` node
    sets of ``G`` and ``H`` (exact, euclidean ground cost, uniform node weights).

    Args:
      graphs_a: ``A`` graphs; graphs_b: ``B`` graphs or None for ``graphs_a``.
      iterations: WL iterations ``H``.

    Returns:
      ``[A, B] float64``, non-negative (symmetric with a zero diagonal when ``graphs_b`` is None).
    """
    ga, gb = validate_graph_sets(graphs_a, graphs_b)
    emb_a = [continuous_wl_features(g, iterations=iterations) for g in ga]
    if gb is None:
        out = np.zeros((len(ga), len(ga)))
        for i in range(len(ga)):
            for j in range(i + 1, len(ga)):
                out[i, j] = out[j, i] = wasserstein_uniform(emb_a[i], emb_a[j])
        return out
    emb_b = [continuous_wl_features(g, iterations=iterations) for g in gb]
    return np.array([[wasserstein_uniform(x, y) for y in emb_b] for x in emb_a])


def wwl_kernel(distances: np.ndarray, gamma: float) -> np.ndarray:
    """WWL kernel ``exp(-gamma D)`` of a distance matrix (not PSD in general; the paper uses
    it in an SVM all the same, as a Krein-space kernel).

    Args:
      distances: ``[A, B]`` non-negative finite; gamma: positive.

    Returns:
      ``[A, B] float64`` in ``(0, 1]``.
    """
    d = np.asarray(distances, np.float64)
    if not (np.isfinite(gamma) and gamma > 0):
        raise ValueError(f"gamma must be a positive finite number, got {gamma}")
    if d.ndim != 2 or not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError("distances must be a finite, non-negative [A, B] matrix")
    return np.exp(-gamma * d)
