# ruff: noqa
"""Which segment does the one-motion prior keep? The shipped rule keeps the segment the model
moves most. Here the two segments it moves most are both tried (each alone, with the segments
its motion carries), each scored as the yaw hypotheses are (the motion asked of the segments it
drops plus the motion the model asks of its repair in a second pass), and the lower score kept.
Generator's frame, one pass (no refinement, no hypotheses).

    PYTHONPATH=. python docs/any_frame/segment_choice/probe.py SPLIT CHECKPOINT SETS N
"""

import sys, time, warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, "docs/any_frame/precision")
import dataclasses
import numpy as np
import jax.numpy as jnp
from experiments.repair import presets, run
from repair_jax import geometry, repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer

split, ck, sets, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
t0 = time.time()
print(machine_description(), ck, flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)


def displacement(b, t, q):
    """[B, P] mean point displacement of every segment under (t, q); -1 for padding."""
    pts, pm, km, c = (jnp.asarray(x) for x in (b.points, b.point_mask, b.part_mask, b.centers))
    moved = geometry.apply_pose_about(pts, c, jnp.asarray(t), jnp.asarray(q))
    w = (pm & km[..., None]).astype(pts.dtype)
    d = jnp.sum(jnp.linalg.norm(moved - pts, axis=-1) * w, -1) / jnp.maximum(jnp.sum(w, -1), 1.0)
    return np.where(np.asarray(km), np.asarray(d), -1.0)


def one(b, t, q):
    return tuple(
        np.asarray(x)
        for x in keep_one_motion(
            *(jnp.asarray(x) for x in (b.points, b.point_mask, b.part_mask, b.centers, t, q))
        )
    )


def score(b, t_raw, q_raw, tc, qc):
    """Motion asked of the segments candidate (tc, qc) drops, plus its second pass."""
    kept = np.any(tc != 0, -1) | np.any(qc != np.array([1, 0, 0, 0], np.float32), -1)
    pts, pm, km, c = (np.asarray(x) for x in (b.points, b.point_mask, b.part_mask, b.centers))
    moved = np.asarray(
        geometry.apply_pose_about(
            jnp.asarray(pts), jnp.asarray(c), jnp.asarray(t_raw), jnp.asarray(q_raw)
        )
    )
    w = (pm & km[..., None]).astype(np.float32)
    disp = np.linalg.norm(moved - pts, axis=-1) * w * (~kept)[..., None]
    residual = disp.sum((-2, -1)) / np.maximum(w.sum((-2, -1)), 1.0)
    second = F.second_pass_motion(predict, b, tc, qc, raw.budgets)
    return residual + second


for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    nb = batch.points.shape[0]
    ts, qs = [], []
    for s in range(0, nb, 16):
        chunk = repair.RepairBatch(*(np.asarray(f)[s : s + 16] for f in batch))
        t, q = predict(chunk)
        ts.append(np.asarray(t))
        qs.append(np.asarray(q))
    t, q = np.concatenate(ts), np.concatenate(qs)
    ta, qa = one(batch, t, q)  # the shipped rule
    d = displacement(batch, t, q)
    top = np.argmax(d, -1)
    t2, q2 = t.copy(), q.copy()
    t2[np.arange(nb), top] = 0.0
    q2[np.arange(nb), top] = (1, 0, 0, 0)
    tb, qb = one(batch, t2, q2)  # the runner-up segment's motion alone
    sa, sb = [], []
    for s in range(0, nb, 16):
        sl = slice(s, s + 16)
        chunk = repair.RepairBatch(*(np.asarray(f)[sl] for f in batch))
        sa.append(score(chunk, t[sl], q[sl], ta[sl], qa[sl]))
        sb.append(score(chunk, t[sl], q[sl], tb[sl], qb[sl]))
    sa, sb = np.concatenate(sa), np.concatenate(sb)
    ma, mb = batch_metrics(batch, ta, qa), batch_metrics(batch, tb, qb)
    pa, pb = np.asarray(ma["moved_success"]), np.asarray(mb["moved_success"])
    ua, ub = np.asarray(ma["untouched_success"]), np.asarray(mb["untouched_success"])
    pick_b = sb < sa
    pc = np.where(pick_b, pb, pa)
    uc = np.where(pick_b, ub, ua)
    ratio = d[np.arange(nb), np.argsort(d, -1)[:, -2]] / d[np.arange(nb), top]
    print(
        f"{split} {name} n={nb}: largest motion {np.nanmean(pa):.4f} / {np.nanmean(ua):.4f}; "
        f"runner-up {np.nanmean(pb):.4f} / {np.nanmean(ub):.4f}; lower score {np.nanmean(pc):.4f} / "
        f"{np.nanmean(uc):.4f} (runner-up kept in {int(pick_b.sum())}: won {int(np.sum(pick_b & (pb > pa)))}, "
        f"lost {int(np.sum(pick_b & (pb < pa)))}); oracle of the two {np.nanmean(np.maximum(pa, pb)):.4f}; "
        f"runner-up/top motion median {np.median(ratio):.2f} ({time.time() - t0:.0f} s)",
        flush=True,
    )
