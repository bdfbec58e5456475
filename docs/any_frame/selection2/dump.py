# ruff: noqa: E402, B905, E501, UP031
"""Per-hypothesis data for selection analysis: success, scores, chosen segment, poses back."""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from repair_jax import repair
from repair_jax.data import shapes
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import mean_motion

label, n, ck, K, seed0 = (
    sys.argv[1],
    int(sys.argv[2]),
    sys.argv[3],
    int(sys.argv[4]),
    int(sys.argv[5]),
)
out = sys.argv[6]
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
examples, cfr = F.canonical_batches(moved, F.yaw_hypotheses(K), B)
st = repair.RepairBatch(*(np.stack(f) for f in zip(*examples)))
predict = lambda b: raw._predict(b, raw._apply_holding_all)
t, q = predict(st)
pts, pm, km, c = map(jnp.asarray, (st.points, st.point_mask, st.part_mask, st.centers))
res = np.asarray(F._residual(pts, pm, km, c, jnp.asarray(t), jnp.asarray(q))).reshape(n, K)
sec = np.asarray(F.second_pass_motion(predict, st, t, q, B)).reshape(n, K)
kt, kq = repair.keep_one_motion(pts, pm, km, c, jnp.asarray(t), jnp.asarray(q))
kt, kq = np.asarray(kt), np.asarray(kq)
moving = np.linalg.norm(kt, axis=-1) + np.abs(1 - np.abs(kq[..., 0]))
first = np.asarray(  # the motion the kept repair makes (docs/any_frame/ratio/)
    mean_motion(pts, pm & km[..., None], c, jnp.asarray(kt), jnp.asarray(kq))
).reshape(n, K)
seg = moving.argmax(-1).reshape(n, K)
succ = np.zeros((n, K))
untouched = np.zeros((n, K))
det = np.zeros((n, K))
TB = np.zeros((n, K) + kt.shape[1:])
QB = np.zeros((n, K) + kq.shape[1:])
for i in range(n):
    one = repair.RepairBatch(*(f[i : i + 1] for f in batch))
    for k in range(K):
        j = i * K + k
        tb, qb = F.poses_from_frame(kt[j], kq[j], cfr[j])
        tb, qb = F.poses_from_frame(tb, qb, frames[i])
        TB[i, k], QB[i, k] = tb, qb
        m = repair.batch_metrics(one, tb[None], qb[None])
        succ[i, k] = m["moved_success"][0]
        untouched[i, k] = m["untouched_success"][0]
        det[i, k] = m["detected"][0]
np.savez(
    out,
    succ=succ,
    res=res,
    sec=sec,
    first=first,
    seg=seg,
    TB=TB,
    QB=QB,
    truth_seg=np.array([0]),
    part_mask=np.asarray(batch.part_mask),
    yaw=np.array([f.yaw for f in frames]),
    untouched=untouched,
    det=det,
)
print(
    label,
    n,
    K,
    "oracle",
    succ.max(1).mean(),
    "res+sec",
    succ[np.arange(n), (res + sec).argmin(1)].mean(),
    f"{time.time() - t0:.0f}s",
)
