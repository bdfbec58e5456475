# ruff: noqa
"""How much does the one damaged part move the bounding-box frame's scale and centre?

    PYTHONPATH=. python docs/any_frame/reframe/scale.py

On the 128 held-out ``gt`` objects of each class (the anyframe preset's test sets): the ratio of
a scale statistic of the damaged cloud to that of the undamaged one (largest bounding-box extent,
the frame's; radius of gyration; median radius), as |log ratio|, and the centre's shift over the
extent (the frame's box centre, the centroid).
"""

import sys, numpy as np

sys.path.insert(0, "docs/any_frame/precision")
from _gt import gt_batch
from repair_jax.machine import machine_description

print(machine_description())
for split in ("chairs", "tables", "mugs"):
    _, b = gt_batch(split, 128)
    rows = []
    for i in range(len(b.points)):
        m = b.point_mask[i] & b.part_mask[i][:, None]
        d, u = b.points[i][m].astype(np.float64), b.target[i][m].astype(np.float64)
        ext = lambda p: np.max(p.max(0) - p.min(0))
        rog = lambda p: np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, -1)))
        med = lambda p: np.median(np.linalg.norm(p - np.median(p, 0), axis=-1))
        ctr_box = lambda p: np.r_[(p.min(0)[:2] + p.max(0)[:2]) / 2, p.min(0)[2]]
        rows.append(
            [
                ext(d) / ext(u),
                rog(d) / rog(u),
                med(d) / med(u),
                np.linalg.norm(ctr_box(d) - ctr_box(u)) / ext(u),
                np.linalg.norm(d.mean(0) - u.mean(0)) / ext(u),
            ]
        )
    r = np.array(rows)
    e = np.abs(np.log(r[:, :3]))
    print(
        split,
        "|log scale ratio| median / p90 / max: bbox extent %.3f %.3f %.3f | rog %.3f %.3f %.3f | median radius %.3f %.3f %.3f"
        % tuple(
            np.r_[
                [np.median(e[:, k]) for k in range(3)],
                [np.quantile(e[:, k], 0.9) for k in range(3)],
                e.max(0),
            ][[0, 3, 6, 1, 4, 7, 2, 5, 8]]
        ),
    )
    print(
        split,
        "centre shift / extent median p90: bbox %.3f %.3f | centroid %.3f %.3f"
        % (
            np.median(r[:, 3]),
            np.quantile(r[:, 3], 0.9),
            np.median(r[:, 4]),
            np.quantile(r[:, 4], 0.9),
        ),
    )
