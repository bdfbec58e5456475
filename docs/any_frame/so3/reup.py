# ruff: noqa: E402
"""Re-estimating the up axis on the first repair (a probe; not an option of the Repairer).

    PYTHONPATH=. python docs/any_frame/so3/reup.py SPLIT N

The objects of ``rows.py``. Stage 1: ``Repairer(frame="so3")`` as shipped (``hull+pca``, one
motion). Stage 2: the same Repairer on the same damaged input, its tilts those of stage 1 plus
the six hull faces of the *repaired* cloud of stage 1 (18 tilts; the hull of an undamaged chair
finds its floor within 2 degrees 97% of the time, of a damaged one 72%, ``up_angles.txt``),
the hypotheses chosen by the same score. Prints moved part placed / untouched kept of both.
"""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from docs.any_frame.so3.rows import so3_objects
from repair_jax import geometry, repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair import up as U
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.inference import Repairer

ORIGINAL = F.up_hypotheses
EXTRA = {"ups": None}


def with_extra(points, up="pca", weights=None):
    tilts = ORIGINAL(points, up, weights)
    return tilts if EXTRA["ups"] is None else tilts + U.tilts(points, EXTRA["ups"])


def metrics(batch, frames, t, q, idx):
    back = [F.poses_from_frame(t[k], q[k], frames[i]) for k, i in enumerate(idx)]
    sub = repair.RepairBatch(*(np.asarray(f)[idx] for f in batch))
    return batch_metrics(sub, np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))


if __name__ == "__main__":
    split, n = sys.argv[1], int(sys.argv[2])
    print(machine_description(), split, n, flush=True)
    config, batch, frames, framed = so3_objects(split, n)
    rep = Repairer.from_pretrained(split, moved_parts="one", batch_size=16, frame="so3")
    F.up_hypotheses = with_extra
    t0 = time.time()
    t1, q1 = rep.predict_poses_any_frame(framed)
    m1 = metrics(batch, frames, t1, q1, list(range(n)))
    print(
        f"{split} stage 1 ({rep.up_hypotheses}): moved placed {np.nanmean(m1['moved_success']):.4f}"
        f" untouched kept {np.nanmean(m1['untouched_success']):.4f} ({time.time() - t0:.0f} s)",
        flush=True,
    )
    t0, rows = time.time(), []
    for i in range(n):
        one = repair.RepairBatch(*(np.asarray(f)[i : i + 1] for f in framed))
        after = np.asarray(
            geometry.apply_pose_about(
                np.asarray(one.points[0]), np.asarray(one.centers[0]), t1[i], q1[i]
            )
        )
        mask = np.asarray(one.point_mask[0]) & np.asarray(one.part_mask[0])[:, None]
        weights = U.part_weights(after, one.point_mask[0], one.part_mask[0])
        EXTRA["ups"] = (U.hull_ups(after[mask], weights) + U.pca_ups(after[mask]))[:6]
        t2, q2 = rep.predict_poses_any_frame(one)
        EXTRA["ups"] = None
        rows.append(metrics(batch, frames, t2, q2, [i]))
    m2 = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    print(
        f"{split} stage 2 (+ the repaired hull's six): moved placed "
        f"{np.nanmean(m2['moved_success']):.4f} untouched kept "
        f"{np.nanmean(m2['untouched_success']):.4f} ({time.time() - t0:.0f} s)",
        flush=True,
    )
