"""Part graphs (classify.graphs), precomputed-kernel SVMs with CV (classify.svm), the part-graph
network (classify.graph_network, nn.classifier), and bad input."""

import numpy as np
import pytest
import trimesh

from repair_jax import classify, parts
from repair_jax.classify import kernels as graph_kernels
from repair_jax.classify import wwl
from repair_jax.classify.kernels import AttributedGraph
from repair_jax.data.sampling import sample_surface_points


def _two_boxes(gap: float, n: int = 800, seed: int = 0):
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b.apply_translation((1.0 + gap, 0.0, 0.0))
    pa, _ = sample_surface_points(a, n, seed)
    pb, _ = sample_surface_points(b, n, seed + 1)
    points = np.concatenate([pa, pb])
    ids = np.repeat([0, 1], n)
    return points, ids


def test_contact_graph_touching_vs_separated():
    pts, ids = _two_boxes(0.0)
    adj = classify.contact_adjacency(pts, ids)
    assert adj.shape == (2, 2) and adj[0, 1] and adj[1, 0] and not adj.diagonal().any()
    pts, ids = _two_boxes(0.3)
    tol = parts.contact_tolerance(pts)
    assert tol < 0.3
    assert not classify.contact_adjacency(pts, ids).any()
    # an explicit tolerance larger than the gap joins them again
    assert classify.contact_adjacency(pts, ids, tolerance=0.35)[0, 1]


def test_part_graph_errors():
    adj = np.zeros((1, 1), bool)
    with pytest.raises(ValueError, match="at least 2"):
        classify.build_part_graph(adj, np.ones((1, 4)), name="one-part")
    adj2 = np.array([[False, True], [True, False]])
    feats = np.ones((2, 4))
    feats[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"part\(s\) \[1\].*NaN"):
        classify.build_part_graph(adj2, feats)
    g = classify.build_part_graph(adj2, np.ones((2, 4)))
    assert g.features.shape == (2, 4)
    with pytest.raises(ValueError, match="no points"):
        classify.split_parts(np.array([0, 0, 2, 2]))  # part 1 is empty
    with pytest.raises(ValueError, match="no points"):
        classify.split_parts(np.array([0, 1]), num_segments=3)
    # shortest-path kernel: a graph without edges has self-kernel 0
    lonely = AttributedGraph(np.zeros((2, 2), bool), np.ones((2, 3)))
    with pytest.raises(ValueError, match="no edges"):
        classify.graph_kernel_matrix([lonely, lonely], "shortest_path")
    with pytest.raises(ValueError, match="graph 1.*at least 2"):
        classify.graph_kernel_matrix([g, AttributedGraph(adj, np.ones((1, 4)))], "graphhopper")


def _random_graphs(count, seed=0, d=3):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n = int(rng.integers(2, 9))
        a = np.triu(rng.random((n, n)) < 0.5, 1)
        a[np.arange(n - 1), np.arange(1, n)] = True  # a path, so there are edges
        out.append(AttributedGraph(a | a.T, rng.normal(size=(n, d))))
    return out


@pytest.mark.parametrize("kernel", ["graphhopper", "shortest_path", "wwl_distance"])
def test_blocked_kernel_matrix_equals_direct(kernel):
    graphs = _random_graphs(9)
    blocked = classify.graph_kernel_matrix(graphs, kernel, gamma=0.5, num_blocks=3)
    if kernel == "graphhopper":
        direct = classify.normalize_kernel(graph_kernels.graphhopper_kernel(graphs, gamma=0.5))
    elif kernel == "shortest_path":
        direct = classify.normalize_kernel(
            graph_kernels.shortest_path_attr_kernel(graphs, gamma=0.5)
        )
    else:
        direct = wwl.wwl_distance_matrix(graphs)
    np.testing.assert_allclose(blocked, direct, rtol=1e-9, atol=1e-12)
    if kernel != "wwl_distance":
        np.testing.assert_allclose(np.diag(blocked), 1.0)
        # max_hops reaches the kernel (blocked as well)
        fn = {
            "graphhopper": graph_kernels.graphhopper_kernel,
            "shortest_path": graph_kernels.shortest_path_attr_kernel,
        }[kernel]
        local = classify.graph_kernel_matrix(graphs, kernel, gamma=0.5, max_hops=1, num_blocks=3)
        ref = classify.normalize_kernel(fn(graphs, gamma=0.5, max_hops=1))
        np.testing.assert_allclose(local, ref, rtol=1e-9, atol=1e-12)
        assert np.abs(local - blocked).max() > 1e-3  # the graphs have longer paths


