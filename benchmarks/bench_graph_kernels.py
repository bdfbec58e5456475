"""Graph kernels: ours (repair_jax.classify.kernels, .wwl) against GraKeL on the same random graphs.

``python -m benchmarks.bench_graph_kernels [--graphs N] [--sp-graphs M] [--dim D]`` prints the
machine line, then the wall time of the full ``N x N`` kernel matrix (GraphHopper, gaussian node
kernel) and of the ``M x M`` shortest-path-attribute matrix (GraKeL's ``ShortestPathAttr`` is an
``O(n^4)`` Python loop per pair, hence the smaller default ``M``) for random connected graphs of
5-12 nodes with ``D``-d attributes, with GraKeL's time, ours, the ratio and the largest relative
difference between the two matrices. WWL has no continuous-attribute version in GraKeL, so only
ours is timed. GraKeL is skipped (and says so) when it is not installed. Default run: well under
2 minutes on a 2-core CPU.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from repair_jax.classify.kernels import (
    AttributedGraph,
    graphhopper_kernel,
    shortest_path_attr_kernel,
)
from repair_jax.classify.wwl import wwl_distance_matrix
from repair_jax.machine import machine_description


def random_graphs(count: int, dim: int, seed: int = 0) -> list[AttributedGraph]:
    """``count`` connected graphs of 5-12 nodes (random tree + extra edges, p = 0.2), ``[n, dim]``
    gaussian attributes."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n = int(rng.integers(5, 13))
        a = np.triu(rng.random((n, n)) < 0.2, 1)
        for v in range(1, n):
            a[int(rng.integers(0, v)), v] = True
        out.append(AttributedGraph(a | a.T, rng.standard_normal((n, dim))))
    return out


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def best_of(fn, repeats: int = 3):
    out, best = None, float("inf")
    for _ in range(repeats):
        out, t = timed(fn)
        best = min(best, t)
    return out, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graphs", type=int, default=200, help="graphs for GraphHopper and WWL")
    parser.add_argument("--sp-graphs", type=int, default=30, help="graphs for ShortestPathAttr")
    parser.add_argument("--dim", type=int, default=16, help="node attribute dimension")
    parser.add_argument("--gamma", type=float, default=0.05, help="gaussian node-kernel gamma")
    args = parser.parse_args()

    print("machine:", machine_description())
    graphs = random_graphs(args.graphs, args.dim)
    sp_graphs = graphs[: args.sp_graphs]
    gamma = args.gamma
    try:
        import grakel
    except ImportError:
        grakel = None
        print("grakel: not installed, timing ours only (pip install grakel)")

    def to_grakel(gs):
        return [[g.adjacency.astype(int), {i: x for i, x in enumerate(g.features)}] for g in gs]

    rows = []
    ours_gh, t_gh = best_of(lambda: graphhopper_kernel(graphs, gamma=gamma))
    ours_sp, t_sp = best_of(lambda: shortest_path_attr_kernel(sp_graphs, gamma=gamma))
    if grakel is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref_gh, g_gh = timed(
                lambda: grakel.GraphHopper(kernel_type=("gaussian", gamma)).fit_transform(
                    to_grakel(graphs)
                )
            )
            metric = lambda x, y: np.exp(-gamma * np.sum((x - y) ** 2))
            ref_sp, g_sp = timed(
                lambda: grakel.ShortestPathAttr(metric=metric).fit_transform(to_grakel(sp_graphs))
            )
        rows.append(("GraphHopper (gaussian)", len(graphs), g_gh, t_gh, ours_gh, ref_gh))
        rows.append(("ShortestPathAttr (gaussian)", len(sp_graphs), g_sp, t_sp, ours_sp, ref_sp))
    else:
        rows.append(("GraphHopper (gaussian)", len(graphs), None, t_gh, None, None))
        rows.append(("ShortestPathAttr (gaussian)", len(sp_graphs), None, t_sp, None, None))
    _, t_wwl = best_of(lambda: wwl_distance_matrix(graphs, iterations=3), repeats=1)
    rows.append(("WWL distances (H=3, exact)", len(graphs), None, t_wwl, None, None))

    print(f"random connected graphs, 5-12 nodes, {args.dim}-d attributes, full N x N matrices")
    header = ("kernel", "N", "GraKeL s", "ours s", "speed-up", "max rel diff")
    print("{:30s} {:>5s} {:>10s} {:>10s} {:>9s} {:>13s}".format(*header))
    for name, n, t_ref, t_ours, ours, ref in rows:
        if t_ref is None:
            print(f"{name:30s} {n:5d} {'-':>10s} {t_ours:10.4f} {'-':>9s} {'-':>13s}")
            continue
        rel = float(np.max(np.abs(ours - ref)) / np.max(np.abs(ref)))
        print(f"{name:30s} {n:5d} {t_ref:10.3f} {t_ours:10.4f} {t_ref / t_ours:8.1f}x {rel:13.2e}")


if __name__ == "__main__":
    main()
