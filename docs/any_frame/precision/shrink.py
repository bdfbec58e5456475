# ruff: noqa
"""Where the shipped chairs' moved part misses: along its long axis or across, and how far the
kept motion goes of the way; then a global gain on the kept motion (translation, and rotation
angle too). Generator's frame, one pass, one motion, the held-out gt set.

    PYTHONPATH=. python docs/any_frame/precision/shrink.py chairs 128 CHECKPOINT

shrink = (achieved centroid motion . needed) / |needed|^2 of the damaged segment; elongation =
sqrt of the ratio of its two largest principal variances. Output: shrink_chairs.txt.
"""

import sys, warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, "docs/any_frame/precision")
import numpy as np
from repair_jax import parts as parts_lib, repair, geometry
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refined_predictor
from _gt import gt_batch
from repair_jax.machine import machine_description

print(machine_description(), "|", " ".join(sys.argv[1:]), flush=True)
split, n, ck = sys.argv[1], int(sys.argv[2]), sys.argv[3]
config, batch = gt_batch(split, n)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
fn = refined_predictor(
    lambda b: raw._predict(b, raw._apply), raw.budgets, passes=0, moved_parts="one"
)
T, Q, M = [], [], []
for chunk, r in parts_lib.chunks(batch, 16):
    t, q = fn(chunk)
    T.append(np.asarray(t)[:r])
    Q.append(np.asarray(q)[:r])
    M.append({k: v[:r] for k, v in repair.batch_metrics(chunk, t, q).items()})
t = np.concatenate(T)
q = np.concatenate(Q)
ok = np.concatenate([m["moved_success"] for m in M]) > 0
rep = np.asarray(geometry.apply_pose_about(batch.points, batch.centers, t, q))
real = batch.point_mask & batch.part_mask[..., None]
gap = np.linalg.norm(batch.points - batch.target, axis=-1) * real
rows = []
for i in range(len(t)):
    s = int(np.argmax(gap[i].max(-1)))
    m = real[i, s]
    tg, dm, rp = batch.target[i, s][m], batch.points[i, s][m], rep[i, s][m]
    c = tg.mean(0)
    x = tg - c
    w, v = np.linalg.eigh(x.T @ x / len(x))
    ax = v[:, -1]
    elong = np.sqrt(w[-1] / max(w[-2], 1e-12))
    d = c - dm.mean(0)
    a = rp.mean(0) - dm.mean(0)
    e = rp.mean(0) - c
    along = abs(e @ ax)
    across = np.linalg.norm(e - (e @ ax) * ax)
    shrink = (a @ d) / max(d @ d, 1e-12)
    rows.append((ok[i], elong, along, across, shrink, np.linalg.norm(d), np.linalg.norm(e)))
r = np.array(rows)
for name, sel in [("placed", r[:, 0] > 0), ("failed", r[:, 0] == 0)]:
    x = r[sel]
    print(
        f"{name} {sel.sum()}: elongation median {np.median(x[:, 1]):.2f}; centroid error median {np.median(x[:, 6]):.3f} "
        f"(along axis {np.median(x[:, 2]):.3f}, across {np.median(x[:, 3]):.3f}); shrink median {np.median(x[:, 4]):.2f} "
        f"[q25 {np.quantile(x[:, 4], 0.25):.2f}, q75 {np.quantile(x[:, 4], 0.75):.2f}]"
    )
print("failed rows: elong along across shrink |needed| |err|")
for x in r[r[:, 0] == 0]:
    print(" ".join(f"{v:.3f}" for v in x[1:]))


def qpow(q, g):
    w = np.clip(q[..., :1], -1, 1)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2 * np.arctan2(s, w)
    axis = v / np.maximum(s, 1e-12)
    return np.concatenate([np.cos(g * ang / 2), axis * np.sin(g * ang / 2)], -1)


for g in [1.0, 1.1, 1.2, 1.3, 1.5]:
    for rot in (False, True):
        if g == 1.0 and rot:
            continue
        tg, qg = t * g, (qpow(q, g) if rot else q)
        ms, us = [], []
        for k in range(0, len(t), 16):
            sl = slice(k, k + 16)
            chunk = repair.RepairBatch(*(np.asarray(f)[sl] for f in batch))
            m = repair.batch_metrics(chunk, tg[sl], qg[sl])
            ms.append(m["moved_success"])
            us.append(m["untouched_success"])
        print(
            f"gain {g} rotation scaled {rot}: placed {np.concatenate(ms).mean():.4f} kept {np.nanmean(np.concatenate(us)):.4f}"
        )
