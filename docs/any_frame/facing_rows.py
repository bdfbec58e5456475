"""The ``*_facing`` rows for the shipped checkpoints (issue 14): the held-out test sets of
``experiments.repair --preset anyframe`` (cached under ``cache/``), given in the generator's
frame and repaired three ways, moved part placed / untouched parts kept (one-motion prior):

- ``given``: the model's frame as is (``Repairer(frame="given")``);
- ``facing``: the input's own facing, position and scale from the observed cloud
  (``Repairer(frame="facing")``: one hypothesis, the frame the model was trained in);
- ``any``: every object at a random yaw, scale 0.3-5 and offset up to 20, 16 yaw hypotheses.

    python docs/any_frame/facing_rows.py chairs tables --gt-only tables [--any] \
        > docs/any_frame/facing_rows.txt
"""

import argparse
import dataclasses
import os
import time
import warnings

warnings.filterwarnings("ignore")

from experiments.repair import presets  # noqa: E402
from experiments.repair import run as repair_run  # noqa: E402
from repair_jax import repair  # noqa: E402
from repair_jax.machine import machine_description  # noqa: E402
from repair_jax.repair import frame as F  # noqa: E402
from repair_jax.repair.inference import Repairer  # noqa: E402

p = argparse.ArgumentParser()
p.add_argument("splits", nargs="+")
p.add_argument("--any", action="store_true", help="also the any-frame rows (slow)")
p.add_argument("--cache", default="cache")
p.add_argument("--gt-only", nargs="*", default=[], help="splits without CoACD/crease sets")
args = p.parse_args()
print(machine_description(), f"load {os.getloadavg()[0]:.1f}")
for split in args.splits:
    t0 = time.perf_counter()
    raw = Repairer.from_pretrained(split, moved_parts="all", batch_size=16, frame="given")
    one = Repairer.from_pretrained(split, moved_parts="one", batch_size=16, frame="given")
    config = presets.PRESETS["anyframe"]
    skip = {"coacd_test_objects": 0, "crease_test_objects": 0} if split in args.gt_only else {}
    config = dataclasses.replace(config, split=split, **skip)
    tests = repair_run.test_sets(config, args.cache, progress=False)
    predict = raw.predict_poses
    for name, batch in tests.items():
        row = {}
        got = repair.evaluate(one.predict_poses, batch, 16)
        row["given"] = got
        hows = [("facing", dict(hypotheses=1, moved=False))]
        if args.any:
            seed = repair_run.test_seed(config, "ood" in name)
            hows.append(("any", dict(hypotheses=16, seed=seed)))
        for how, kw in hows:
            got_how = F.evaluate_any_frame(predict, batch, raw.budgets, 16, modes=("one",), **kw)
            row[how] = got_how["one"]
        cells = "  ".join(
            f"{how} {100 * m['moved_success']:.1f}% / {100 * m['untouched_success']:.1f}%"
            for how, m in row.items()
        )
        print(f"{split:7s} {name:7s} n={int(got['count']):4d}  {cells}", flush=True)
    print(f"{split}: {time.perf_counter() - t0:.0f} s", flush=True)
