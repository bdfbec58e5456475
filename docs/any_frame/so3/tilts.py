# ruff: noqa: E402
"""Where ``frame="so3"`` loses: the up axis or the rest (a probe).

    PYTHONPATH=. python docs/any_frame/so3/tilts.py SPLIT N

The objects of ``rows.py`` (the first ``N`` held-out ``gt`` objects at ``random_frame(seed + i,
so3=True)``). Per object: the angle between the true up axis and the nearest of the up axes
that the shipped ``Repairer(frame="so3")`` tries (``frame.up_hypotheses`` with its
``up_hypotheses``, ``"hull+pca"``; ``UP=pca`` in the environment: the six principal axes). Then
moved part placed / untouched kept with the tilts restricted to the one nearest the true up
(an oracle of the up axis, the yaw still chosen by the score), and with the true up given exactly (the tilt that turns the true up axis to +z and leaves the random yaw: the
``any`` frame's case).
"""

import os
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from docs.any_frame.so3.rows import so3_objects
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair import up as up_lib
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.inference import Repairer

ORIGINAL = F.up_hypotheses
FORCED = {"tilts": None}


def forced(points, up="pca", weights=None):
    return ORIGINAL(points, up, weights) if FORCED["tilts"] is None else FORCED["tilts"]


def score(rep, batch, framed, frames, idx):
    t, q = rep.predict_poses_any_frame(framed)
    back = [F.poses_from_frame(t[i], q[i], frames[j]) for i, j in enumerate(idx)]
    sub = repair.RepairBatch(*(np.asarray(f)[idx] for f in batch))
    return batch_metrics(sub, np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))


if __name__ == "__main__":
    split, n = sys.argv[1], int(sys.argv[2])
    print(machine_description(), split, n, "up", os.environ.get("UP", "shipped"), flush=True)
    config, batch, frames, framed = so3_objects(split, n)
    up = os.environ.get("UP")  # None: the shipped default
    rep = Repairer.from_pretrained(
        split, moved_parts="one", batch_size=16, frame="so3", up_hypotheses=up
    )
    F.up_hypotheses = forced
    errors, nearest, exact = [], [], []
    for i, fr in enumerate(frames):
        up = fr.rotation() @ np.array([0.0, 0.0, 1.0])  # the true up in the input's frame
        weights = up_lib.part_weights(framed.points[i], framed.point_mask[i], framed.part_mask[i])
        tilts = ORIGINAL(F.observed_points(framed, i), rep.up_hypotheses, weights)
        cos = np.array([t[2] @ up for t in tilts])
        errors.append(np.degrees(np.arccos(np.clip(cos.max(), -1, 1))))
        nearest.append([tilts[int(np.argmax(cos))]])
        exact.append([F.yaw_matrix(fr.yaw) @ fr.rotation().T])  # true up to +z, the yaw left turned
    errors = np.array(errors)
    print(
        f"angle of the true up to the nearest up hypothesis (deg): median {np.median(errors):.1f}, "
        f"under 5: {np.mean(errors < 5):.3f}, under 10: {np.mean(errors < 10):.3f}, "
        f"over 20: {np.mean(errors > 20):.3f}, max {errors.max():.1f}",
        flush=True,
    )
    for name, per in (
        ("all the tilts (shipped)", None),
        ("nearest tilt", nearest),
        ("true up", exact),
    ):
        t0 = time.time()
        rows = []
        for i in range(n):
            FORCED["tilts"] = None if per is None else per[i]
            one = repair.RepairBatch(*(np.asarray(f)[i : i + 1] for f in framed))
            rows.append(score(rep, batch, one, frames, [i]))
        m = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
        ok = errors < 10
        print(
            f"{split} {name}: moved placed {np.nanmean(m['moved_success']):.4f} untouched "
            f"{np.nanmean(m['untouched_success']):.4f} rigid {np.nanmean(m['shape_success_rigid']):.4f}; "
            f"up within 10 deg of a hypothesis ({ok.sum()}): {np.nanmean(m['moved_success'][ok]):.4f}, "
            f"others: {np.nanmean(m['moved_success'][~ok]) if (~ok).any() else float('nan'):.4f} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )
