# ruff: noqa: E402, E501
"""Which part of the damaged box costs the precision: its scale or its centre? (issue 14, a probe)

    PYTHONPATH=. python docs/any_frame/part_scale/decompose.py SPLIT N CHECKPOINT

``../precision/frames.py`` found the shipped any-frame models more precise in the bounding-box
frame of the *undamaged* cloud (an oracle) than of the damaged one they see: mugs 56.2% against
48.4%, tables 85.2% against 81.2% (the facing known, one motion, one pass). Here the frame takes
its scale and its centre (x/y centre and floor) from either box, every mix, on the held-out
``gt`` set, one motion, one pass (tables and mugs' checkpoints as trained; no refinement).
"""

import dataclasses
import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refined_predictor

if __name__ == "__main__":
    split, n, ck = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    config = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    print(machine_description(), split, n, ck, flush=True)
    b = run.test_sets(config, "cache", progress=False)["gt"]
    b = repair.RepairBatch(*(np.asarray(f)[:n] for f in b))
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    predict = refined_predictor(
        lambda x: raw._predict(x, raw._apply), raw.budgets, passes=0, moved_parts="one"
    )
    boxes = []
    for i in range(b.points.shape[0]):
        one = repair.RepairBatch(*(f[i] for f in b))
        real = one.point_mask & one.part_mask[:, None]
        boxes.append(
            (
                one,
                F.bbox_frame(F.observed_points(one), 0.0),
                F.bbox_frame(np.asarray(one.target)[real], 0.0),
            )
        )
    for scale_from in ("damaged", "undamaged"):
        for centre_from in ("damaged", "undamaged"):
            framed, frames = [], []
            for one, dam, und in boxes:
                s = (dam if scale_from == "damaged" else und).scale
                c = dam if centre_from == "damaged" else und
                # the centre of box c, in the frame of scale s: offset = -s * (box centre)
                fr = F.Frame(0.0, s, c.offset * (s / c.scale))
                frames.append(fr)
                framed.append(F.to_frame(one, fr, raw.budgets))
            st = repair.stack(framed)
            ts, qs = [], []
            for k in range(0, len(framed), 16):
                t, q = predict(repair.RepairBatch(*(np.asarray(f)[k : k + 16] for f in st)))
                ts.append(np.asarray(t))
                qs.append(np.asarray(q))
            t, q = np.concatenate(ts), np.concatenate(qs)
            back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
            m = repair.batch_metrics(
                b, np.stack([x[0] for x in back]), np.stack([x[1] for x in back])
            )
            print(
                f"{split}: scale of the {scale_from} box, centre of the {centre_from} box: moved part placed {np.nanmean(np.asarray(m['moved_success'])):.4f} untouched {np.nanmean(np.asarray(m['untouched_success'])):.4f}",
                flush=True,
            )
