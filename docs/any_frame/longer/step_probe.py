# ruff: noqa
"""Train-step time of the chairs anyframe model: points per part and part budget."""

import dataclasses, sys
import jax

sys.path.insert(0, ".")
from benchmarks.bench_repair_step import synthetic_batch
from benchmarks.roofline import best_time, machine_description
from experiments.repair.run import RepairConfig, model_spec
from repair_jax import repair
from repair_jax.checkpoint import build_model
from repair_jax.train import create_train_state, make_optimizer, make_train_step

print("machine:", machine_description())
for points, budget in [(256, None), (256, 192), (128, None), (128, 192), (64, None)]:
    cfg = dataclasses.replace(RepairConfig(), points_per_part=points)
    b = synthetic_batch(16, 16, points, 11, seed=0)
    spec = model_spec(cfg, "graph")
    spec["kwargs"]["aggregate"] = "max"
    if budget:
        spec["kwargs"]["part_budget"] = budget
    model = build_model(spec)
    inputs = repair.model_inputs(b)
    params = model.init(jax.random.key(0), *inputs)
    opt = make_optimizer(1e-3, clip_norm=1.0)
    loss_fn = repair.repair_loss(cfg.loss, object_weight=cfg.object_weight)
    step = make_train_step(model, loss_fn, opt)
    h = {"s": create_train_state(params, opt)}

    def run():
        h["s"], m = step(h["s"], b, jax.random.key(1))
        jax.block_until_ready(m)

    t = best_time(run, repeats=8, min_time=0.0)
    print(f"points {points} budget {budget}: {1e3 * t:.0f} ms/step", flush=True)
