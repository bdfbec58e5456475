"""Why mugs are hard in any frame (issue 14): which of a mug's two parts moved, and how far the
handle's azimuth about the body turned, over held-out damaged mugs of the repair protocol.

    python docs/any_frame/mug_ambiguity.py > docs/any_frame/mug_ambiguity.txt

In the generator's frame the body always sits at the origin and the handle along +x, so the
model can tell a moved body from a moved handle. In an unknown frame only the relative pose of
the two parts is observed: "the body moved" and "the handle moved the other way" look the same,
and the body of revolution does not show where the handle was on it.
"""

import warnings

warnings.filterwarnings("ignore")
import numpy as np  # noqa: E402

from repair_jax import repair  # noqa: E402
from repair_jax.data import shapes  # noqa: E402
from repair_jax.machine import machine_description  # noqa: E402
from repair_jax.repair.inference import Repairer  # noqa: E402

budgets = Repairer.from_pretrained("mugs", frame="given").budgets
turns, body_moved, parts = [], 0, []
for i in range(128):
    e = repair.make_repair_example(shapes.generate("mug", 7000 + i), 7000 + i, budgets=budgets)
    pm, km = np.asarray(e.point_mask), np.asarray(e.part_mask)
    pts, target = np.asarray(e.points), np.asarray(e.target)
    count = (pm & km[:, None]).sum(1)
    disp = np.linalg.norm(pts - target, axis=-1)
    moved_by = [disp[k][pm[k]].mean() if count[k] else 0.0 for k in range(len(km))]
    moved, body = int(np.argmax(moved_by)), int(np.argmax(count))
    parts.append(int(km.sum()))
    if moved == body:
        body_moved += 1
        continue
    axis = target[body][pm[body]].mean(0)[:2]
    a0 = target[moved][pm[moved]].mean(0)[:2] - axis
    a1 = pts[moved][pm[moved]].mean(0)[:2] - axis
    turns.append(abs(np.degrees(np.arctan2(a0[0] * a1[1] - a0[1] * a1[0], a0 @ a1))))
turns = np.array(turns)
print(machine_description())
counts = np.bincount(parts).tolist()
print(f"128 damaged mugs (seeds 7000-7127): objects per part count {counts}")
print(f"the damaged part is the body: {body_moved} of 128")
print(
    f"damaged handle, turn of its azimuth about the body: median {np.median(turns):.1f} deg, "
    f"> 5 deg {100 * (turns > 5).mean():.0f}%, > 10 deg {100 * (turns > 10).mean():.0f}%, "
    f"> 20 deg {100 * (turns > 20).mean():.0f}%"
)
