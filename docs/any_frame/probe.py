"""Probe for issue 14: which canonical frame recovers repair in a moved frame (current checkpoints)."""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from experiments.real_meshes.presets import RealMeshConfig
from experiments.real_meshes.run import (
    _yaw_matrix,
    checkpoint_damage,
    moved_frame,
    poses_to_loaded_frame,
    to_moved_frame,
)
from repair_jax import geometry, repair
from repair_jax.data import shapes
from repair_jax.repair.inference import Repairer

label = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 16
name = {"chair": "chairs", "table": "tables", "mug": "mugs"}[label]
rep = Repairer.from_pretrained(name, moved_parts="one", batch_size=16)
B = rep.budgets
damage = checkpoint_damage(rep)
exs = [
    repair.make_repair_example(
        shapes.generate(label, 7000 + i), 7000 + i, budgets=B, segmentation="gt", damage=damage
    )
    for i in range(n)
]
batch = repair.stack(exs)
cfg = RealMeshConfig()
frames = [moved_frame(7000 + i, cfg) for i in range(n)]
moved = [to_moved_frame(e, *f, B) for e, f in zip(exs, frames)]


def score(b, t, q):
    m = repair.batch_metrics(b, t, q)
    return np.nanmean(m["moved_success"]), np.nanmean(
        m["untouched_success"]
    ) if "untouched_success" in m else np.nan


t, q = rep.predict_poses(batch)
print(label, "gen frame", score(batch, t, q), list(repair.batch_metrics(batch, t, q).keys()))
tm, qm = rep.predict_poses(repair.stack(moved))
back = [poses_to_loaded_frame(tm[i], qm[i], f[0], f[1]) for i, f in enumerate(frames)]
print(
    label,
    "moved naive",
    score(batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back])),
)


def canon(ex, yaw):
    """ex in moved frame; undo yaw by -yaw, then bbox-normalise like objects.normalize. Returns (batch, yaw, scale, shift)."""
    pts = ex.points[ex.point_mask & ex.part_mask[:, None]].astype(np.float64)
    R = _yaw_matrix(-yaw)
    p = pts @ R.T
    lo, hi = p.min(0), p.max(0)
    s = 1.0 / np.max(hi - lo)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    # x_c = s (R x + shift) ; as to_moved_frame form: scale s, yaw -yaw, offset s*shift
    return to_moved_frame(ex, -yaw, s, s * shift, B), -yaw, s


def eval_with_yaws(yaws):
    cs = [canon(m, y) for m, y in zip(moved, yaws)]
    tc, qc = rep.predict_poses(repair.stack([c[0] for c in cs]))
    out_t, out_q = [], []
    for i, (c, f) in enumerate(zip(cs, frames)):
        # canon pose -> moved frame pose (canon = s R_-yaw moved + o) -> gen frame
        t1, q1 = poses_to_loaded_frame(tc[i], qc[i], c[1], c[2])
        t2, q2 = poses_to_loaded_frame(t1, q1, f[0], f[1])
        out_t.append(t2)
        out_q.append(q2)
    return np.stack(out_t), np.stack(out_q), tc, qc


# oracle yaw (true yaw known), bbox scale/offset estimated
tt, qq, _, _ = eval_with_yaws([f[0] for f in frames])
print(label, "oracle yaw + bbox norm", score(batch, tt, qq))


# symmetry yaw: mirror plane through centroid with normal at angle phi in xy; best phi by chamfer of mirrored cloud
def sym_yaw(ex):
    pts = ex.points[ex.point_mask & ex.part_mask[:, None]].astype(np.float64)
    c = pts.mean(0)
    p = pts - c
    tree = cKDTree(p)
    best = None
    for phi in np.radians(np.arange(0, 180, 1.0)):
        nrm = np.array([np.cos(phi), np.sin(phi), 0])
        mir = p - 2 * (p @ nrm)[:, None] * nrm
        d = tree.query(mir)[0].mean()
        if best is None or d < best[0]:
            best = (d, phi)
    return best[1]


