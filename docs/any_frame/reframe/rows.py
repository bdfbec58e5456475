# ruff: noqa
"""Facing-known and any-frame rows of a checkpoint with refinement passes, with and without
reframing (``predict_any_frame(..., reframe=True)``).

    PYTHONPATH=. python docs/any_frame/reframe/rows.py SPLIT CHECKPOINT SETS N REFINES SNAP REFRAMES [K]

SETS: comma-separated test sets (gt, ood_gt), the first N objects of each; REFINES and REFRAMES
(0/1) comma-separated; SNAP 0/1 (any frame only); K (optional, default 16): yaw hypotheses. Moved part placed / untouched kept, one motion.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, sets, n, refines, snap, reframes = sys.argv[1:8]
n, snap = int(n), bool(int(snap))
k = int(sys.argv[8]) if len(sys.argv) > 8 else 16  # yaw hypotheses of the any-frame rows
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
t0 = time.time()
print(machine_description(), ck, flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    for r in map(int, refines.split(",")):
        for rf in map(int, reframes.split(",")):
            for how in ("facing", "any"):
                m = F.evaluate_any_frame(
                    predict,
                    batch,
                    raw.budgets,
                    16,
                    hypotheses=1 if how == "facing" else k,
                    moved=how == "any",
                    seed=run.test_seed(config, name.startswith("ood")),
                    modes=("one",),
                    refine=r,
                    snap=snap and how == "any",
                    reframe=bool(rf),
                )["one"]
                print(
                    f"{split} {name} n={batch.points.shape[0]} {how} K {k if how == 'any' else 1} refine {r} reframe {rf} snap {int(snap)}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                    flush=True,
                )
