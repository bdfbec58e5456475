"""Which score picks the yaw hypothesis (issue 14): per held-out object, every hypothesis's
repair is scored against the truth, and each candidate score's pick is compared with the best.

    python docs/any_frame/selection_probe.py chair 48 chairs 16

Arguments: class, objects (seeds 7000...), checkpoint (name or folder), hypotheses K. Prints the
rate of placed moved parts (one-motion prior) when the best hypothesis is known ("oracle") and
when each score picks it. Output of the runs quoted in README.md: selection_probe.txt.
"""

import sys
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from repair_jax import geometry, repair
from repair_jax.data import shapes
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

label, n, ck, K = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
B = raw.budgets
exs = [
    repair.make_repair_example(shapes.generate(label, 7000 + i), 7000 + i, budgets=B)
    for i in range(n)
]
batch = repair.stack(exs)
frames = [F.random_frame(7000 + i) for i in range(n)]
moved = repair.stack([F.to_frame(e, fr, B) for e, fr in zip(exs, frames)])
examples, cfr = F.canonical_batches(moved, F.yaw_hypotheses(K), B)
st = repair.RepairBatch(*(np.stack(f) for f in zip(*examples)))
t, q = raw.predict_poses(st)
pts, pm, km, c = map(jnp.asarray, (st.points, st.point_mask, st.part_mask, st.centers))
res = np.asarray(F._residual(pts, pm, km, c, jnp.asarray(t), jnp.asarray(q))).reshape(n, K)
w = (pm & km[..., None]).astype(jnp.float32)
disp = jnp.linalg.norm(
    geometry.apply_pose_about(pts, c, jnp.asarray(t), jnp.asarray(q)) - pts, axis=-1
)
tot = np.asarray(jnp.sum(disp * w, (-2, -1)) / jnp.sum(w, (-2, -1))).reshape(n, K)
kt, kq = repair.keep_one_motion(pts, pm, km, c, jnp.asarray(t), jnp.asarray(q))
rep = geometry.apply_pose_about(pts, c, kt, kq)
rep = jnp.where(pm[..., None], rep, 0.0)
c2 = jnp.sum(rep * w[..., None], -2) / jnp.maximum(w.sum(-1)[..., None], 1)
st2 = st._replace(points=np.asarray(rep, np.float32), centers=np.asarray(c2, np.float32))
t2, q2 = raw.predict_poses(st2)
d2 = jnp.linalg.norm(
    geometry.apply_pose_about(jnp.asarray(st2.points), c2, jnp.asarray(t2), jnp.asarray(q2))
    - st2.points,
    axis=-1,
)
sec = np.asarray(jnp.sum(d2 * w, (-2, -1)) / jnp.sum(w, (-2, -1))).reshape(n, K)
# success of each hypothesis (one motion), mapped back
succ = np.zeros((n, K))
for i in range(n):
    for k in range(K):
        j = i * K + k
        tb, qb = F.poses_from_frame(np.asarray(kt[j]), np.asarray(kq[j]), cfr[j])
        tb, qb = F.poses_from_frame(tb, qb, frames[i])
        one = repair.RepairBatch(*(f[i : i + 1] for f in batch))
        succ[i, k] = repair.batch_metrics(one, tb[None], qb[None])["moved_success"][0]
print(label, "K", K, "oracle best hypothesis", succ.max(1).mean())
for name, s in [
    ("residual", res),
    ("total", tot),
    ("second", sec),
    ("res+sec", res + sec),
    ("tot+sec", tot + sec),
    ("res+0.5tot", res + 0.5 * tot),
    ("res+2sec", res + 2 * sec),
    ("2res+sec", 2 * res + sec),
    ("max", np.maximum(res, sec)),
]:
    pick = s.argmin(1)
    print(f"  {name:12s}", succ[np.arange(n), pick].mean().round(3))
from repair_jax.machine import machine_description

print(machine_description())
