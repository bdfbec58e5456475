"""Batched repair inference throughput: objects per second for 1, 8 and 64 objects per call.

    python -m benchmarks.bench_inference            # 16 parts x 512 points, the default model
    python -m benchmarks.bench_inference --quick

The model is the default part-graph model of ``experiments.repair`` (weights do not change the
cost); the budget is 16 parts x 512 points per object. The first call of each batch size
(compilation + run) is timed separately from the steady state (best of several calls). The
peer is the same model applied one object at a time (the loop a user would write first).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np

from benchmarks.roofline import best_time, machine_description, sgemm_gflops
from experiments.repair.run import RepairConfig, model_spec
from repair_jax import checkpoint, repair
from repair_jax.repair import inference


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    print("machine:", machine_description())
    print(f"sgemm roof: {sgemm_gflops()['roof']:.1f} GFLOP/s")
    config = dataclasses.replace(RepairConfig(), points_per_part=512)
    budgets = config.budgets
    model = checkpoint.build_model(model_spec(config, "graph"))
    params = model.init(jax.random.key(0), *checkpoint.example_inputs(budgets))
    rng = np.random.default_rng(0)
    p_, n_ = budgets.max_parts, budgets.points_per_part

    def batch(b):
        pts = rng.normal(size=(b, p_, n_, 3)).astype(np.float32) * 0.2
        return repair.RepairBatch(
            points=pts,
            target=pts,
            point_mask=np.ones((b, p_, n_), bool),
            part_mask=np.ones((b, p_), bool),
            centers=pts.mean(2),
            adjacency=~np.eye(p_, dtype=bool)[None].repeat(b, 0),
        )

    sizes = (1, 8) if args.quick else (1, 8, 64)
    print(
        f"budget {p_} parts x {n_} points per object; part-graph model "
        f"({sum(x.size for x in jax.tree_util.tree_leaves(params)) / 1e6:.2f} M parameters)"
    )
    print(f"{'objects/call':>12} {'first call s':>13} {'steady ms/call':>15} {'objects/s':>10}")
    rows = {}
    for b in sizes:
        rep = inference.Repairer(model, params, budgets, batch_size=b)
        x = batch(b)
        t0 = time.perf_counter()
        rep.predict_poses(x)
        first = time.perf_counter() - t0
        steady = best_time(lambda rep=rep, x=x: rep.predict_poses(x), repeats=3, min_time=0.5)
        rows[b] = b / steady
        print(f"{b:>12} {first:>13.2f} {1e3 * steady:>15.1f} {b / steady:>10.1f}")
    one = inference.Repairer(model, params, budgets, batch_size=1)
    x = batch(8)
    one.predict_poses(x)
    loop = best_time(lambda: one.predict_poses(x), repeats=3, min_time=0.5)
    print(
        f"peer: one object per call over 8 objects: {8 / loop:.1f} objects/s; batched 8 is "
        f"{rows[8] / (8 / loop):.2f}x faster"
    )


if __name__ == "__main__":
    main()
