"""Part-graph pose model and the global baseline: shapes, identity at init, masks, symmetry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax.nn.part_graph import GlobalPose, PartGraphPose, identity_poses

B, P, N = 2, 5, 16
SMALL = dict(feature_dim=32, backbone=(16,), node_dim=32, hidden=(32,))


@pytest.fixture(scope="module")
def batch():
    rng = np.random.default_rng(0)  # numpy draws: no random-number kernel to compile
    points = jnp.asarray(rng.standard_normal((B, P, N, 3), np.float32))
    point_mask = jnp.asarray(rng.random((B, P, N)) > 0.2)
    part_mask = jnp.array([[True, True, True, True, False], [True, True, True, False, False]])
    centers = jnp.asarray(rng.standard_normal((B, P, 3), np.float32))
    adjacency = jnp.ones((B, P, P), bool)
    return points, point_mask, part_mask, centers, adjacency


def _perturbed(params, seed=1):
    """Random weights everywhere (the heads start at zero, which would hide every effect)."""
    rng = np.random.default_rng(seed)  # numpy draws: no random-number kernel to compile
    return jax.tree.map(
        lambda x: x + np.float32(0.1) * rng.standard_normal(x.shape, np.float32), params
    )


@pytest.mark.parametrize("rotation", ["quat", "6d"])
def test_identity_at_init_and_shapes(jit_apply, init_params, batch, rotation):
    model = PartGraphPose(rotation=rotation, **SMALL)
    params = init_params(model, *batch)
    t, q = jit_apply(model)(params, *batch)
    assert t.shape == (B, P, 3) and q.shape == (B, P, 4)
    ti, qi = identity_poses(batch[2])
    np.testing.assert_allclose(t, ti, atol=1e-6)
    np.testing.assert_allclose(q, qi, atol=1e-6)


@pytest.mark.parametrize(
    "edge_features, part_budget, aggregate",
    [(False, None, "mean"), (True, None, "mean"), (True, 8, "mean"), (True, None, "max")],
)  # 8: the PointNet packed over the 7 real parts
def test_padded_parts_and_points_do_not_matter(
    jit_apply, init_params, batch, edge_features, part_budget, aggregate
):
    points, point_mask, part_mask, centers, adjacency = batch
    model = PartGraphPose(
        edge_features=edge_features, part_budget=part_budget, aggregate=aggregate, **SMALL
    )
    params = _perturbed(init_params(model, *batch))
    t, q = jit_apply(model)(params, *batch)
    garbage = jnp.where(point_mask[..., None], points, 1e3)
    garbage = jnp.where(part_mask[..., None, None], garbage, -7e2)
    t2, q2 = jit_apply(model)(
        params,
        garbage,
        point_mask,
        part_mask,
        jnp.where(part_mask[..., None], centers, 50.0),
        adjacency,
    )
    np.testing.assert_allclose(t2, t, atol=1e-5)
    np.testing.assert_allclose(q2, q, atol=1e-5)
    assert not np.allclose(np.asarray(t)[part_mask], 0)  # the perturbed model does move parts


@pytest.mark.parametrize("edge_features", [False, True])
def test_part_permutation_equivariance(jit_apply, init_params, batch, edge_features):
    model = PartGraphPose(edge_features=edge_features, **SMALL)
    params = _perturbed(init_params(model, *batch))
    perm = jnp.array([2, 0, 3, 1, 4])
    points, point_mask, part_mask, centers, adjacency = batch
    t, q = jit_apply(model)(params, *batch)
    tp, qp = jit_apply(model)(
        params,
        points[:, perm],
        point_mask[:, perm],
        part_mask[:, perm],
        centers[:, perm],
        adjacency[:, perm][:, :, perm],
    )
    np.testing.assert_allclose(tp, t[:, perm], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(qp, q[:, perm], rtol=1e-5, atol=1e-5)


def test_graph_edges_change_the_prediction(jit_apply, init_params, batch):
    points, point_mask, part_mask, centers, adjacency = batch
    model = PartGraphPose(global_context=False, **SMALL)
    params = _perturbed(init_params(model, *batch))
    t_full, _ = jit_apply(model)(params, *batch)
    t_none, _ = jit_apply(model)(
        params, points, point_mask, part_mask, centers, jnp.zeros_like(adjacency)
    )
    assert np.abs(np.asarray(t_full - t_none)).max() > 1e-3
    # Without graph layers and context, edges cannot matter.
    flat = PartGraphPose(graph_layers=0, global_context=False, **SMALL)
    fp = _perturbed(init_params(flat, *batch))
    a, _ = jit_apply(flat)(fp, *batch)
    b, _ = jit_apply(flat)(fp, points, point_mask, part_mask, centers, jnp.zeros_like(adjacency))
    np.testing.assert_allclose(a, b, atol=1e-6)


@pytest.mark.parametrize("part_budget, aggregate", [(None, "mean"), (8, "mean"), (None, "max")])
def test_jit_equals_no_jit(init_params, batch, part_budget, aggregate):
    model = PartGraphPose(edge_features=True, part_budget=part_budget, aggregate=aggregate, **SMALL)
    params = _perturbed(init_params(model, *batch))
    eager = model.apply(params, *batch)
    jitted = jax.jit(model.apply)(params, *batch)
    for a, b in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-5)


def test_global_baseline(jit_apply, init_params, batch):
    model = GlobalPose(num_parts=P, feature_dim=32, backbone=(16,), hidden=(32,))
    params = init_params(model, *batch)
    t, q = jit_apply(model)(params, *batch)
    assert t.shape == (B, P, 3) and q.shape == (B, P, 4)
    np.testing.assert_allclose(q, identity_poses(batch[2])[1], atol=1e-6)
    with pytest.raises(ValueError, match="built for 5 parts"):
        model.apply(params, *(x[:, :4] if x.ndim > 1 else x for x in batch[:4]), None)


def test_edge_geometry_gap_and_offsets():
    from repair_jax.nn.part_graph import edge_geometry

    a = jnp.zeros((4, 3)).at[:, 0].set(jnp.arange(4.0))  # x = 0..3
    b = a + jnp.array([5.0, 0.0, 0.0])  # x = 5..8: gap 2 to part a
    pts = jnp.stack([a, b])[None]
    mask = jnp.ones((1, 2, 4), bool).at[0, 1, 0].set(False)  # hide x = 5: gap becomes 3
    centers = jnp.array([[[1.5, 0, 0], [6.5, 0, 0]]])
    e = edge_geometry(pts, mask, centers)
    assert e.shape == (1, 2, 2, 7)
    # closest pair: x = 3 of a and x = 6 of b (x = 5 is masked)
    np.testing.assert_allclose(e[0, 0, 1], [5.0, 0, 0, 3.0, 3.0, 0, 0], atol=1e-5)
    np.testing.assert_allclose(e[0, 1, 0], [-5.0, 0, 0, 3.0, -3.0, 0, 0], atol=1e-5)
    np.testing.assert_allclose(e[0, 0, 0, 3], 0.0, atol=1e-6)


@pytest.mark.parametrize("aggregate", ["mean", "max"])
def test_graph_conv_aggregation_of_a_repeated_neighbour(aggregate):
    """A hub with neighbours {a, b} and then {a, b, b}: max aggregation gives the hub the same
    output (a repeated message changes no maximum), mean does not (b weighs more); padded
    parts stay zero and ignored either way."""
    from repair_jax.nn.part_graph import GraphConv

    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 8)).astype(np.float32)
    x[3] = x[2]  # part 3 repeats part 2
    adj = np.zeros((4, 4), bool)
    adj[0, 1:] = adj[1:, 0] = True
    conv = GraphConv(8, aggregate=aggregate)
    params = conv.init(jax.random.PRNGKey(0), x, adj, np.ones(4, bool))
    with_dup = conv.apply(params, x, adj, np.ones(4, bool))
    without = conv.apply(params, x, adj, np.array([True, True, True, False]))
    assert np.all(np.asarray(without[3]) == 0)
    same = np.allclose(np.asarray(with_dup[0]), np.asarray(without[0]), atol=1e-6)
    assert same == (aggregate == "max")
    np.testing.assert_allclose(with_dup[1], without[1], atol=1e-6)  # leaf a: only the hub
    # padded == unpadded (garbage in the padded rows), jit == no jit
    xp = np.concatenate([x[:3], rng.normal(size=(3, 8)).astype(np.float32) * 50])
    ap = np.zeros((6, 6), bool)
    ap[:3, :3] = adj[:3, :3]
    ap[0, 4] = ap[4, 0] = True  # an edge to a padded part is ignored
    pmask = np.array([True] * 3 + [False] * 3)
    padded = jax.jit(conv.apply)(params, xp, ap, pmask)
    np.testing.assert_allclose(padded[:3], without[:3], atol=1e-6)
    assert np.all(np.asarray(padded[3:]) == 0)
    with pytest.raises(ValueError, match="aggregate"):
        GraphConv(8, aggregate="sum").init(jax.random.PRNGKey(0), x, adj, np.ones(4, bool))


@pytest.mark.parametrize("aggregate", ["mean", "max"])
def test_a_duplicated_part_moves_no_other_pose_with_max_aggregation(
    jit_apply, init_params, batch, aggregate
):
    """``PartGraphPose(aggregate="max")``, one graph layer: an exact copy of part 1 in a free
    slot (a redundant leg beside its twin) leaves every other part's pose as it was, since its
    messages, edges and context repeat part 1's; with the mean they weigh twice and the poses
    change. (A second layer would pass on what the copy changed in part 1 itself.)"""
    points, point_mask, part_mask, centers, adjacency = (np.asarray(a) for a in batch)
    model = PartGraphPose(edge_features=True, aggregate=aggregate, graph_layers=1, **SMALL)
    params = _perturbed(init_params(model, *batch))
    t, q = jit_apply(model)(params, *batch)
    dup = [a.copy() for a in (points, point_mask, part_mask, centers)]
    for a in dup:
        a[0, 4] = a[0, 1]  # object 0's free slot 4 repeats its part 1
    t2, q2 = jit_apply(model)(params, *dup, adjacency)
    others = [0, 2, 3]
    same = np.allclose(t2[0, others], t[0, others], atol=1e-5) and np.allclose(
        q2[0, others], q[0, others], atol=1e-5
    )
    assert same == (aggregate == "max")
    np.testing.assert_allclose(t2[1], t[1], atol=1e-6)  # the other object is untouched
    np.testing.assert_allclose(t2[0, 4], t2[0, 1], atol=1e-5)  # the copy is posed as its twin


# Reordered float32 sums: a dot product of n <= 256 terms computed in another order differs by
# at most about n * eps = 256 * 6e-8 = 1.5e-5 relative, and the model stacks about six such
# layers; 1e-4 relative covers that on any machine (here the two paths agree to the bit).
PACKED_RTOL = 1e-4


@pytest.mark.parametrize("budget", [7, 8, 6])  # 7 real parts: exactly, one spare row, too few
def test_packed_pointnet_is_the_dense_model(jit_apply, init_params, batch, budget):
    """``part_budget`` runs the PointNet over the real parts only: the same parameters, the same
    poses and gradients; with more real parts than the budget, every slot (the dense path)."""
    dense = PartGraphPose(edge_features=True, **SMALL)
    packed = PartGraphPose(edge_features=True, part_budget=budget, **SMALL)
    params = _perturbed(init_params(dense, *batch))
    assert jax.tree.structure(init_params(packed, *batch)) == jax.tree.structure(params)
    dense_out, packed_out = jit_apply(dense)(params, *batch), jit_apply(packed)(params, *batch)
    for a, b in zip(dense_out, packed_out, strict=True):
        np.testing.assert_allclose(b, a, rtol=PACKED_RTOL, atol=1e-6)

    def grads(model):
        return jax.grad(lambda p: jnp.sum(model.apply(p, *batch)[0] ** 2))(params)

    for a, b in zip(jax.tree.leaves(grads(dense)), jax.tree.leaves(grads(packed)), strict=True):
        np.testing.assert_allclose(b, a, rtol=PACKED_RTOL, atol=1e-6)


def test_packed_rows_runs_the_wanted_rows_only():
    from repair_jax.nn.part_graph import packed_rows

    x = jnp.arange(5 * 2 * 3, dtype=jnp.float32).reshape(5, 2, 3)
    mask = jnp.ones((5, 2), bool)
    rows = jnp.array([False, True, False, True, True])
    seen = []

    def fn(xs, ms):
        seen.append(xs.shape[0])
        return jnp.where(ms[:, :1], xs.sum(1), 0.0)  # [R, 3], zeros for a masked row

    out = packed_rows(fn, x, mask, rows, budget=4)
    want = jnp.where(rows[:, None], x.sum(1), 0.0)
    np.testing.assert_array_equal(out, want)
    assert seen == [4]  # four rows run, not five
