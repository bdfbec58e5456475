# ruff: noqa
"""Generator-frame and any-frame rows of a checkpoint at given refinement passes.

    PYTHONPATH=. python docs/any_frame/fine_damage/rows.py SPLIT CHECKPOINT SETS N REFINES SNAP [FRAMES [SCORE]]

SETS: comma-separated test sets of the anyframe preset (gt, ood_gt), the first N objects of
each; REFINES: comma-separated refinement passes; SNAP: 0/1 (any frame); FRAMES: given,any
(default both). Given: the generator's frame as is (``experiments.repair``'s rows ``gt``,
``ood_gt``); any: every object at its ``frame.random_frame`` with 16 yaw hypotheses (rows
``*_anyframe``). Moved part placed / untouched kept, one motion.
SCORE: the hypothesis score of the any-frame rows (``frame.SCORES``; default ``motion``).
Environment ``HYPOTHESES``: the yaw hypotheses of the any-frame rows (default 16).
"""

import dataclasses, os, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refined_predictor

split, ck, sets, n, refines, snap = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    sys.argv[5],
    int(sys.argv[6]),
)
frames = sys.argv[7].split(",") if len(sys.argv) > 7 else ["given", "any"]
score = sys.argv[8] if len(sys.argv) > 8 else "motion"  # predict_any_frame(score=)
scored = f" score {score}" if len(sys.argv) > 8 else ""
K = int(os.environ.get("HYPOTHESES", "16"))  # yaw hypotheses of the any-frame rows
scored += f" K {K}" if K != 16 else ""
config = dataclasses.replace(  # gt and ood_gt only, built in this process (no main guard)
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
        if "given" in frames:
            fn = refined_predictor(predict, raw.budgets, passes=r, moved_parts="one")
            m = repair.evaluate(fn, batch, 16)
            print(
                f"{split} {name} n={batch.points.shape[0]} given refine {r}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                flush=True,
            )
        if "any" in frames:
            m = F.evaluate_any_frame(
                predict,
                batch,
                raw.budgets,
                16,
                hypotheses=K,
                seed=run.test_seed(config, name.startswith("ood")),
                modes=("one",),
                refine=r,
                snap=bool(snap),
                score=score,
            )["one"]
            print(
                f"{split} {name} n={batch.points.shape[0]} any refine {r} snap {snap}{scored}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                flush=True,
            )