def test_path_length_share():
    path = np.zeros((3, 3), bool)
    path[0, 1] = path[1, 0] = path[1, 2] = path[2, 1] = True
    edge = np.array([[False, True], [True, False]])
    graphs = [AttributedGraph(edge, np.eye(2)), AttributedGraph(path, np.eye(3))] * 2
    share = classify.path_length_share(
        graphs, ["a", "a", "b", "b"], ["id", "ood", "id", "ood"], ["a", "b"], gamma=1.0
    )
    assert set(share) == {"id", "ood"} and set(share["id"]) == {"a", "b"}
    for s in (share["id"]["a"], share["ood"]["a"]):
        assert len(s) == 3 and sum(s) == pytest.approx(1.0, abs=1e-3)
    assert share["id"]["a"][2] == 0.0  # one edge: no 2-hop paths
    assert share["ood"]["a"][2] > 0.1  # the 3-node path has two 2-hop paths


def _blobs(n_per, seed, sep=3.0):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(size=(n_per, 5)), rng.normal(size=(n_per, 5)) + sep])
    y = np.repeat(["a", "b"], n_per)
    return x, y


def test_svm_learns_separable_data():
    x_tr, y_tr = _blobs(15, 0)
    x_te, y_te = _blobs(30, 1)
    g0 = 1.0 / classify.median_sq_distance(x_tr)
    kernels = {f: classify.rbf_kernel(x_tr, x_tr, f * g0) for f in (0.5, 1.0)}
    fit = classify.fit_precomputed_svm(kernels, y_tr, Cs=(0.1, 1.0, 10.0), n_splits=3)
    pred = classify.predict_precomputed_svm(fit, classify.rbf_kernel(x_te, x_tr, fit.param * g0))
    assert np.mean(pred == y_te) > 0.9  # chance is 0.5


def test_cv_chooses_informative_kernel_from_grid():
    x, y = _blobs(12, 2)
    noise = np.random.default_rng(3).normal(size=(len(y), 50))
    kernels = {
        "noise": classify.rbf_kernel(noise, noise, 1.0 / classify.median_sq_distance(noise)),
        "signal": classify.rbf_kernel(x, x, 1.0 / classify.median_sq_distance(x)),
    }
    Cs = (0.01, 1.0, 100.0)
    fit = classify.fit_precomputed_svm(kernels, y, Cs=Cs, n_splits=3)
    assert fit.param == "signal"
    assert set(fit.cv_table) == {(p, c) for p in kernels for c in Cs}
    assert fit.cv_accuracy == fit.cv_table[("signal", fit.C)] == max(fit.cv_table.values()) > 0.9
    assert max(v for (p, _), v in fit.cv_table.items() if p == "noise") < fit.cv_accuracy
    # ties go to the first C of the grid; the refitted model uses the chosen C
    tied = [c for c in Cs if fit.cv_table[("signal", c)] == fit.cv_accuracy]
    assert fit.C == tied[0] and fit.model.C == fit.C
    with pytest.raises(ValueError, match="NaN"):
        classify.fit_precomputed_svm({"x": np.full((len(y), len(y)), np.nan)}, y)


def test_confusion_matrix():
    cm = classify.confusion_matrix(["a", "a", "b"], ["a", "b", "b"], ["a", "b"])
    np.testing.assert_array_equal(cm, [[1, 1], [0, 1]])


