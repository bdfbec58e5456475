# ruff: noqa
"""The one-motion prior taken relative to the rest: the kept segments' motion composed with the
inverse of the rigid motion the model gives the other segments (a Kabsch fit of their points),
against the shipped prior (the kept segments' own poses, the rest left as is). Generator's frame,
held-out gt test set.

    PYTHONPATH=. python docs/any_frame/precision/relative.py chairs 128 chairs
"""

import sys, warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from repair_jax import geometry, repair
from repair_jax import parts as parts_lib
from repair_jax.machine import machine_description
from repair_jax.repair.evaluate import keep_one_motion, one_motion_segments
from repair_jax.repair.inference import Repairer
from _gt import gt_batch  # this folder's shared loading


def relative(points, pm, km, c, t, q):
    """Poses [B, P, 3], [B, P, 4]: kept segments relative to the rest's common motion."""
    args = [jnp.asarray(x) for x in (points, pm, km, c)]
    kept = np.asarray(one_motion_segments(*args, jnp.asarray(t), jnp.asarray(q)))
    own = np.asarray(geometry.apply_pose_about(points, c, t, q))
    T, Q = np.zeros_like(t), np.tile(np.float32([1, 0, 0, 0]), t.shape[:-1] + (1,))
    for b in range(points.shape[0]):
        real = pm[b] & km[b][:, None]
        rest = real & ~kept[b][:, None]
        if rest.sum() < 3:
            T[b][kept[b]], Q[b][kept[b]] = t[b][kept[b]], q[b][kept[b]]
            continue
        src = points[b][rest]
        tr, qr = geometry.kabsch(jnp.asarray(src), jnp.asarray(own[b][rest]))
        Rr = np.asarray(geometry.quat_to_matrix(qr), np.float64)
        cr = src.mean(0)  # the rest's motion: x -> Rr (x - cr) + cr + tr
        for i in np.where(kept[b])[0]:
            Ri = np.asarray(geometry.quat_to_matrix(jnp.asarray(q[b, i])), np.float64)
            # new(x) = Rr^T (Ri (x - c_i) + c_i + t_i - cr - tr) + cr, as a pose about c_i
            T[b, i] = Rr.T @ (c[b, i] + t[b, i] - cr - tr) + cr - c[b, i]
            Q[b, i] = np.asarray(geometry.matrix_to_quat(jnp.asarray(Rr.T @ Ri, jnp.float32)))
    return T, Q


split, n, ck = sys.argv[1], int(sys.argv[2]), sys.argv[3]
print(machine_description(), ck, flush=True)
config, batch = gt_batch(split, n)
# The model's own poses (the re-shipped `mugs` records one_motion "relative").
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given", one_motion="own")
res = {"own poses (shipped)": [], "relative to the rest": []}
for chunk, r in parts_lib.chunks(batch, 16):
    t, q = (np.asarray(x) for x in raw._predict(chunk, raw._apply))
    args = [np.asarray(x) for x in (chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers)]
    kt, kq = keep_one_motion(*(jnp.asarray(x) for x in args), jnp.asarray(t), jnp.asarray(q))
    for name, (pt, pq) in (
        ("own poses (shipped)", (kt, kq)),
        ("relative to the rest", relative(*args, t, q)),
    ):
        got = repair.batch_metrics(chunk, np.asarray(pt), np.asarray(pq))
        res[name].append({k: v[:r] for k, v in got.items()})
for name, rows in res.items():
    m = {k: np.concatenate([x[k] for x in rows]) for k in rows[0]}
    print(
        f"{split} {name}: moved part placed {m['moved_success'].mean():.4f}, untouched kept {np.nanmean(m['untouched_success']):.4f}"
    )
