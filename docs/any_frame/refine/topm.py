# ruff: noqa
"""Probe: refine the top-M hypotheses and choose by the motion left after refinement."""

import sys, time, dataclasses, warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair, geometry
from repair_jax.repair import frame as F
from repair_jax.repair import refine as R
from repair_jax.repair.inference import Repairer

split, ck, name = sys.argv[1], sys.argv[2], sys.argv[3]
M, P = int(sys.argv[4]), int(sys.argv[5])
n = int(sys.argv[6]) if len(sys.argv) > 6 else 128
config = dataclasses.replace(presets.anyframe(), split=split, workers=1)  # no main guard: no spawn
t0 = time.time()
tests = run.test_sets(config, "cache", progress=False)
batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
n = batch.points.shape[0]
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
B = raw.budgets
K = 16
seed = run.test_seed(config, name.startswith("ood"))
frames = [F.random_frame(seed + i) for i in range(n)]
moved = repair.stack(
    [F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, B) for i, fr in enumerate(frames)]
)
examples, cfr = F.canonical_batches(moved, F.yaw_hypotheses(K), B)
st = repair.RepairBatch(*(np.stack(f) for f in zip(*examples)))
t, q = predict(st)
args = [jnp.asarray(x) for x in (st.points, st.point_mask, st.part_mask, st.centers)]
res = np.asarray(F._residual(*args, jnp.asarray(t), jnp.asarray(q))).reshape(n, K)
sec = np.asarray(F.second_pass_motion(predict, st, t, q, B)).reshape(n, K)
score = res + sec
print("hypotheses done", f"{time.time() - t0:.0f}s", flush=True)


def success(i, j, tt, qq):
    tb, qb = F.poses_from_frame(tt, qq, cfr[j])
    tb, qb = F.poses_from_frame(tb, qb, frames[i])
    one = repair.RepairBatch(*(f[i : i + 1] for f in batch))
    m = repair.batch_metrics(one, tb[None], qb[None])
    return m["moved_success"][0]


order = np.argsort(score, 1)[:, :M]
idx = (np.arange(n)[:, None] * K + order).ravel()
sub = repair.RepairBatch(*(np.asarray(f)[idx] for f in st))
tr, qr, kept = R.refine_poses(predict, sub, t[idx], q[idx], B, passes=P, contraction=None)
kt, kq = R.keep_refined(tr, qr, kept)
# motion left: one more pass on the refined repair
left = np.asarray(F.second_pass_motion(predict, sub, kt, kq, B)).reshape(n, M)
k0t, k0q = R.keep_refined(t[idx], q[idx], kept)
succ_ref = np.zeros((n, M))
succ_raw = np.zeros((n, M))
for i in range(n):
    for m in range(M):
        j = int(idx[i * M + m])
        succ_ref[i, m] = success(i, j, kt[i * M + m], kq[i * M + m])
        succ_raw[i, m] = success(i, j, k0t[i * M + m], k0q[i * M + m])
print(split, name, n, "M", M, "P", P)
print(" shipped (best score, raw)", np.nanmean(succ_raw[:, 0]))
print(" best score, refined", np.nanmean(succ_ref[:, 0]))
print(
    " oracle top-M refined",
    np.nanmean(succ_ref.max(1)),
    " oracle top-M raw",
    np.nanmean(succ_raw.max(1)),
)
sc = score[np.arange(n)[:, None], order]
for name2, crit in [("left", left), ("score+left", sc + left), ("score+2left", sc + 2 * left)]:
    pick = crit.argmin(1)
    print(" choose by", name2, np.nanmean(succ_ref[np.arange(n), pick]))
print(f"{time.time() - t0:.0f}s")
