# ruff: noqa
"""Any-frame rows of a checkpoint with and without snapping, through the library.

    PYTHONPATH=. python docs/any_frame/snap/rows.py SPLIT CHECKPOINT SETS N REFINE SNAPS

SETS: comma-separated test sets of the anyframe preset (gt, ood_gt, coacd, crease; gt_so3: the
first 32 gt objects tilted in SO(3)), the first N objects of each; REFINE: refinement passes;
SNAPS: comma-separated 0/1. Every object at its frame.random_frame (the *_anyframe rows of
experiments.repair), 16 yaw hypotheses, moved part placed / untouched kept with one motion.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, sets, n, refine, snaps = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    int(sys.argv[5]),
    sys.argv[6],
)
config = (
    dataclasses.replace(  # only the named sets; built in this process (no spawn: no main guard)
        presets.anyframe(),
        split=split,
        workers=1,
        coacd_test_objects=64 if "coacd" in sets else 0,
        crease_test_objects=64 if "crease" in sets else 0,
        ood_test_objects=64 if "ood_gt" in sets else 0,
    )
)
t0 = time.time()
print(machine_description(), flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
for name in sets.split(","):
    so3 = name == "gt_so3"
    base = "gt" if so3 else name
    batch = repair.RepairBatch(*(np.asarray(f)[: (32 if so3 else n)] for f in tests[base]))
    for snap in map(int, snaps.split(",")):
        m = F.evaluate_any_frame(
            predict,
            batch,
            raw.budgets,
            16,
            hypotheses=16,
            seed=run.test_seed(config, name.startswith("ood")),
            so3=so3,
            modes=("one",),
            refine=refine,
            snap=bool(snap),
        )["one"]
        print(
            f"{split} {name} n={batch.points.shape[0]} refine {refine} snap {snap}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
            flush=True,
        )
