"""Train steps of the anyframe preset on its own training batches, with and without packing.

    PYTHONPATH=. python docs/benchmarks/packed_training.py SPLIT BUDGET STEPS

The preset's sampler (its stored objects, damage, frame jitter), its model and optimizer; the
same ``STEPS`` batches (after two warm-up steps that compile both paths) trained from the same
start by the model as shipped (the PointNet over every padded slot) and with
``part_budget=BUDGET`` (the real parts only, packed; a batch with more falls back to every
slot). Printed: seconds per step of each, their ratio, how many batches fitted the budget, and
the two runs' loss difference at the first step and over the run (the same computation up
to float rounding, which the optimizer carries forward).
"""

import dataclasses
import sys
import time

import jax
import numpy as np

from experiments.repair.data import training_arrays
from experiments.repair.presets import PRESETS
from experiments.repair.run import model_spec
from repair_jax import repair
from repair_jax.checkpoint import build_model
from repair_jax.machine import machine_description
from repair_jax.train import create_train_state, make_optimizer, make_train_step

if __name__ == "__main__":
    split, budget, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    print(machine_description(), flush=True)
    c = dataclasses.replace(PRESETS["anyframe"], split=split, workers=1)
    arr = training_arrays(c, "cache", progress=False)
    s = repair.DamageSampler(
        arr, c.batch_size, 0, c.damage, c.budgets, extra_damage=c.extra_damage,
        frame_jitter_deg=c.frame_jitter_deg,
    )  # fmt: skip
    batches = [s(i) for i in range(steps + 2)]
    loss_fn = repair.repair_loss(c.loss, object_weight=c.object_weight)
    results = {}
    packed = dataclasses.replace(c, part_budget=budget)
    for label, cfg in (("every slot", c), (f"packed {budget}", packed)):
        model = build_model(model_spec(cfg, "graph"))
        params = model.init(jax.random.key(0), *repair.model_inputs(batches[0]))
        opt = make_optimizer(c.learning_rate, clip_norm=1.0)
        step = make_train_step(model, loss_fn, opt)
        state = create_train_state(params, opt)
        losses = []
        for i, b in enumerate(batches):
            if i == 2:
                start = time.perf_counter()
            state, m = step(state, b, jax.random.key(i))
            losses.append(float(m["loss"]))
        seconds = (time.perf_counter() - start) / steps
        results[label] = (seconds, np.array(losses))
        print(f"{split} {label}: {seconds * 1e3:.1f} ms per step over {steps} steps", flush=True)
    fits = sum(int(b.part_mask.sum()) <= budget for b in batches[2:])
    (t0, l0), (t1, l1) = results.values()
    print(
        f"{split}: every slot / packed = {t0 / t1:.2f}x; {fits} of {steps} batches within the "
        f"budget; loss difference at the first step {abs(l0[0] - l1[0]):.2e}, largest over the "
        f"run {np.max(np.abs(l0 - l1)):.2e} (losses about {np.mean(l0):.4f}; the optimizer "
        "carries rounding forward)"
    )
