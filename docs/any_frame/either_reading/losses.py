# ruff: noqa
"""Do the models hedge? Each checkpoint's plain loss (against the undamaged mug only) and its
loss over both readings (``repair_loss(either_reading_deg=3)``) on the same fine-tune batches:
the shipped recipe's training objects, damage and frame jitter (drawn from seed 777, not a
training step's), and the share of examples whose other reading is the nearer.

    PYTHONPATH=. python docs/any_frame/either_reading/losses.py BATCHES CHECKPOINT [CHECKPOINT ...]
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
from pathlib import Path

import jax
import numpy as np
from experiments.repair import presets
from experiments.repair.data import training_arrays
from repair_jax import repair
from repair_jax.checkpoint import load_checkpoint
from repair_jax.machine import machine_description

n = int(sys.argv[1])
config = dataclasses.replace(
    presets.PRESETS["anyframe"], split="mugs", train_objects=1024, graph_aggregate="max"
)
print(machine_description(), f"{n} batches of {config.batch_size}")
arrays = training_arrays(config, Path("cache") / "datasets", progress=False)
sampler = repair.DamageSampler(
    arrays, config.batch_size, 777, config.damage, config.budgets,
    extra_damage=config.extra_damage, frame_jitter_deg=config.frame_jitter_deg,
)
batches = [sampler(i) for i in range(n)]
for ck in sys.argv[2:]:
    t0 = time.time()
    model, params, _, _ = load_checkpoint(ck)
    rows = {}
    for name, fn in (
        ("plain", repair.repair_loss(config.loss, object_weight=config.object_weight)),
        ("either", repair.repair_loss(config.loss, object_weight=config.object_weight, either_reading_deg=3.0)),
    ):
        f = jax.jit(lambda b, fn=fn: fn(model, params, b, None))
        out = [f(b) for b in batches]
        rows[name] = (np.mean([float(l) for l, _ in out]), np.mean([float(m.get("other_reading", 0.0)) for _, m in out]))
    print(
        f"{ck}: plain loss {rows['plain'][0]:.5f}, loss over both readings {rows['either'][0]:.5f} "
        f"(ratio {rows['plain'][0] / rows['either'][0]:.2f}); other reading nearer for "
        f"{100 * rows['either'][1]:.1f}% of the examples ({time.time() - t0:.0f} s)"
    )
