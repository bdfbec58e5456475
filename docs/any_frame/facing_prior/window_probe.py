# ruff: noqa
# any-frame rows with a "back on top" facing prior patched into the hypothesis scores
import dataclasses, os, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, sets, refine = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
WINDOW = float(os.environ.get("WINDOW", "60"))
THR = float(os.environ.get("THR", "0.1"))
TOP = float(os.environ.get("TOP", "0.75"))


def penalty(stacked):
    pts = np.asarray(stacked.points)
    m = np.asarray(stacked.point_mask) & np.asarray(stacked.part_mask)[..., None]
    out = np.zeros(pts.shape[0])
    for i in range(pts.shape[0]):
        p = pts[i][m[i]]
        z = p[:, 2]
        h = z.max() - z.min()
        top = p[z > z.min() + TOP * h]
        v = top[:, :2].mean(0) - p[:, :2].mean(0)
        s = np.linalg.norm(v) / max(np.ptp(p[:, :2], 0).max(), 1e-9)
        dev = abs(np.degrees(np.arctan2(v[0], -v[1])))
        if s >= THR and dev > WINDOW:
            out[i] = 1e6
    return out


orig = F._scores


def patched(predict, stacked, *a, **k):
    return orig(predict, stacked, *a, **k) + penalty(stacked)


if WINDOW < 180:
    F._scores = patched
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), ck, f"WINDOW {WINDOW} THR {THR} TOP {TOP} refine {refine}", flush=True)
t0 = time.time()
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
for name in sets.split(","):
    batch = tests[name]
    m = F.evaluate_any_frame(
        predict,
        batch,
        raw.budgets,
        16,
        hypotheses=16,
        seed=run.test_seed(config, name.startswith("ood")),
        modes=("one",),
        refine=refine,
        snap=True,
    )["one"]
    print(
        f"{split} {name} n={int(m['count'])} any snap prior: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
        flush=True,
    )
