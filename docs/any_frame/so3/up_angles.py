# ruff: noqa: E402
"""How near the true up axis the up hypotheses come (no model): ``repair_jax.repair.up``.

    PYTHONPATH=. python docs/any_frame/so3/up_angles.py SPLIT N [--undamaged]

The objects of ``rows.py`` (the first ``N`` held-out ``gt`` objects at ``random_frame(seed + i,
so3=True)``); per object and per ``up`` choice of :func:`repair_jax.repair.up.up_axes`, the
angle between the true up and the nearest hypothesis, as ``Repairer(frame="so3")`` computes
them (the observed damaged cloud, each point weighted by ``up.part_weights``).
``--undamaged``: the same on the undamaged object (the batch's ``target``), to tell what the
damage costs from what the hypotheses miss.
"""

import sys
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from docs.any_frame.so3.rows import so3_objects
from repair_jax.machine import machine_description
from repair_jax.repair import up as U

if __name__ == "__main__":
    split, n, undamaged = sys.argv[1], int(sys.argv[2]), "--undamaged" in sys.argv
    print(machine_description(), split, n, "undamaged" if undamaged else "damaged", flush=True)
    _, _, frames, framed = so3_objects(split, n)
    angles = {up: [] for up in U.UPS}
    for i, fr in enumerate(frames):
        pts = np.asarray((framed.target if undamaged else framed.points)[i])
        pm, km = np.asarray(framed.point_mask[i]), np.asarray(framed.part_mask[i])
        weights = U.part_weights(pts, pm, km)
        true_up = fr.rotation() @ np.array([0.0, 0.0, 1.0])
        for up in U.UPS:
            cos = max(u @ true_up for u in U.up_axes(pts[pm & km[:, None]], up, weights))
            angles[up].append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    for up, a in angles.items():
        a = np.array(a)
        print(
            f"{split} up={up}: median {np.median(a):.1f} deg, within 2 deg {np.mean(a < 2):.3f}, "
            f"5 deg {np.mean(a < 5):.3f}, 10 deg {np.mean(a < 10):.3f}",
            flush=True,
        )
