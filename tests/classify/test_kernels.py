"""Graph kernels (classify.kernels) and WWL (classify.wwl): agreement with GraKeL, PSD, WWL
properties, path counts, bad input."""

import warnings

import numpy as np
import pytest

from repair_jax.classify.kernels import (
    AttributedGraph,
    graphhopper_kernel,
    graphhopper_path_matrix,
    node_density_weights,
    shortest_path_attr_kernel,
    shortest_path_counts,
    validate_graph,
)
from repair_jax.classify.wwl import (
    continuous_wl_features,
    wasserstein_uniform,
    wwl_distance_matrix,
    wwl_kernel,
)


def random_graph(rng, n, d=4, p=0.3, two_components=False):
    """A random graph built from spanning trees plus extra edges (no isolated nodes, which
    GraKeL's GraphHopper cannot take); optionally two components {0, 1, 2} and the rest."""
    a = np.triu(rng.random((n, n)) < p, 1)
    comps = [range(0, 3), range(3, n)] if two_components else [range(n)]
    for c in comps:
        for v in list(c)[1:]:
            a[int(rng.integers(c.start, v)), v] = True
    a = a | a.T
    if two_components:
        a[:3, 3:] = a[3:, :3] = False
    return AttributedGraph(a, rng.standard_normal((n, d)))


@pytest.fixture(scope="module")
def graphs():
    rng = np.random.default_rng(0)
    out = [random_graph(rng, int(rng.integers(2, 10))) for _ in range(10)]
    out += [random_graph(rng, int(rng.integers(6, 10)), two_components=True) for _ in range(4)]
    return out


def to_grakel(gs):
    return [
        [g.adjacency.astype(int), {i: g.features[i] for i in range(len(g.features))}] for g in gs
    ]


def test_graphhopper_matches_grakel(graphs):
    grakel = pytest.importorskip("grakel")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for gamma in (0.3, 1.0):
            ref = grakel.GraphHopper(kernel_type=("gaussian", gamma)).fit_transform(
                to_grakel(graphs)
            )
            ours = graphhopper_kernel(graphs, gamma=gamma)
            np.testing.assert_allclose(ours, ref, rtol=1e-6, atol=1e-9)
        ref = grakel.GraphHopper(kernel_type="linear").fit_transform(to_grakel(graphs))
    np.testing.assert_allclose(graphhopper_kernel(graphs, node_kernel="linear"), ref, rtol=1e-6)


