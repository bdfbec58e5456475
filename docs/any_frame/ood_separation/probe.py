# ruff: noqa
"""What separates a redundant part from the damaged one (issue 14, Deliver 3): a measurement.

    PYTHONPATH=. python docs/any_frame/ood_separation/probe.py SPLIT CHECKPOINT [N]

On the first N (default 64) objects of the anyframe preset's ``ood_gt`` test set (the generator's
frame, ``gt`` parts: slot i is part i, the redundant legs / handles are the last ``extra`` parts),
for the checkpoint's raw prediction with one motion kept (``keep_one_motion``):
1. which segment the kept motion moves: the damaged one, a redundant one or another part, and
   how often the damaged part is placed (objects with more parts than slots, merged, are left
   out: their slots are not their parts);
2. per segment of the *damaged input*, its contact gap (the smallest distance from its points to
   any other segment's points): damaged, redundant and other segments, at a few thresholds.
"""

import dataclasses, sys, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import geometry, repair
from repair_jax.data import datasets, shapes
from repair_jax.machine import machine_description
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer

split, ck = sys.argv[1], sys.argv[2]
n = int(sys.argv[3]) if len(sys.argv) > 3 else 64
config = dataclasses.replace(  # ood_gt only, built in this process (no main guard)
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), ck, flush=True)
batch = run.test_sets(config, "cache", progress=False)["ood_gt"]
batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in batch))
seed = run.test_seed(config, True)
r = Repairer.from_pretrained(ck, moved_parts="one", batch_size=16, frame="given", refine=0)
t, q = r._predict(batch, r._apply)
t1, q1 = keep_one_motion(batch.points, batch.point_mask, batch.part_mask, batch.centers, t, q)
t1, q1 = np.asarray(t1), np.asarray(q1)
moved = np.asarray(geometry.apply_pose_about(batch.points, batch.centers, t1, q1))
m = batch_metrics(batch, t1, q1)
ident = batch_metrics(batch, np.zeros_like(t1), np.broadcast_to([1.0, 0, 0, 0], q1.shape))
pm = batch.point_mask & batch.part_mask[..., None]
disp_true = np.where(pm, np.linalg.norm(batch.target - batch.points, axis=-1), 0).max(-1)
disp_pred = np.where(pm, np.linalg.norm(moved - batch.points, axis=-1), 0).sum(-1) / np.maximum(
    pm.sum(-1), 1
)

kinds = {"damaged": [], "redundant": [], "other": []}
picked = {"damaged": 0, "redundant": 0, "other": 0, "none": 0}
placed_by_pick = {"damaged": 0, "redundant": 0, "other": 0, "none": 0}
identity_by_pick = {"damaged": 0, "redundant": 0, "other": 0, "none": 0}
merged = 0
for i in range(n):
    label, obj_seed, extra = datasets.object_spec(split, i, seed, True)
    P = int(batch.part_mask[i].sum())
    if shapes.generate(label, obj_seed, extra_parts=extra).num_parts != P:
        merged += 1  # more parts than slots: merged, slot i is no longer part i
        continue
    kind = np.array(["other"] * P, dtype=object)
    kind[P - extra :] = "redundant"
    dmg = int(np.argmax(disp_true[i][:P]))
    kind[dmg] = "damaged"
    pts = [batch.points[i, s][batch.point_mask[i, s]] for s in range(P)]
    for s in range(P):
        rest = np.concatenate([pts[o] for o in range(P) if o != s])
        d2 = ((pts[s][:, None, :] - rest[None, :, :]) ** 2).sum(-1)
        kinds[kind[s]].append(float(np.sqrt(d2.min())))
    top = int(np.argmax(disp_pred[i][:P]))
    k = "none" if disp_pred[i][top] == 0 else kind[top]
    picked[k] += 1
    placed_by_pick[k] += float(m["moved_success"][i])
    identity_by_pick[k] += float(ident["moved_success"][i])
print(f"{split} ood_gt n={n}: moved part placed {np.nanmean(m['moved_success']):.4f}", flush=True)
print(f"left out of the counts below: {merged} objects whose parts were merged into the slots")
print(
    "segment the kept motion moves: "
    + ", ".join(
        f"{k} {v} (placed {placed_by_pick[k]:.0f}, by no repair {identity_by_pick[k]:.0f})"
        for k, v in picked.items()
    ),
    flush=True,
)
for k, gaps in kinds.items():
    g = np.asarray(gaps)
    cells = ", ".join(f"> {tau}: {np.mean(g > tau):.3f}" for tau in (0.002, 0.005, 0.01, 0.02))
    print(
        f"contact gap of {k} segments ({g.size}): median {np.median(g):.4f}; share {cells}",
        flush=True,
    )
