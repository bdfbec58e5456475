"""True facing vs hypotheses (issue 14): python docs/any_frame/probe2.py chair 48 CHECKPOINT (output in selection_probe.txt)."""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from repair_jax import repair
from repair_jax.data import shapes
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

label, n, ck = sys.argv[1], int(sys.argv[2]), sys.argv[3]
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
B = raw.budgets
exs = [
    repair.make_repair_example(shapes.generate(label, 7000 + i), 7000 + i, budgets=B)
    for i in range(n)
]
batch = repair.stack(exs)


def score(t, q):
    t, q = repair.keep_one_motion(
        batch.points, batch.point_mask, batch.part_mask, batch.centers, t, q
    )
    m = repair.batch_metrics(batch, np.asarray(t), np.asarray(q))
    return round(float(np.nanmean(m["moved_success"])), 3), round(
        float(np.nanmean(m["untouched_success"])), 3
    )


# oracle: true yaw known -> bbox frame of damaged cloud at yaw 0 in gen frame
ts, qs = [], []
cb = [F.to_frame(e, F.bbox_frame(F.observed_points(e), 0.0), B) for e in exs]
t, q = raw.predict_poses(repair.stack(cb))
back = [
    F.poses_from_frame(t[i], q[i], F.bbox_frame(F.observed_points(e), 0.0))
    for i, e in enumerate(exs)
]
print(
    label,
    "oracle facing, bbox frame",
    score(np.stack([b[0] for b in back]), np.stack([b[1] for b in back])),
)
for K in (8, 16):
    t0 = time.time()
    r = F.evaluate_any_frame(
        raw.predict_poses, batch, B, 16, hypotheses=K, seed=7000, modes=("one",), passes=1
    )["one"]
    print(
        label,
        f"any frame K={K}",
        round(r["moved_success"], 3),
        round(r["untouched_success"], 3),
        f"{(time.time() - t0) / n * 1000:.0f} ms/obj",
    )
