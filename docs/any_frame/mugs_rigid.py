"""Mugs scored up to a motion of the whole object (issue 14): ``shape_success_rigid`` beside
the moved-part score, for each checkpoint given (a shipped name or a folder), on the first
objects of the held-out ``gt`` test set of ``experiments.repair`` (cached under ``cache/``),
one-motion prior; ``--set ood_gt`` scores the held-out mugs with extra handles instead.

    python docs/any_frame/mugs_rigid.py mugs /tmp/af/runs/mugs_final/checkpoint_graph --objects 64
    python docs/any_frame/mugs_rigid.py mugs --set ood_gt --objects 64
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


def main():
    p = argparse.ArgumentParser()
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--objects", type=int, default=64)
    p.add_argument("--cache", default="cache")
    p.add_argument("--set", default="gt", choices=("gt", "ood_gt"))
    args = p.parse_args()
    print(machine_description(), f"load {os.getloadavg()[0]:.1f}")
    config = dataclasses.replace(
        presets.PRESETS["anyframe"], split="mugs", coacd_test_objects=0, crease_test_objects=0
    )
    test_set = repair_run.test_sets(config, args.cache, progress=False)[args.set]
    batch = repair.RepairBatch(*(f[: args.objects] for f in test_set))
    for ck in args.checkpoints:
        t0 = time.perf_counter()
        raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
        one = Repairer.from_pretrained(ck, moved_parts="one", batch_size=16, frame="given")
        rows = {"generator's frame": repair.evaluate(one.predict_poses, batch, 16)}
        seed = repair_run.test_seed(config, args.set == "ood_gt")
        got = F.evaluate_any_frame(
            raw.predict_poses, batch, raw.budgets, 16, hypotheses=16, seed=seed, modes=("one",)
        )
        rows["any frame (16 hypotheses)"] = got["one"]
        for name, m in rows.items():
            print(
                f"{ck}: {name}: moved part placed {100 * m['moved_success']:.1f}%, untouched kept "
                f"{100 * m['untouched_success']:.1f}%, shape {100 * m['shape_success']:.1f}%, "
                f"shape up to a rigid motion {100 * m['shape_success_rigid']:.1f}% "
                f"({int(m['count'])} mugs, {args.set})"
            )
        print(f"{ck}: {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
