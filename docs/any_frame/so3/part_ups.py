# ruff: noqa: E402
"""The largest segment's hull faces as up hypotheses (a probe, not used).

    PYTHONPATH=. python docs/any_frame/so3/part_ups.py SPLIT N

The objects of ``rows.py`` (the first ``N`` held-out ``gt`` objects in SO(3)). Per object, the
angle between the true up and the nearest hypothesis, for the shipped ``hull+pca`` and for the
faces of the convex hull of the segment with the largest hull area (:func:`up.hull_ups` of its
points, the first 2 or 6 by stability and area; a mug's body should stand on its base), alone and
after the six ``hull`` faces. Split by whether slot 0 (a mug's body) carries the damage.
"""

import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np
from scipy.spatial import ConvexHull

from docs.any_frame.so3.rows import so3_objects
from repair_jax.machine import machine_description
from repair_jax.repair import up as U


def largest_segment_ups(points, point_mask, part_mask) -> list[np.ndarray]:
    """:func:`up.hull_ups` of the segment with the largest hull area."""
    segments = [points[j][point_mask[j]] for j in np.flatnonzero(part_mask)]
    segments = [s for s in segments if len(s) >= 4]
    return U.hull_ups(max(segments, key=lambda s: ConvexHull(s, qhull_options="QJ").area))


if __name__ == "__main__":
    split, n = sys.argv[1], int(sys.argv[2])
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    _, batch, frames, framed = so3_objects(split, n)
    angles = {"hull+pca": [], "segment 2": [], "segment 6": [], "hull + segment 6": []}
    body_damaged = []
    for i, fr in enumerate(frames):
        pts, pm = np.asarray(framed.points[i]), np.asarray(framed.point_mask[i])
        km = np.asarray(framed.part_mask[i])
        observed, weights = pts[pm & km[:, None]], U.part_weights(pts, pm, km)
        segment = largest_segment_ups(pts, pm, km)
        ups = {
            "hull+pca": U.up_axes(observed, "hull+pca", weights),
            "segment 2": segment[:2],
            "segment 6": segment[:6],
            "hull + segment 6": U.up_axes(observed, "hull", weights) + segment[:6],
        }
        true_up = fr.rotation() @ np.array([0.0, 0.0, 1.0])
        for name, axes in ups.items():
            cos = max(u @ true_up for u in axes)
            angles[name].append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        moved = np.linalg.norm(np.asarray(batch.points[i]) - np.asarray(batch.target[i]), axis=-1)
        body_damaged.append(
            np.argmax(np.where(np.asarray(batch.point_mask[i]), moved, 0).max(-1)) == 0
        )
    body = np.array(body_damaged)
    for name, a in angles.items():
        a = np.array(a)
        print(
            f"{split} {name}: within 10 deg {np.mean(a < 10):.3f} (slot 0 damaged, {body.sum()}: "
            f"{np.mean(a[body] < 10):.3f}; another, {(~body).sum()}: {np.mean(a[~body] < 10):.3f})"
            f", within 2 deg {np.mean(a < 2):.3f}",
            flush=True,
        )
