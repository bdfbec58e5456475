"""How much of the padded part tensors the anyframe preset's training batches fill.

    PYTHONPATH=. python docs/benchmarks/padding.py

The per-part PointNet, nearly all of a train step's FLOPs (``benchmarks.bench_repair_step``),
runs over every one of the 16 x 16 part slots of a batch, padded or not; printed per split: the
real part slots and the real points per batch (the sampler's batches 0-199 of seed 0).
"""

import dataclasses

import numpy as np

from experiments.repair.data import training_arrays
from experiments.repair.presets import PRESETS
from repair_jax import repair
from repair_jax.machine import machine_description

if __name__ == "__main__":
    print(machine_description(), flush=True)
    for split in ("chairs", "tables", "mugs"):
        c = dataclasses.replace(PRESETS["anyframe"], split=split, workers=1)
        arr = training_arrays(c, "cache", progress=False)
        s = repair.DamageSampler(
            arr, 16, 0, c.damage, c.budgets, extra_damage=c.extra_damage,
            frame_jitter_deg=c.frame_jitter_deg,
        )  # fmt: skip
        batches = [s(i) for i in range(200)]
        parts = np.array([b.part_mask.sum() for b in batches])
        points = np.array([(b.point_mask & b.part_mask[..., None]).sum() for b in batches])
        slots = batches[0].part_mask.size
        print(
            f"{split}: real part slots per batch mean {parts.mean():.1f} of {slots} "
            f"({parts.mean() / slots:.1%}), max {parts.max()}; real points "
            f"{points.mean() / batches[0].point_mask.size:.1%} of the point slots",
            flush=True,
        )
