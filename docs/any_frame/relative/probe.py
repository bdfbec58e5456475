# ruff: noqa
"""The one-motion prior relative to the rest (``relative_to_rest``) through the whole
inference of a checkpoint (its own settings: hypotheses, snapping, refinement, score), against
the poses as the model gives them: held-out test sets in the generator's frame and in the
evaluation's random frames, and the development meshes of the class (``experiments.real_meshes``'
protocol, as loaded and moved).

    PYTHONPATH=. python docs/any_frame/relative/probe.py SPLIT CHECKPOINT SETS N REAL_SEEDS
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.real_meshes import manifest as man
from experiments.real_meshes import run as real
from experiments.real_meshes.presets import default as real_default
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair import inference as I

LABEL = {"chairs": "chair", "tables": "table", "mugs": "mug"}


def repairer(ck, relative, frame="auto"):
    one_motion = "relative" if relative else "own"  # explicit: `mugs` records "relative"
    return I.Repairer.from_pretrained(ck, moved_parts="one", frame=frame, one_motion=one_motion)


def cell(m):
    return f"{100 * np.nanmean(m['moved_success']):.1f}% / {100 * np.nanmean(m['untouched_success']):.1f}%"


def framed_metrics(rep, batch, seed0):
    frames = [F.random_frame(seed0 + i) for i in range(batch.points.shape[0])]
    framed = repair.stack(
        [F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, rep.budgets) for i, fr in enumerate(frames)]
    )
    t, q = real.predict(rep, framed)
    back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
    return repair.batch_metrics(batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))


t0 = time.time()
split, ck, sets, n, seeds = sys.argv[1], sys.argv[2], sys.argv[3].split(","), int(sys.argv[4]), int(sys.argv[5])
print(machine_description(), split, ck, flush=True)
print("moved part placed / untouched kept, one motion; own poses -> relative to the rest", flush=True)
reps = {r: repairer(ck, r) for r in (False, True)}
given = {r: repairer(ck, r, frame="given") for r in (False, True)}
if n:
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1, coacd_test_objects=64 if "coacd" in sets else 0, crease_test_objects=0)
    tests = run.test_sets(config, "cache", progress=False)
    seed0 = run.test_seed(config, False)
    for name in sets:
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        g = [cell(repair.batch_metrics(batch, *real.predict(given[r], batch))) for r in (False, True)]
        a = [cell(framed_metrics(reps[r], batch, seed0)) for r in (False, True)]
        print(f"{name} ({batch.points.shape[0]}): generator's frame {g[0]} -> {g[1]}; any frame {a[0]} -> {a[1]} ({time.time() - t0:.0f} s)", flush=True)
if seeds:
    cfg = dataclasses.replace(real_default(), seeds=seeds)
    for entry in man.read_manifest("../shared/real_meshes"):
        if entry.label != LABEL[split]:
            continue
        obj, _, _ = man.load_entry(entry, groups_parts=cfg.groups_parts)
        if obj.num_parts < 2:
            continue
        out = []
        for r in (False, True):
            row, _ = real.repair_scores(obj, reps[r], cfg)
            out.append([f"{100 * np.nanmean(row[f]['moved_success']):.0f}% / {100 * np.nanmean(row[f]['untouched_success']):.0f}%" for f in ("loaded", "moved")])
        print(f"real {entry.name}: as loaded {out[0][0]} -> {out[1][0]}; moved {out[0][1]} -> {out[1][1]}", flush=True)
print(f"({time.time() - t0:.0f} s)", flush=True)