def front_rule(ex, phi):
    """candidates: the generator's mirror normal is x (chairs/tables: symmetric in x; mugs: symmetric in y).
    Return yaw such that R_-yaw maps the object's frame to the generator's frame."""
    pts = ex.points[ex.point_mask & ex.part_mask[:, None]].astype(np.float64)
    c = pts.mean(0)
    cands = []
    base = phi if label != "mug" else phi - np.pi / 2  # yaw of the object's x axis
    for k in range(4 if label == "table" else 2):
        cands.append(base + k * (np.pi if label != "table" else np.pi / 2))

    def prior(y):
        p = (pts - c) @ _yaw_matrix(-y).T
        if label == "chair":  # back at -y: upper points' centroid has negative y
            z = p[:, 2]
            up = p[z > np.quantile(z, 0.7)]
            return up[:, 1].mean()  # want most negative
        if label == "mug":  # handle along +x: far points in +x
            r = np.hypot(p[:, 0], p[:, 1])
            far = p[r > np.quantile(r, 0.9)]
            return -far[:, 0].mean()  # want far points at +x
        ext = p.max(0) - p.min(0)
        return -(ext[0] - ext[1])  # tables: long side along x? (guess)

    return min(cands, key=prior)  # prior: lower is better


t0 = time.time()
yaws = [front_rule(m, sym_yaw(m)) for m in moved]
dt = time.time() - t0
err = [np.degrees(np.angle(np.exp(1j * (y - f[0])))) for y, f in zip(yaws, frames)]
print(label, "symmetry yaw err deg (abs):", np.round(np.abs(err), 1).tolist(), f"{dt / n:.2f}s/obj")
tt, qq, _, _ = eval_with_yaws(yaws)
print(label, "symmetry+front yaw", score(batch, tt, qq))


def canon_given(ex, yaw, ref_pts):
    R = _yaw_matrix(-yaw)
    p = ref_pts @ R.T
    lo, hi = p.min(0), p.max(0)
    s = 1.0 / np.max(hi - lo)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    return to_moved_frame(ex, -yaw, s, s * shift, B), -yaw, s, shift


def iterate(yaws, iters=2):
    refs = [m.points[m.point_mask & m.part_mask[:, None]].astype(np.float64) for m in moved]
    for it in range(iters + 1):
        cs = [canon_given(m, y, r) for m, y, r in zip(moved, yaws, refs)]
        cb = repair.stack([c[0] for c in cs])
        tc, qc = rep.predict_poses(cb)
        out_t, out_q = [], []
        for i, (c, f) in enumerate(zip(cs, frames)):
            t1, q1 = poses_to_loaded_frame(tc[i], qc[i], c[1], c[2])
            t2, q2 = poses_to_loaded_frame(t1, q1, f[0], f[1])
            out_t.append(t2)
            out_q.append(q2)
        print(label, f"  iter {it}", score(batch, np.stack(out_t), np.stack(out_q)))
        # repaired canonical cloud -> moved frame coordinates -> new refs
        newrefs = []
        for i, c in enumerate(cs):
            rp = np.asarray(
                geometry.apply_pose_about(
                    jnp.asarray(cb.points[i]), jnp.asarray(cb.centers[i]), tc[i], qc[i]
                )
            )
            m = cb.point_mask[i] & cb.part_mask[i][:, None]
            xc = rp[m].astype(np.float64)
            s, shift, yaw = c[2], c[3], -c[1]
            newrefs.append(
                ((xc / s) - shift) @ _yaw_matrix(-yaw).T.T @ np.eye(3)
                if False
                else (((xc / s) - shift) @ _yaw_matrix(yaw).T)
            )
        refs = newrefs


print("oracle yaw, iterative bbox:")
iterate([f[0] for f in frames])
print("symmetry yaw, iterative bbox:")
iterate(yaws)
