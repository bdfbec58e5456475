# ruff: noqa
"""Which held-out objects the facing-known and the any-frame repair disagree on, and the yaw
the any-frame repair chose (its error against the object's facing, degrees).

    PYTHONPATH=. python docs/any_frame/reframe/yaws.py SPLIT CHECKPOINT N REFINE

The first N ``gt`` objects; refinement passes REFINE, reframed; any frame snapped.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.refine import keep_refined
from repair_jax.repair.inference import Repairer
from repair_jax.machine import machine_description

split, ck, n, refine = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
print(machine_description(), flush=True)
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests["gt"]))
seed = run.test_seed(config, False)
out = []
for start in range(0, n, 16):
    chunk = repair.RepairBatch(*(np.asarray(f)[start : start + 16] for f in batch))
    res = {}
    for how in ("facing", "any"):
        frames = [
            F.random_frame(seed + start + i) if how == "any" else F.Frame(0.0, 1.0, np.zeros(3))
            for i in range(len(chunk.points))
        ]
        framed = repair.RepairBatch(
            *(
                np.stack(f)
                for f in zip(
                    *[
                        F.to_frame(repair.RepairBatch(*(f[i] for f in chunk)), fr, raw.budgets)
                        for i, fr in enumerate(frames)
                    ]
                )
            )
        )
        pred = F.predict_any_frame(
            predict,
            framed,
            raw.budgets,
            hypotheses=16 if how == "any" else 1,
            refine=refine,
            snap=how == "any",
            reframe=True,
        )
        back = [
            F.poses_from_frame(pred.translations[i], pred.quaternions[i], fr)
            for i, fr in enumerate(frames)
        ]
        t = np.stack([b[0] for b in back])
        q = np.stack([b[1] for b in back])
        t, q = keep_refined(t, q, pred.kept)
        m = batch_metrics(chunk, t, q)
        err = [
            np.degrees(np.angle(np.exp(1j * (pred.frames[i].yaw + fr.yaw))))
            for i, fr in enumerate(frames)
        ]
        res[how] = (m["moved_success"], err)
    for i in range(len(chunk.points)):
        out.append((start + i, res["facing"][0][i], res["any"][0][i], res["any"][1][i]))
a = np.array(out)
print("facing", a[:, 1].mean(), "any", a[:, 2].mean())
for row in out:
    if row[1] != row[2]:
        print("obj %3d facing %d any %d yaw err %7.1f" % (row[0], row[1], row[2], row[3]))
e = np.abs(a[:, 3])
print(
    "yaw err (deg) of any-frame successes: quantiles",
    np.round(np.quantile(e[a[:, 2] == 1], [0.5, 0.9, 1]), 1),
    "failures",
    np.round(np.sort(e[a[:, 2] == 0]), 1),
)
