"""Data parallelism: a step on 4 forced host devices equals the step on one device; the one
worker pool (process_map)."""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from repair_jax import parallel

SCRIPT = textwrap.dedent(
    """
    from typing import NamedTuple
    import jax, jax.numpy as jnp, numpy as np, optax
    from repair_jax import parallel
    from repair_jax.losses import chamfer_distance_batched
    from repair_jax.geometry import apply_pose_about
    from repair_jax.nn.part_graph import PartGraphPose

    class Batch(NamedTuple):  # [B, P, N, 3], [B, P, N, 3], [B, P, N], [B, P], [B, P, 3], [B, P, P]
        points: np.ndarray
        target: np.ndarray
        point_mask: np.ndarray
        part_mask: np.ndarray
        centers: np.ndarray
        adjacency: np.ndarray

    assert jax.device_count() == 4, jax.devices()
    B, P, N = 8, 3, 16
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(B, P, N, 3)).astype(np.float32)
    batch = Batch(points=pts, target=pts + 0.1, point_mask=np.ones((B, P, N), bool),
                  part_mask=np.ones((B, P), bool), centers=pts.mean(2),
                  adjacency=np.ones((B, P, P), bool))
    model = PartGraphPose(feature_dim=16, backbone=(8,), node_dim=16, hidden=(16,))
    args = lambda b: (b.points, b.point_mask, b.part_mask, b.centers, b.adjacency)
    params = model.init(jax.random.key(0), *args(batch))
    opt = optax.adam(1e-2)

    def loss_fn(params, b):
        t, q = model.apply(params, *args(b))
        rep = apply_pose_about(b.points, b.centers, t, q)
        return chamfer_distance_batched(rep, b.target, b.point_mask, b.point_mask).mean()

    @jax.jit
    def step(params, opt_state, b):
        loss, g = jax.value_and_grad(loss_fn)(params, b)
        upd, opt_state = opt.update(g, opt_state, params)
        return optax.apply_updates(params, upd), opt_state, loss

    p1, _, l1 = step(params, opt.init(params), batch)
    mesh = parallel.data_mesh()
    sp = parallel.replicate(params, mesh)
    sb = parallel.shard_batch(batch, mesh)
    assert len(sb.points.sharding.device_set) == 4
    p4, _, l4 = step(sp, parallel.replicate(opt.init(params), mesh), sb)
    np.testing.assert_allclose(l4, l1, rtol=1e-5)
    for a, b in zip(jax.tree_util.tree_leaves(p4), jax.tree_util.tree_leaves(p1)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    try:
        parallel.shard_batch({"x": np.zeros((6, 2))}, mesh)
    except ValueError as e:
        assert "divide" in str(e)
    else:
        raise AssertionError("no error for a batch of 6 on 4 devices")
    print("LOSSES", float(l1), float(l4))
    """
)


@pytest.mark.slow  # a subprocess on 4 forced host devices (about 30 s on 2 cores)
def test_four_forced_host_devices_match_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith("LOSSES"))
    l1, l4 = map(float, line.split()[1:])
    # The Chamfer loss of the first step (before the update), one device vs four: the same
    # reduction split over devices (float32 sums of 8 examples in another order: rtol 1e-5).
    np.testing.assert_allclose(l4, l1, rtol=1e-5)


def test_indivisible_batch_is_a_clear_error():
    mesh = parallel.data_mesh()
    sharded = parallel.shard_batch({"x": np.zeros((3, 2))}, mesh)  # one device: anything goes
    assert sharded["x"].shape == (3, 2)
    with pytest.raises(ValueError, match="leading axis"):
        parallel.shard_batch({"x": np.float32(1.0)}, mesh)


@pytest.mark.slow  # spawns worker processes, each importing the library
def test_process_map_equals_map_in_and_out_of_order(monkeypatch):
    # math.factorial / os.getenv: picklable module-level functions, so spawned workers can run
    # them (a test-local function could not be imported there).
    items = list(range(12))
    expected = [math.factorial(i) for i in items]
    assert list(parallel.process_map(math.factorial, items, workers=1)) == expected
    assert list(parallel.process_map(math.factorial, items, workers=2)) == expected
    unordered = list(parallel.process_map(math.factorial, items, workers=2, ordered=False))
    assert sorted(unordered) == sorted(expected)
    # Each worker runs single-threaded native code; this process's setting is left alone.
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    got = list(parallel.process_map(os.getenv, ["OMP_NUM_THREADS"] * 2, workers=2))
    assert got == ["1", "1"] and "OMP_NUM_THREADS" not in os.environ
