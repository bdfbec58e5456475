# ruff: noqa: E402, B905, E501, UP031
"""Min-area-rectangle yaw hypotheses vs the 16 uniform ones."""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from repair_jax import repair
from repair_jax.data import shapes
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer, keep_one_motion

label, n, ck, seed0 = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
t0 = time.time()
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
B = raw.budgets
exs = [
    repair.make_repair_example(shapes.generate(label, seed0 + i), seed0 + i, budgets=B)
    for i in range(n)
]
batch = repair.stack(exs)
frames = [F.random_frame(seed0 + i) for i in range(n)]
moved = repair.stack([F.to_frame(e, fr, B) for e, fr in zip(exs, frames)])
predict = lambda b: raw._predict(b, raw._apply_holding_all)


def min_area_yaw(p, steps=360):
    a = np.linspace(0, np.pi / 2, steps, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    x = p[:, 0][None] * c[:, None] - p[:, 1][None] * s[:, None]
    y = p[:, 0][None] * s[:, None] + p[:, 1][None] * c[:, None]
    area = (x.max(1) - x.min(1)) * (y.max(1) - y.min(1))
    return a[int(np.argmin(area))]


def ang(a):  # wrap to (-pi/4, pi/4]
    return (a + np.pi / 4) % (np.pi / 2) - np.pi / 4


errs = []
for i in range(n):
    one = repair.RepairBatch(*(np.asarray(f)[i] for f in moved))
    th = min_area_yaw(F.observed_points(one))
    # bbox_frame turns points by R(yaw): the generator facing is at yaw = -Y (mod 2 pi)
    errs.append(np.degrees(ang(th - (-frames[i].yaw))))
errs = np.abs(np.array(errs))
print(
    "min-area yaw error mod 90 (deg): median",
    np.median(errs).round(2),
    "p90",
    np.percentile(errs, 90).round(2),
    "max",
    errs.max().round(2),
)


def run(yaws_fn, name):
    ex_all, fr_all, H = [], [], None
    for i in range(n):
        one = repair.RepairBatch(*(np.asarray(f)[i : i + 1] for f in moved))
        ex, fr = F.canonical_batches(one, yaws_fn(i), B)
        ex_all += ex
        fr_all += fr
        H = len(ex)
    st = repair.RepairBatch(*(np.stack(f) for f in zip(*ex_all)))
    t, q = predict(st)
    pts, pm, km, c = map(jnp.asarray, (st.points, st.point_mask, st.part_mask, st.centers))
    res = np.asarray(F._residual(pts, pm, km, c, jnp.asarray(t), jnp.asarray(q))).reshape(n, H)
    sec = np.asarray(F.second_pass_motion(predict, st, t, q, B)).reshape(n, H)
    kt, kq = keep_one_motion(pts, pm, km, c, jnp.asarray(t), jnp.asarray(q))
    kt, kq = np.asarray(kt), np.asarray(kq)
    succ = np.zeros((n, H))
    for i in range(n):
        o = repair.RepairBatch(*(f[i : i + 1] for f in batch))
        for k in range(H):
            j = i * H + k
            tb, qb = F.poses_from_frame(kt[j], kq[j], fr_all[j])
            tb, qb = F.poses_from_frame(tb, qb, frames[i])
            succ[i, k] = repair.batch_metrics(o, tb[None], qb[None])["moved_success"][0]
    sc = res + sec
    print(
        name,
        "H",
        H,
        "oracle",
        succ.max(1).mean().round(3),
        "res+sec",
        succ[np.arange(n), sc.argmin(1)].mean().round(3),
        "res",
        succ[np.arange(n), res.argmin(1)].mean().round(3),
        f"{time.time() - t0:.0f}s",
        flush=True,
    )
    return succ, res, sec


if len(sys.argv) > 5 and sys.argv[5] == "partvote":  # per-part minimum-area vote
    import importlib.util

    spec = importlib.util.spec_from_file_location("rb", "docs/any_frame/selection2/robust_lib.py")
    rb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rb)
    mar = [rb.robust_yaw(repair.RepairBatch(*(np.asarray(f)[i] for f in moved))) for i in range(n)]
    e = np.abs([np.degrees(ang(mar[i] + frames[i].yaw)) for i in range(n)])
    print("per-part vote yaw error > 5 deg:", (e > 5).mean())
else:
    mar = [
        min_area_yaw(F.observed_points(repair.RepairBatch(*(np.asarray(f)[i] for f in moved))))
        for i in range(n)
    ]
a = run(lambda i: mar[i] + np.pi / 2 * np.arange(4), "mar4")
b = run(lambda i: mar[i] + np.pi / 4 * np.arange(8), "mar8")
np.savez(f"/tmp/mar_{label}.npz", s4=a[0], r4=a[1], e4=a[2], s8=b[0], r8=b[1], e8=b[2], errs=errs)
