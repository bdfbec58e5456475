# ruff: noqa: E402, E501
"""How far each frame's scale is from the undamaged object's (issue 14, a probe).

    PYTHONPATH=. python docs/any_frame/part_scale/scales.py SPLIT N

The any-frame models are trained and run in the bounding-box frame of the *damaged* cloud
(largest extent 1); a damaged part moves that box. A rigid damage leaves every part's own shape
as it was, so a scale measured on the parts one by one does not move with it: here the
point-weighted RMS radius of each segment about its own centroid (``part_radius``), calibrated
to the extent by the median ratio over the set's undamaged objects. Printed: the error of the
scale, ``|log(scale / scale of the undamaged box)|``, median / 90th percentile / max, for the
damaged box and for the part radius, on the held-out ``gt`` set of the anyframe preset.
"""

import dataclasses
import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets, run
from repair_jax.machine import machine_description


def part_radius(points, point_mask, part_mask):
    """Point-weighted RMS distance of every real point to its segment's centroid (one object,
    ``points [P, N, 3]``); rigid motions of segments leave it as it is."""
    m = (point_mask & part_mask[:, None]).astype(np.float64)
    c = (points * m[..., None]).sum(1) / np.maximum(m.sum(1), 1)[:, None]
    d2 = (((points - c[:, None]) ** 2).sum(-1) * m).sum()
    return float(np.sqrt(d2 / m.sum()))


def extent(points, mask):
    p = points[mask]
    return float((p.max(0) - p.min(0)).max())


if __name__ == "__main__":
    split, n = sys.argv[1], int(sys.argv[2])
    config = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    print(machine_description(), split, n, flush=True)
    b = run.test_sets(config, "cache", progress=False)["gt"]
    rows = []
    for i in range(min(n, b.points.shape[0])):
        real = b.point_mask[i] & b.part_mask[i][:, None]
        true = extent(b.target[i], real)
        dam = extent(b.points[i], real)
        rows.append(
            (
                true,
                dam,
                part_radius(b.points[i], b.point_mask[i], b.part_mask[i]),
                part_radius(b.target[i], b.point_mask[i], b.part_mask[i]),
            )
        )
    true, dam, rad, rad_true = (np.array(x) for x in zip(*rows, strict=True))
    ratio = np.median(true / rad_true)  # calibration: extent per unit of part radius
    for label, est in (("damaged box", dam), ("part radius", ratio * rad)):
        err = np.abs(np.log(est / true))
        print(
            f"{split}: {label}: |log scale error| median {np.median(err):.4f}, 90th pct {np.quantile(err, 0.9):.4f}, max {err.max():.4f}"
        )
    print(
        f"{split}: part radius vs its own undamaged value (rigid damage): max |log| {np.abs(np.log(rad / rad_true)).max():.2e}"
    )
