# ruff: noqa
"""Generator-frame and any-frame rows of a checkpoint with and without the mirror correction.

    PYTHONPATH=. python docs/any_frame/mirror/rows.py SPLIT CHECKPOINT SETS N [FRAMES]

SETS: comma-separated test sets of the anyframe preset (gt, ood_gt), the first N objects of
each; FRAMES: given,any (default both). The checkpoint's own refinement passes and snapping.
Given: the generator's frame as is (rows ``gt``, ``ood_gt``); any: every object at its
``frame.random_frame`` with 16 yaw hypotheses (rows ``*_anyframe``). Moved part placed /
untouched kept, one motion, then won / lost objects against no correction.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.inference import Repairer
from repair_jax.repair.mirror import mirror_repair
from repair_jax.repair.refine import refined_predictor

split, ck, sets, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
frames = sys.argv[5].split(",") if len(sys.argv) > 5 else ["given", "any"]
config = dataclasses.replace(  # gt and ood_gt only, built in this process (no main guard)
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
t0 = time.time()
print(machine_description(), ck, flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
r, snap = int(raw.refine), bool(raw.snap)
print(f"refine {r} snap {snap}", flush=True)


def line(name, nb, what, m0, m1):
    a, b = m0["moved_success"], m1["moved_success"]
    won, lost = int(np.nansum(b > a)), int(np.nansum(b < a))
    print(
        f"{split} {name} n={nb} {what}: moved {np.nanmean(a):.4f} -> {np.nanmean(b):.4f} (won {won}, lost {lost}), untouched {np.nanmean(m0['untouched_success']):.4f} -> {np.nanmean(m1['untouched_success']):.4f} ({time.time() - t0:.0f} s)",
        flush=True,
    )


for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    nb = batch.points.shape[0]
    if "given" in frames:
        fn = refined_predictor(predict, raw.budgets, passes=r, moved_parts="one")
        parts = []
        for s in range(0, nb, 16):
            chunk = repair.RepairBatch(*(np.asarray(f)[s : s + 16] for f in batch))
            t, q = map(np.asarray, fn(chunk))
            t1 = time.time()
            fit = mirror_repair(
                chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers, t, q
            )
            parts.append((t, q, fit.translation, fit.quaternion, time.time() - t1))
        cat = lambda k: np.concatenate([p[k] for p in parts])
        m0, m1 = batch_metrics(batch, cat(0), cat(1)), batch_metrics(batch, cat(2), cat(3))
        line(name, nb, f"given (mirror {sum(p[4] for p in parts):.0f} s)", m0, m1)
    if "any" in frames:
        seed = run.test_seed(config, name.startswith("ood"))
        ms = []
        for mirror in (False, True):
            t1 = time.time()
            ms.append(
                F.evaluate_any_frame(
                    predict,
                    batch,
                    raw.budgets,
                    16,
                    hypotheses=16,
                    seed=seed,
                    modes=("one",),
                    refine=r,
                    snap=snap,
                    mirror=mirror,
                )["one"]
            )
            print(f"  any mirror={mirror}: {time.time() - t1:.0f} s", flush=True)
        a, b = ms
        print(
            f"{split} {name} n={nb} any: moved {a['moved_success']:.4f} -> {b['moved_success']:.4f}, untouched {a['untouched_success']:.4f} -> {b['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
            flush=True,
        )
