# ruff: noqa
# facing known (one hypothesis, position/scale from observed), refine passes; gt and ood_gt
import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, refines = sys.argv[1], sys.argv[2], sys.argv[3]
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), ck, flush=True)
t0 = time.time()
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
for name in ("gt", "ood_gt"):
    batch = tests[name]
    for r in map(int, refines.split(",")):
        m = F.evaluate_any_frame(
            predict, batch, raw.budgets, 16, hypotheses=1, moved=False, modes=("one",), refine=r
        )["one"]
        print(
            f"{split} {name} n={int(m['count'])} facing refine {r}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
            flush=True,
        )
