# ruff: noqa
"""Wall time of predict_any_frame with and without snapping (warm: the second call timed).

PYTHONPATH=. python docs/any_frame/snap/cost.py SPLIT CHECKPOINT REFINE [N]
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, refine = sys.argv[1], sys.argv[2], int(sys.argv[3])
n = int(sys.argv[4]) if len(sys.argv) > 4 else 16
config = dataclasses.replace(  # the gt set only, built in this process (no main guard)
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), flush=True)
gt = run.test_sets(config, "cache", progress=False)["gt"]
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
B = raw.budgets
chunk = repair.RepairBatch(*(np.asarray(f)[:n] for f in gt))
framed = repair.stack(
    [F.to_frame(repair.RepairBatch(*(f[i] for f in chunk)), F.random_frame(i), B) for i in range(n)]
)
for snap in (False, True):
    for attempt in range(2):
        t0 = time.perf_counter()
        F.predict_any_frame(predict, framed, B, hypotheses=16, refine=refine, snap=snap)
        dt = time.perf_counter() - t0
    print(
        f"{split} refine {refine} snap {snap}: {dt:.1f} s for {n} objects ({dt / n:.2f} s each, warm)",
        flush=True,
    )
