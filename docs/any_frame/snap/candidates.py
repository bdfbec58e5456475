# ruff: noqa
"""Probe: candidate yaws from the minimum-area rectangle of (a) the segments the chosen repair
leaves in place, (b) the repaired cloud; score them like the 16 hypotheses; record per-object
success of every candidate (refined when REFINE > 0).

    PYTHONPATH=. python docs/any_frame/snap/candidates.py SPLIT CHECKPOINT SET N REFINE OUT.npz
    python docs/any_frame/snap/choose.py OUT.npz

Candidates per object: 0 the shipped choice of the 16 hypotheses, 1-4 the quarter turns of the
minimum-area-rectangle yaw of the segments it leaves in place, 5 the quarter turn of the
repaired cloud's rectangle nearest the chosen yaw (rectangles on a 0.25-degree grid here; the
library's repair_jax.repair.facing.min_area_yaw is exact). "score": residual + second pass of
the first-pass poses; "post": residual of the first pass + second pass of the refined repair.
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair, geometry
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair import refine as R
from repair_jax.repair.evaluate import keep_one_motion, one_motion_segments
from repair_jax.repair.inference import Repairer

split, ck, name, n, refine, out = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    int(sys.argv[5]),
    sys.argv[6],
)
config = dataclasses.replace(presets.anyframe(), split=split, workers=1)  # no main guard: no spawn
t0 = time.time()
print(machine_description(), flush=True)
tests = run.test_sets(config, "cache", progress=False)
batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
n = batch.points.shape[0]
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
B = raw.budgets
seed = run.test_seed(config, name.startswith("ood"))
A = np.linspace(0, np.pi / 2, 360, endpoint=False)


def mar(p):
    c, s = np.cos(A), np.sin(A)
    x = p[:, 0][None] * c[:, None] - p[:, 1][None] * s[:, None]
    y = p[:, 0][None] * s[:, None] + p[:, 1][None] * c[:, None]
    area = (x.max(1) - x.min(1)) * (y.max(1) - y.min(1))
    return A[int(np.argmin(area))], 1 - area.min() / max(area.max(), 1e-12)


wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi
H = 6
S, SC, CONF, ERR, POST = [], [], [], [], []
for start in range(0, n, 16):
    chunk = repair.RepairBatch(*(np.asarray(f)[start : start + 16] for f in batch))
    m = chunk.points.shape[0]
    frames = [F.random_frame(seed + start + i) for i in range(m)]
    framed = repair.stack(
        [
            F.to_frame(repair.RepairBatch(*(f[i] for f in chunk)), fr, B)
            for i, fr in enumerate(frames)
        ]
    )
    pred = F.predict_any_frame(predict, framed, B, hypotheses=16)
    exs, cfr = [], []
    for i in range(m):
        one = repair.RepairBatch(*(np.asarray(f)[i] for f in framed))
        args = [jnp.asarray(x) for x in (one.points, one.point_mask, one.part_mask, one.centers)]
        ti, qi = jnp.asarray(pred.translations[i]), jnp.asarray(pred.quaternions[i])
        mask = np.asarray(one_motion_segments(*args, ti, qi))
        stay = np.asarray(one.part_mask) & ~mask
        p = np.asarray(one.points)[stay][np.asarray(one.point_mask)[stay]]
        if len(p) < 3:
            p = F.observed_points(one)
        au, cu = mar(p)
        kt, kq = keep_one_motion(*args, ti, qi)
        rep = np.asarray(geometry.apply_pose_about(args[0], args[3], kt, kq))
        pr = rep[np.asarray(one.part_mask)][np.asarray(one.point_mask)[np.asarray(one.part_mask)]]
        ar, cr = mar(pr)
        y0 = pred.frames[i].yaw
        cands = [y0] + [au + np.pi / 2 * k for k in range(4)]
        rr = ar + np.pi / 2 * np.arange(4)
        cands.append(float(rr[np.argmin(np.abs(wrap(rr - y0)))]))
        e = lambda y: np.degrees(abs((y + frames[i].yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4))
        ERR.append([e(y) for y in cands])
        CONF.append([cu, cr, np.degrees(min(abs(wrap(au + np.pi / 2 * k - y0)) for k in range(4)))])
        obs = F.observed_points(one)
        for y in cands:
            fr = F.bbox_frame(obs, float(y))
            exs.append(F.to_frame(one, fr, B))
            cfr.append(fr)
    st = repair.RepairBatch(*(np.stack(f) for f in zip(*exs)))
    t, q = predict(st)
    t, q = np.asarray(t), np.asarray(q)
    args = [jnp.asarray(x) for x in (st.points, st.point_mask, st.part_mask, st.centers)]
    sc = np.asarray(F._residual(*args, jnp.asarray(t), jnp.asarray(q))) + np.asarray(
        F.second_pass_motion(predict, st, t, q, B)
    )
    kept = None
    if refine:
        t, q, kept = R.refine_poses(predict, st, t, q, B, passes=refine)
        kt_, kq_ = R.keep_refined(t, q, kept)
        res0 = np.asarray(
            F._residual(
                *args,
                jnp.asarray(np.asarray(predict(st)[0])),
                jnp.asarray(np.asarray(predict(st)[1])),
            )
        )
        post = res0 + np.asarray(F.second_pass_motion(predict, st, kt_, kq_, B))
    else:
        post = sc
    POST.append(post.reshape(m, H))
    for i in range(m):
        row = []
        for k in range(H):
            j = i * H + k
            tb, qb = F.poses_from_frame(t[j], q[j], cfr[j])
            tb, qb = F.poses_from_frame(tb, qb, frames[i])
            o = repair.RepairBatch(*(f[i : i + 1] for f in chunk))
            if kept is None:
                kt, kq = keep_one_motion(
                    o.points, o.point_mask, o.part_mask, o.centers, tb[None], qb[None]
                )
            else:
                kt, kq = R.keep_refined(tb[None], qb[None], np.asarray(kept[j])[None])
            mm = repair.batch_metrics(o, np.asarray(kt), np.asarray(kq))
            row.append([mm["moved_success"][0], mm["untouched_success"][0]])
        S.append(row)
    SC.append(sc.reshape(m, H))
    s = np.array(S, float)
    print(
        start + m,
        "shipped choice placed",
        np.nanmean(s[:, 0, 0]).round(3),
        f"{time.time() - t0:.0f}s",
        flush=True,
    )
np.savez(
    out,
    succ=np.array(S, float),
    score=np.concatenate(SC),
    conf=np.array(CONF),
    err=np.array(ERR),
    post=np.concatenate(POST),
)
print(f"{time.time() - t0:.0f}s")