def _graph_problem(count, seed):
    """Class 1 graphs contain a node with a large first feature; class 0 graphs do not."""
    rng = np.random.default_rng(seed)
    nodes, adjs, labels = [], [], []
    for i in range(count):
        n = int(rng.integers(2, 6))
        x = rng.normal(size=(n, 4)) * 0.3
        label = i % 2
        if label:
            x[rng.integers(n), 0] += 3.0
        a = np.zeros((n, n), bool)
        a[np.arange(n - 1), np.arange(1, n)] = True
        nodes.append(x)
        adjs.append(a | a.T)
        labels.append(label)
    return nodes, adjs, labels


def test_graph_network_learns_and_ignores_padding():
    cfg = classify.GraphNetConfig(
        hidden=16, layers=1, num_steps=60, learning_rate=1e-2, batch_size=32
    )
    nodes, adjs, labels = _graph_problem(32, 0)
    train = classify.pad_graphs(nodes, adjs, labels, max_parts=6)
    model, params, history = classify.train_graph_network(train, num_classes=2, config=cfg)
    tn, ta, tl = _graph_problem(40, 1)
    test = classify.pad_graphs(tn, ta, tl, max_parts=6)
    pred = classify.predict_graph_network(model, params, test, chunk=16)
    assert np.mean(pred == np.asarray(tl)) > 0.8
    # a bigger part budget (more padding) gives the same logits
    import jax
    import jax.numpy as jnp

    big = classify.pad_graphs(tn, ta, tl, max_parts=9)
    apply = jax.jit(model.apply)  # eager, every primitive would compile on its own
    a = apply(params, jnp.asarray(test.nodes), test.adjacency, test.part_mask)
    b = apply(params, jnp.asarray(big.nodes), big.adjacency, big.part_mask)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="more than max_parts"):
        classify.pad_graphs(tn, ta, tl, max_parts=3)
    bad = [x.copy() for x in tn]
    bad[0][0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        classify.pad_graphs(bad, ta, tl, max_parts=6)


def test_graph_ensemble_averages_member_probabilities():
    import jax
    import jax.numpy as jnp

    # The settings of the no-recompile test below, but for the ensemble: one compiled step.
    cfg = classify.GraphNetConfig(hidden=8, layers=1, num_steps=3, batch_size=4, ensemble=3)
    nodes, adjs, labels = _graph_problem(12, 0)
    train = classify.pad_graphs(nodes, adjs, labels, max_parts=6)
    model, members, histories = classify.train_graph_ensemble(train, num_classes=2, config=cfg)
    assert len(members) == len(histories) == 3
    # member 0 is the single network of the seed; the others are initialised differently
    _, single, _ = classify.train_graph_network(train, num_classes=2, config=cfg, seed=0)
    leaves = [jax.tree_util.tree_leaves(p) for p in (single, *members)]
    np.testing.assert_array_equal(np.asarray(leaves[0][0]), np.asarray(leaves[1][0]))
    assert not np.allclose(np.asarray(leaves[1][0]), np.asarray(leaves[2][0]))
    tn, ta, tl = _graph_problem(10, 1)
    test = classify.pad_graphs(tn, ta, tl, max_parts=6)
    apply = jax.jit(model.apply)
    probs = sum(
        jax.nn.softmax(apply(p, jnp.asarray(test.nodes), test.adjacency, test.part_mask))
        for p in members
    )
    pred = classify.predict_graph_network(model, members, test, chunk=4)
    np.testing.assert_array_equal(pred, np.argmax(np.asarray(probs), -1))
    with pytest.raises(ValueError, match="ensemble"):
        classify.train_graph_ensemble(
            train, num_classes=2, config=classify.GraphNetConfig(ensemble=0)
        )


def test_unclassifiable_graphs_and_confusion():
    def seg(adj):
        k = adj.shape[0]
        z = np.zeros((k, 4), np.float32)
        return classify.SegmentedObject(
            np.zeros(4, np.int32), adj, z, z, np.zeros((k, 2, 3)), np.ones((k, 2), bool)
        )

    assert not classify.graph_is_classifiable(seg(np.zeros((1, 1), bool)))
    assert not classify.graph_is_classifiable(seg(np.zeros((2, 2), bool)))
    assert classify.graph_is_classifiable(seg(np.array([[False, True], [True, False]])))
    # an unclassified prediction is an error but not part of the confusion matrix
    cm = classify.confusion_matrix(["a", "b"], ["a", classify.UNCLASSIFIED], ["a", "b"])
    np.testing.assert_array_equal(cm, [[1, 0], [0, 0]])


def test_augment_graphs_drops_parts_and_adds_noise_to_real_parts_only():
    rng = np.random.default_rng(0)
    nodes = rng.normal(size=(200, 6, 3)).astype(np.float32)
    pm = np.zeros((200, 6), bool)
    sizes = rng.integers(2, 7, 200)
    for i, k in enumerate(sizes):
        pm[i, :k] = True
    nodes[~pm] = 0.0
    same_n, same_m = classify.augment_graphs(nodes, pm, np.random.default_rng(1))
    assert same_n is nodes and same_m is pm  # nothing asked: nothing touched
    n2, m2 = classify.augment_graphs(
        nodes, pm, np.random.default_rng(1), node_dropout=0.5, feature_noise=0.1
    )
    assert np.all(m2 <= pm)  # only real parts are dropped
    assert np.all(m2.sum(1) >= 2)  # every graph keeps at least two parts
    assert m2.sum() < 0.8 * pm.sum()  # about half dropped where graphs are big enough
    assert np.all(n2[~pm] == 0.0)  # padded rows get no noise
    diff = (n2 - nodes)[pm]
    assert 0.08 < diff.std() < 0.12 and abs(diff.mean()) < 0.01
    with pytest.raises(ValueError, match="node_dropout"):
        classify.augment_graphs(nodes, pm, rng, node_dropout=1.0)
    with pytest.raises(ValueError, match="descriptor nodes"):
        classify.augment_graphs(np.zeros((2, 3, 4, 3)), pm[:2, :3], rng, feature_noise=0.1)


def test_rbf_kernel_is_the_gaussian_of_squared_distances():
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(7, 5)), rng.normal(size=(4, 5))
    ref = np.exp(-0.3 * ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1))
    np.testing.assert_allclose(classify.rbf_kernel(x, y, 0.3), ref, rtol=1e-12)
    d = ((x[:, None] - x[None]) ** 2).sum(-1)[np.triu_indices(7, 1)]
    assert classify.median_sq_distance(x) == pytest.approx(np.median(d), rel=1e-12)