def test_shortest_path_attr_matches_grakel(graphs):
    grakel = pytest.importorskip("grakel")
    gs = graphs[:8]
    gamma = 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_lin = grakel.ShortestPathAttr().fit_transform(to_grakel(gs))
        ref_rbf = grakel.ShortestPathAttr(
            metric=lambda x, y: np.exp(-gamma * np.sum((x - y) ** 2))
        ).fit_transform(to_grakel(gs))
    lin = shortest_path_attr_kernel(gs, node_kernel="linear")
    np.testing.assert_allclose(lin, ref_lin, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(shortest_path_attr_kernel(gs, gamma=gamma), ref_rbf, rtol=1e-6)


@pytest.mark.parametrize("kernel", [graphhopper_kernel, shortest_path_attr_kernel])
def test_kernel_matrix_symmetric_psd_and_cross_blocks(graphs, kernel):
    k = kernel(graphs, gamma=0.5)
    np.testing.assert_allclose(k, k.T, rtol=1e-12)
    eig = np.linalg.eigvalsh(k)
    assert eig.min() >= -1e-8 * eig.max()
    # a cross matrix is the off-diagonal block of the full matrix (different padding sizes)
    np.testing.assert_allclose(kernel(graphs[:5], graphs[5:], gamma=0.5), k[:5, 5:], rtol=1e-10)


def test_kernels_take_one_node_graphs(graphs):
    single = AttributedGraph(np.zeros((1, 1), bool), np.ones((1, 4)))
    gh = graphhopper_kernel([single], graphs[:3], gamma=0.5)
    # M of a single node is one 0-hop path: k = sum_w M_H[w, 0, 0] k_node = sum_w k_node(w)
    expected = [np.exp(-0.5 * np.sum((g.features - 1.0) ** 2, axis=1)).sum() for g in graphs[:3]]
    np.testing.assert_allclose(gh[0], expected, rtol=1e-10)
    # no pair of distinct nodes: the shortest-path kernel is zero
    np.testing.assert_array_equal(shortest_path_attr_kernel([single], graphs[:3]), 0.0)
    d = wwl_distance_matrix([single, single, graphs[0]])
    assert d[0, 1] == 0.0 and d[0, 2] > 0


def test_shortest_path_counts_on_a_four_cycle():
    a = np.zeros((4, 4), bool)
    for i in range(4):
        a[i, (i + 1) % 4] = a[(i + 1) % 4, i] = True
    dist, sigma = shortest_path_counts(a)
    assert dist[0, 2] == 2 and sigma[0, 2] == 2  # two ways round
    assert dist[0, 1] == 1 and sigma[0, 1] == 1
    np.testing.assert_array_equal(np.diag(sigma), 1)


def test_graphhopper_path_matrix_of_a_path_graph():
    a = np.zeros((3, 3), bool)
    a[0, 1] = a[1, 0] = a[1, 2] = a[2, 1] = True
    m = graphhopper_path_matrix(a)
    assert m.shape == (3, 3, 3)
    expected = np.zeros((3, 3, 3))
    expected[:, 0, 0] = 1  # one-node paths
    expected[0, 0, 1] = expected[0, 1, 1] = 1  # 0-1 and 1-0
    expected[2, 0, 1] = expected[2, 1, 1] = 1
    expected[1, 0, 1] = expected[1, 1, 1] = 2
    expected[0, 0, 2] = expected[0, 2, 2] = 1  # 0-1-2 and 2-1-0
    expected[2, 0, 2] = expected[2, 2, 2] = 1
    expected[1, 1, 2] = 2
    np.testing.assert_array_equal(m, expected)


def test_graphhopper_path_matrix_counts_every_node_of_every_path(graphs):
    for g in graphs:
        dist, sigma = shortest_path_counts(g.adjacency)
        conn = dist >= 0
        # each shortest path of b hops visits b + 1 nodes
        assert graphhopper_path_matrix(g.adjacency).sum() == pytest.approx(
            np.sum(sigma[conn] * (dist[conn] + 1))
        )


def test_wwl_isomorphic_graphs_have_zero_distance(graphs):
    rng = np.random.default_rng(1)
    g = graphs[2]
    p = rng.permutation(len(g.features))
    permuted = AttributedGraph(g.adjacency[p][:, p], g.features[p])
    d = wwl_distance_matrix([g, permuted] + graphs[3:6], iterations=2)
    np.testing.assert_allclose(d, d.T)
    np.testing.assert_array_equal(np.diag(d), 0.0)
    assert d[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(d[0, 2:] > 1e-3)
    # same features, different edges: distance appears only through the WL iterations
    rewired = AttributedGraph(~g.adjacency & ~np.eye(len(g.features), dtype=bool), g.features)
    d0 = wwl_distance_matrix([g], [rewired], iterations=0)
    d2 = wwl_distance_matrix([g], [rewired], iterations=2)
    assert d0[0, 0] == pytest.approx(0.0, abs=1e-12) and d2[0, 0] > 1e-3
    k = wwl_kernel(d, gamma=0.5)
    np.testing.assert_allclose(k, np.exp(-0.5 * d))


def test_continuous_wl_on_a_path():
    a = np.zeros((3, 3), bool)
    a[0, 1] = a[1, 0] = a[1, 2] = a[2, 1] = True
    x = np.array([[0.0], [2.0], [4.0]])
    h = continuous_wl_features(AttributedGraph(a, x), iterations=1)
    # h1 = 0.5 (h0 + neighbour mean): node 0: 0.5 (0 + 2); node 1: 0.5 (2 + 2); node 2: 0.5 (4 + 2)
    np.testing.assert_allclose(h, [[0.0, 1.0], [2.0, 2.0], [4.0, 3.0]])


@pytest.mark.parametrize("n,m", [(4, 4), (5, 7), (12, 11), (1, 6)])
def test_wasserstein_uniform_replicated_assignment_equals_lp(n, m):
    rng = np.random.default_rng(n * 100 + m)
    x, y = rng.standard_normal((n, 3)), rng.standard_normal((m, 3))
    exact = wasserstein_uniform(x, y)
    lp = wasserstein_uniform(x, y, max_replicated=0)
    assert exact == pytest.approx(lp, rel=1e-9)
    # bounded below by the distance of the means (Jensen) and above by the mean pairwise cost
    assert np.linalg.norm(x.mean(0) - y.mean(0)) - 1e-12 <= exact
    assert exact <= np.mean(np.linalg.norm(x[:, None] - y[None], axis=-1)) + 1e-12


def test_validate_graph_errors():
    good = AttributedGraph(np.array([[0, 1], [1, 0]], bool), np.zeros((2, 3)))
    assert validate_graph(good, min_nodes=2).features.dtype == np.float64
    with pytest.raises(ValueError, match="square"):
        validate_graph((np.zeros((2, 3), bool), np.zeros((2, 3))))
    with pytest.raises(ValueError, match="symmetric"):
        validate_graph((np.array([[0, 1], [0, 0]], bool), np.zeros((2, 3))))
    with pytest.raises(ValueError, match="self-loops"):
        validate_graph((np.eye(2, dtype=bool), np.zeros((2, 3))))
    with pytest.raises(ValueError, match="NaN"):
        validate_graph((good.adjacency, np.array([[0.0, np.nan, 0.0], [0.0, 0.0, 0.0]])))
    with pytest.raises(ValueError, match=r"\[n=2, d\]"):
        validate_graph((good.adjacency, np.zeros((3, 3))))
    with pytest.raises(ValueError, match="at least 2"):
        validate_graph((np.zeros((1, 1), bool), np.zeros((1, 3))), min_nodes=2)
    with pytest.raises(ValueError, match="0/1"):
        validate_graph((np.array([[0, 2], [2, 0]]), np.zeros((2, 3))))


def test_kernel_input_errors(graphs):
    nan_graph = AttributedGraph(graphs[0].adjacency, np.full_like(graphs[0].features, np.nan))
    for fn in (graphhopper_kernel, shortest_path_attr_kernel, wwl_distance_matrix):
        with pytest.raises(ValueError, match=r"graphs_a\[1\].*NaN"):
            fn([graphs[1], nan_graph])
        with pytest.raises(ValueError, match="empty"):
            fn([])
        other_dim = AttributedGraph(graphs[0].adjacency, np.zeros((len(graphs[0].features), 2)))
        with pytest.raises(ValueError, match="-d features"):
            fn(graphs[:2], [other_dim])
    with pytest.raises(ValueError, match="node_kernel"):
        graphhopper_kernel(graphs, node_kernel="bridge")
    with pytest.raises(ValueError, match="gamma"):
        shortest_path_attr_kernel(graphs, gamma=0.0)
    with pytest.raises(ValueError, match="non-negative"):
        wwl_kernel(-np.ones((2, 2)), gamma=1.0)


@pytest.mark.parametrize("kernel", [graphhopper_kernel, shortest_path_attr_kernel])
def test_by_length_slices_sum_to_the_kernel_and_max_hops_truncates(graphs, kernel):
    plain = kernel(graphs, gamma=0.5)
    by_len = kernel(graphs, gamma=0.5, by_length=True)
    np.testing.assert_allclose(by_len.sum(-1), plain, rtol=1e-10)
    for b in range(by_len.shape[-1]):
        eig = np.linalg.eigvalsh(by_len[..., b])
        assert eig.min() >= -1e-8 * max(eig.max(), 1e-12)
    assert by_len[..., -1].max() > 0  # the longest length is present (no empty slices)
    np.testing.assert_allclose(kernel(graphs, gamma=0.5, max_hops=None), plain)
    # GraphHopper slices are hop counts 0, 1, ...; shortest-path slices 1, 2, ...
    first = 0 if kernel is graphhopper_kernel else 1
    for h in (1, 2):
        np.testing.assert_allclose(
            kernel(graphs, gamma=0.5, max_hops=h), by_len[..., : h + 1 - first].sum(-1), rtol=1e-10
        )
    # cross matrices with truncation agree with the full matrix's block
    np.testing.assert_allclose(
        kernel(graphs[:4], graphs[4:], gamma=0.5, max_hops=1),
        kernel(graphs, gamma=0.5, max_hops=1)[:4, 4:],
        rtol=1e-10,
    )


def test_one_hop_shortest_path_kernel_is_the_edge_kernel(graphs):
    gamma = 0.3
    gs = graphs[:5]

    def k_node(x, y):
        return np.exp(-gamma * np.sum((x - y) ** 2))

    ours = shortest_path_attr_kernel(gs, gamma=gamma, max_hops=1)
    for a in range(len(gs)):
        for b in range(len(gs)):
            ea = np.argwhere(gs[a].adjacency)  # ordered edges
            eb = np.argwhere(gs[b].adjacency)
            fa, fb = gs[a].features, gs[b].features
            ref = sum(k_node(fa[i], fb[k]) * k_node(fa[j], fb[m]) for i, j in ea for k, m in eb)
            assert ours[a, b] == pytest.approx(ref, rel=1e-9)


def _star(k, hub, leaf):
    """A hub joined to ``k`` leaves with identical features (a mug with ``k`` handles)."""
    a = np.zeros((k + 1, k + 1), bool)
    a[0, 1:] = a[1:, 0] = True
    return AttributedGraph(a, np.array([hub] + [leaf] * k, np.float64))


def _cosine(k):
    d = np.sqrt(np.diag(k))
    return k / d[:, None] / d[None]


@pytest.mark.parametrize("kernel", [graphhopper_kernel, shortest_path_attr_kernel])
def test_redundant_leaves_keep_one_hop_kernels_similar(kernel):
    """The OOD failure in miniature: with all paths, a star with many identical leaves is
    dominated by its quadratically many leaf-hub-leaf paths, which a 2-node graph does not have,
    so their normalised kernel collapses; over paths of at most one hop it stays high."""
    hub, leaf = np.zeros(3), np.array([10.0, 0.0, 0.0])  # node kernel between them ~ 0
    gs = [_star(1, hub, leaf), _star(8, hub, leaf)]
    full = _cosine(kernel(gs, gamma=1.0))[0, 1]
    local = _cosine(kernel(gs, gamma=1.0, max_hops=1))[0, 1]
    assert full < 0.35
    assert local > 0.85
    assert _cosine(kernel([_star(1, hub, leaf), _star(2, hub, leaf)], gamma=1.0))[0, 1] > full


def test_density_weights_make_copies_count_once():
    hub, leaf = np.zeros(3), np.array([10.0, 0.0, 0.0])
    w = node_density_weights(_star(4, hub, leaf), gamma=1.0)
    np.testing.assert_allclose(w, [1.0, 0.25, 0.25, 0.25, 0.25])
    stars = [_star(k, hub, leaf) for k in (1, 3, 7)]
    # edge kernel: k (hub, leaf) edge pairs each of weight 1/k -> independent of k
    sp = shortest_path_attr_kernel(stars, gamma=1.0, max_hops=1, node_weighting="density")
    np.testing.assert_allclose(sp, sp[0, 0], rtol=1e-9)
    uniform = shortest_path_attr_kernel(stars, gamma=1.0, max_hops=1)
    assert uniform[2, 2] > 40 * uniform[0, 0]  # 7^2 times without the weights
    # weighted kernels stay PSD on random graphs (weights depend on the graph alone)
    rng = np.random.default_rng(5)
    gs = [random_graph(rng, int(rng.integers(2, 9))) for _ in range(8)]
    for fn in (graphhopper_kernel, shortest_path_attr_kernel):
        k = fn(gs, gamma=0.5, node_weighting="density")
        eig = np.linalg.eigvalsh(k)
        assert eig.min() >= -1e-8 * eig.max()
        cross = fn(gs[:3], gs[3:], gamma=0.5, node_weighting="density")
        np.testing.assert_allclose(cross, k[:3, 3:])


def test_kernel_variant_errors(graphs):
    with pytest.raises(ValueError, match="max_hops"):
        graphhopper_kernel(graphs, max_hops=-1)
    with pytest.raises(ValueError, match="max_hops"):
        graphhopper_kernel(graphs, max_hops=1.5)
    with pytest.raises(ValueError, match="max_hops >= 1"):
        shortest_path_attr_kernel(graphs, max_hops=0)
    with pytest.raises(ValueError, match="node_weighting"):
        shortest_path_attr_kernel(graphs, node_weighting="idf")
    with pytest.raises(ValueError, match="gaussian"):
        graphhopper_kernel(graphs, node_kernel="linear", node_weighting="density")
    with pytest.raises(ValueError, match="gamma"):
        node_density_weights(graphs[0], gamma=-1.0)
