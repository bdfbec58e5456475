# ruff: noqa
"""Is the frame the cost? A checkpoint, one motion, on the held-out gt test set, in the
bounding-box frame (yaw 0) of (a) the damaged cloud (``Repairer(frame="facing")``), (b) the
undamaged cloud (an oracle: the truth's own box), (c, d) the cloud repaired once / twice in (a),
then predicted again from the damaged input in that frame.

    PYTHONPATH=. python docs/any_frame/precision/frames.py chairs 128 chairs
"""

import sys, warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from repair_jax import geometry, repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import keep_one_motion
from repair_jax.repair.inference import Repairer
from _gt import gt_batch  # this folder's shared loading

split, n, ck = sys.argv[1], int(sys.argv[2]), sys.argv[3]
print(machine_description(), ck, flush=True)
config, batch = gt_batch(split, n)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")


def one_motion(one, fr):
    st = repair.stack([F.to_frame(one, fr, raw.budgets)])
    t, q = raw._predict(st, raw._apply)
    args = [jnp.asarray(x) for x in (st.points, st.point_mask, st.part_mask, st.centers)]
    kt, kq = keep_one_motion(*args, jnp.asarray(t), jnp.asarray(q))
    return st, np.asarray(kt)[0], np.asarray(kq)[0]


for mode in ("damaged", "undamaged (oracle)", "repaired once", "repaired twice"):
    ok = []
    for i in range(n):
        one = repair.RepairBatch(*(np.asarray(f)[i] for f in batch))
        real = one.point_mask & one.part_mask[:, None]
        if mode.startswith("undamaged"):
            fr = F.bbox_frame(np.asarray(one.target)[real], 0.0)
        else:
            fr = F.bbox_frame(F.observed_points(one), 0.0)
            for _ in range({"repaired once": 1, "repaired twice": 2}.get(mode, 0)):
                st, kt, kq = one_motion(one, fr)
                rep = np.asarray(geometry.apply_pose_about(st.points[0], st.centers[0], kt, kq))
                fr = F.bbox_frame(fr.invert(rep[real]), 0.0)
        _, kt, kq = one_motion(one, fr)
        tb, qb = F.poses_from_frame(kt, kq, fr)
        ok.append(repair.batch_metrics(repair.stack([one]), tb[None], qb[None])["moved_success"][0])
    print(f"{split} frame of the {mode} cloud: moved part placed {np.mean(ok):.4f}", flush=True)