def test_pad_cloud_is_zero_padding_with_a_mask():
    from repair_jax.classify.graphs import _pad_cloud

    pts = np.arange(15, dtype=np.float32).reshape(5, 3)
    padded, mask = _pad_cloud(pts, 8)
    assert padded.dtype == np.float32 and padded.shape == (8, 3)
    np.testing.assert_array_equal(padded[:5], pts)
    assert np.all(padded[5:] == 0) and mask.tolist() == [True] * 5 + [False] * 3
    full, mask = _pad_cloud(pts, 5)
    np.testing.assert_array_equal(full, pts)
    assert mask.all()


def test_predict_in_chunks_equals_one_chunk_and_steps_do_not_recompile():
    from repair_jax.classify import graph_network

    cfg = classify.GraphNetConfig(hidden=8, layers=1, num_steps=2, batch_size=4)
    nodes, adjs, labels = _graph_problem(10, 3)
    train = classify.pad_graphs(nodes, adjs, labels, max_parts=6)
    model, params, _ = classify.train_graph_network(train, num_classes=2, config=cfg, seed=0)
    step, _ = graph_network._classifier_step(model, cfg.learning_rate, cfg.weight_decay)
    compiled = step._cache_size()
    classify.train_graph_network(train, num_classes=2, config=cfg, seed=5)
    assert step._cache_size() == compiled  # same shapes, another seed: no new compile
    whole = classify.predict_graph_network(model, params, train, chunk=16)
    for chunk in (3, 4, 10):  # remainders padded with empty graphs
        np.testing.assert_array_equal(
            classify.predict_graph_network(model, params, train, chunk=chunk), whole
        )
    batch = graph_network._minibatch_fn(train, (0,), cfg)(0)
    assert isinstance(batch, classify.GraphBatch) and batch.nodes.shape == (4, 6, 4)
