# ruff: noqa: E402
"""Which segment moved most, measured other ways (a probe for ``tables_choice.py``; not used).

    PYTHONPATH=. python docs/any_frame/inference_probes/segment_measures.py SPLIT SETS

Each of ``SETS`` (the ``anyframe`` preset's held-out test sets), the generator's frame, the
shipped checkpoint ``SPLIT``'s raw poses, one pass. The one-motion prior keeps the segment of
the largest mean point displacement (``evaluate.one_motion_segments``) and those its motion
carries within 0.1 of that displacement; here the top segment is chosen by other measures (the
same joining rule after it): displacement over the segment's RMS radius or its square root,
translation alone, translation plus 0.1 x the rotation angle (radians). Moved part placed /
untouched kept for each.
"""

import dataclasses
import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets, run
from repair_jax import geometry
from repair_jax.machine import machine_description
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.inference import Repairer

IDENTITY = np.float32([1, 0, 0, 0])


def kept_with_top(b, t, q, own, disp, w, count, top):
    """The segments the one-motion rule keeps when ``top [B]`` is its segment."""
    rows = np.arange(len(top))
    theirs = geometry.apply_pose_about(
        b.points,
        np.broadcast_to(np.asarray(b.centers)[rows, top][:, None], b.centers.shape),
        np.broadcast_to(t[rows, top][:, None], t.shape),
        np.broadcast_to(q[rows, top][:, None], q.shape),
    )
    mismatch = (np.linalg.norm(np.asarray(theirs) - own, axis=-1) * w).sum(-1) / count
    same = np.arange(t.shape[1]) == top[:, None]
    return np.asarray(b.part_mask) & (same | (mismatch <= 0.1 * disp[rows, top][:, None]))


if __name__ == "__main__":
    split, names = sys.argv[1], sys.argv[2].split(",")
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1)
    tests = run.test_sets(config, "cache", progress=False)
    rep = Repairer.from_pretrained(split, moved_parts="all", batch_size=16, frame="given")
    for name in names:
        b = tests[name]
        t, q = map(np.asarray, rep.predict_poses(b))
        pts = np.asarray(b.points)
        w = (np.asarray(b.point_mask) & np.asarray(b.part_mask)[..., None]).astype(np.float32)
        count = np.maximum(w.sum(-1), 1)
        own = np.asarray(geometry.apply_pose_about(pts, b.centers, t, q))
        disp = (np.linalg.norm(own - pts, axis=-1) * w).sum(-1) / count
        mean = (pts * w[..., None]).sum(-2) / count[..., None]
        spread = np.linalg.norm(pts - mean[..., None, :], axis=-1) ** 2
        radius = np.maximum(np.sqrt((spread * w).sum(-1) / count), 1e-6)
        angle = 2 * np.arccos(np.clip(np.abs(q[..., 0]), 0, 1))
        shift = np.linalg.norm(t, axis=-1)
        measures = {
            "displacement (shipped)": disp,
            "over the radius": disp / radius,
            "over its square root": disp / np.sqrt(radius),
            "translation": shift,
            "translation + 0.1 angle": shift + 0.1 * angle,
        }
        cells = []
        for label, m in measures.items():
            top = np.argmax(np.where(b.part_mask, m, -1.0), 1)
            keep = kept_with_top(b, t, q, own, disp, w, count, top)[..., None]
            got = batch_metrics(b, np.where(keep, t, 0.0), np.where(keep, q, IDENTITY))
            placed, kept = np.nanmean(got["moved_success"]), np.nanmean(got["untouched_success"])
            cells.append(f"{label} {placed:.4f} / {kept:.4f}")
        print(f"{split} {name} n={len(b.points)}: " + " | ".join(cells), flush=True)
