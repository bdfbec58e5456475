# ruff: noqa
"""Snapping that drops the chosen hypothesis when the plan of what stays is rectangular.

    PYTHONPATH=. python docs/any_frame/reframe/rect_snap.py SPLIT CHECKPOINT SETS N REFINE TAU
    PYTHONPATH=. python docs/any_frame/reframe/rect_snap.py real_meshes ARGS...   # TAU 0.9

``frame._snapped`` with one change: where the convex hull of the x/y projection of the segments
the chosen repair leaves in place fills at least TAU of its minimum-area rectangle, the chosen
hypothesis is left out and the best of the five snapped yaws kept (a rectangular plan faces one
of its rectangle's quarter turns). Any frame, 16 hypotheses, one motion.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
import jax.numpy as jnp
from experiments.repair import presets, run
from repair_jax import repair, geometry
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.facing import SNAPPED_YAWS, snapped_yaws, convex_hull_2d, min_area_yaw
from repair_jax.repair.evaluate import one_motion_segments
from repair_jax.repair.refine import keep_refined, refine_poses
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


RECT = []


def _snapped(predicts, batch, chosen_batch, t, q, chosen, budgets, passes, refine, contraction):
    predict, again = predicts
    fields = (chosen_batch.points, chosen_batch.point_mask, chosen_batch.part_mask)
    pts, pm, km = (np.asarray(f) for f in fields)
    c = np.asarray(chosen_batch.centers)
    moving = np.asarray(one_motion_segments(*(jnp.asarray(x) for x in (pts, pm, km, c)), t, q))
    kt, kq = keep_refined(t, q, moving)
    repaired = np.asarray(geometry.apply_pose_about(pts, c, kt, kq))
    examples, frames, rect = [], [], []
    for i, fr in enumerate(chosen):
        one = type(batch)(*(np.asarray(f)[i] for f in batch))
        observed = F.observed_points(one)
        real = pm[i] & km[i][:, None]
        staying = fr.invert(pts[i][real & ~moving[i][:, None]])
        rect.append(rectangularity(staying if len(staying) >= 3 else observed))
        yaws = snapped_yaws(observed, staying, fr.invert(repaired[i][real]), fr.yaw, fr.tilt)
        examples.append(type(batch)(*(np.asarray(f)[i] for f in chosen_batch)))
        frames.append(fr)
        for yaw in yaws:
            frames.append(F.bbox_frame(observed, float(yaw), fr.tilt))
            examples.append(F.to_frame(one, frames[-1], budgets))
    RECT.extend(rect)
    stacked = F._stack(batch, examples)
    per = 1 + SNAPPED_YAWS
    snaps = np.arange(len(examples)) % per != 0
    st, sq = predict(type(batch)(*(np.asarray(f)[snaps] for f in stacked)))
    ct = np.zeros((len(examples), *np.shape(t)[1:]), np.float32)
    cq = np.zeros((len(examples), *np.shape(q)[1:]), np.float32)
    ct[~snaps], cq[~snaps], ct[snaps], cq[snaps] = t, q, st, sq
    first, final, kept = (ct, cq), (ct, cq), None
    if refine:
        ct, cq, kept = refine_poses(
            again, stacked, ct, cq, budgets, passes=refine, contraction=contraction
        )
        final = keep_refined(ct, cq, kept)
    score = F._scores(predict, stacked, *final, budgets, passes, first=first).reshape(
        len(chosen), per
    )
    score[np.asarray(rect) >= TAU, 0] = np.inf  # a rectangular plan: trust its rectangle
    best = np.arange(len(chosen)) * per + np.argmin(score, axis=1)
    kept = None if kept is None else np.asarray(kept)[best]
    return np.asarray(ct)[best], np.asarray(cq)[best], kept, [frames[j] for j in best]


F._snapped = _snapped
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
