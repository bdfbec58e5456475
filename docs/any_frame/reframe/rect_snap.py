# ruff: noqa
"""Snapping that drops the chosen hypothesis when the plan of what stays is rectangular.

    PYTHONPATH=. python docs/any_frame/reframe/rect_snap.py SPLIT CHECKPOINT SETS N REFINE TAU
    PYTHONPATH=. python docs/any_frame/reframe/rect_snap.py real_meshes ARGS...   # TAU 0.9

``frame._snapped`` as shipped with one change (made by wrapping ``frame.snapped_yaws``, which
records each plan, and ``frame._scores``, whose call from the snapping scores the six candidates): where the convex hull of the x/y projection of the segments
the chosen repair leaves in place fills at least TAU of its minimum-area rectangle, the chosen
hypothesis is left out and the best of the five snapped yaws kept (a rectangular plan faces one
of its rectangle's quarter turns). Any frame, 16 hypotheses, one motion.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.facing import MIN_POINTS, SNAPPED_YAWS, convex_hull_2d, min_area_yaw
from repair_jax.repair.inference import Repairer

TAU = 0.9 if sys.argv[1] == "real_meshes" else float(sys.argv[6])


def rectangularity(points):
    p = np.asarray(points, np.float64)[:, :2]
    h = convex_hull_2d(p)
    if len(h) < 3:
        return 0.0
    x, y = h[:, 0], h[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    yaw = min_area_yaw(p)
    c, s = np.cos(yaw), np.sin(yaw)
    xr, yr = x * c - y * s, x * s + y * c
    return area / ((xr.max() - xr.min()) * (yr.max() - yr.min()))


RECT = []  # rectangularity of every snapped object, in order
PENDING = []  # of the objects of the snapping in progress


def snapped_yaws(observed, staying, repaired, chosen_yaw, tilt=None):
    """The library's, recording the rectangularity of the plan it aligns to (same fallback)."""
    stay = np.asarray(staying, np.float64).reshape(-1, 3)
    PENDING.append(rectangularity(stay if len(stay) >= MIN_POINTS else observed))
    return library_snapped_yaws(observed, staying, repaired, chosen_yaw, tilt)


def scores(*args, first=None, **kwargs):
    """The library's; for the snapping's candidates (the call that passes ``first``), the
    chosen hypothesis (each object's first of six) left out where the plan is rectangular."""
    score = library_scores(*args, first=first, **kwargs)
    if first is None or not PENDING:
        return score
    rect = np.asarray(PENDING)
    PENDING.clear()
    RECT.extend(rect)
    score = np.array(score).reshape(len(rect), 1 + SNAPPED_YAWS)
    score[rect >= TAU, 0] = np.inf
    return score.reshape(-1)


library_snapped_yaws, library_scores = F.snapped_yaws, F._scores
F.snapped_yaws, F._scores = snapped_yaws, scores
if sys.argv[1] == "real_meshes":  # the real-mesh experiment with this snapping, TAU 0.9
    import runpy

    sys.argv = ["experiments.real_meshes"] + sys.argv[2:]
    runpy.run_module("experiments.real_meshes", run_name="__main__")
    sys.exit()
split, ck, sets, n, refine = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    int(sys.argv[5]),
)
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), ck, "tau", TAU, flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
t0 = time.time()
for name in sets.split(","):
    RECT.clear()
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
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
    r = np.asarray(RECT)
    print(
        f"{split} {name} n={len(batch.points)} any refine {refine} snap, chosen dropped where rectangularity >= {TAU}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f}; rectangular {np.mean(r >= TAU):.3f} (rectangularity quartiles {np.round(np.quantile(r, [0.25, 0.5, 0.75]), 3)}) ({time.time() - t0:.0f} s)",
        flush=True,
    )
