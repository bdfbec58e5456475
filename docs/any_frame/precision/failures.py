# ruff: noqa
"""Per-object failures of two checkpoints on the held-out gt test set, generator's frame, one motion.

    git archive 97b3845 repair_jax/checkpoints | tar -x -C /tmp/old   # the generator-frame models
    PYTHONPATH=. python docs/any_frame/precision/failures.py chairs 128 /tmp/old/repair_jax/checkpoints/chairs chairs

Prints each model's moved-part success, then every object that either model fails: its part
count, damaged points, mean damage displacement, and per model success / rotation error (deg) /
translation error of the moved part.
"""

import sys, warnings

warnings.filterwarnings("ignore")
import numpy as np
from repair_jax import parts as parts_lib
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refined_predictor
from _gt import gt_batch  # this folder's shared loading

split, n, cks = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
print(machine_description(), flush=True)
config, batch = gt_batch(split, n)
real = batch.point_mask & batch.part_mask[..., None]
disp = np.linalg.norm(batch.points - batch.target, axis=-1) * real
dmg_pts = (disp > 1e-6).sum((1, 2))
dmg_mag = disp.sum((1, 2)) / np.maximum(dmg_pts, 1)
nparts = batch.part_mask.sum(1)
out = {}
for ck in cks:
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    fn = refined_predictor(
        lambda b: raw._predict(b, raw._apply), raw.budgets, passes=0, moved_parts="one"
    )
    rows = []
    for chunk, r in parts_lib.chunks(batch, 16):
        t, q = fn(chunk)
        rows.append({k: v[:r] for k, v in repair.batch_metrics(chunk, t, q).items()})
    out[ck] = m = {k: np.concatenate([x[k] for x in rows]) for k in rows[0]}
    print(
        f"{ck}: moved part placed {m['moved_success'].mean():.4f}, untouched kept {np.nanmean(m['untouched_success']):.4f}"
    )
a, b = out[cks[0]]["moved_success"] > 0, out[cks[-1]]["moved_success"] > 0
print(
    f"both placed {(a & b).sum()}, first only {(a & ~b).sum()}, last only {(~a & b).sum()}, neither {(~a & ~b).sum()}"
)
for i in np.where(~a | ~b)[0]:
    cells = [
        f"{k}: ok={int(out[c]['moved_success'][i])} rot={out[c]['rotation_error_deg'][i]:.1f} tr={out[c]['translation_error'][i]:.3f}"
        for k, c in enumerate(cks)
    ]
    print(
        f"object {i}: {nparts[i]} parts, {dmg_pts[i]} damaged points, damage {dmg_mag[i]:.3f} | "
        + " | ".join(cells)
    )
