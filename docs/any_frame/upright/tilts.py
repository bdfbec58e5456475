# ruff: noqa
"""How far from horizontal is the convex-hull face under the centroid of *undamaged* held-out
mugs (the upright rule's cue, `probe.py`)?

    PYTHONPATH=. python docs/any_frame/upright/tilts.py N
"""

import dataclasses, sys, warnings

warnings.filterwarnings("ignore")
import numpy as np

sys.argv = [sys.argv[0], "mugs", "mugs", "gt", sys.argv[1]]
src = open("docs/any_frame/upright/probe.py").read()
exec(src.split("config = dataclasses")[0])  # bottom_tilt and the imports, nothing run
config = dataclasses.replace(
    presets.anyframe(), split="mugs", workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), flush=True)
batch = run.test_sets(config, "cache", progress=False)["gt"]
tg, pm, km = (
    np.asarray(f)[: int(sys.argv[4])] for f in (batch.target, batch.point_mask, batch.part_mask)
)
tilts = np.array(
    [bottom_tilt(tg[i][pm[i] & km[i][:, None]].astype(np.float64)) for i in range(len(tg))]
)
print(
    f"{len(tilts)} undamaged mugs: tilt of the face under the centroid, degrees: median {np.median(tilts):.1f}, over 2: {int((tilts > 2).sum())}, over 10: {int((tilts > 10).sum())}, max {tilts.max():.1f}"
)
