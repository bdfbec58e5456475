# ruff: noqa: E501
"""Refinement passes and the contraction bound on a split's held-out test sets (issue 14 probe).

    python docs/any_frame/refine/passes.py SPLIT CHECKPOINT SETS FRAME PASSES CONTRACTION

SETS: comma-separated test sets of ``experiments.repair`` (``gt``, ``ood_gt``, ``coacd``, ...;
the anyframe preset's, built or read from ``cache/``); FRAME: ``given`` (the generator's frame
as is) or ``any`` (every object at its random yaw, scale and offset, 16 yaw hypotheses);
PASSES: comma-separated pass counts; CONTRACTION: ``none`` or a number
(``repair_jax.repair.refine.refine_poses``). Prints moved part placed / untouched kept with the
one-motion prior, one line per set and pass count.
"""

import dataclasses
import sys
import time
import warnings

warnings.filterwarnings("ignore")

from experiments.repair import presets, run  # noqa: E402
from repair_jax import repair  # noqa: E402
from repair_jax.machine import machine_description  # noqa: E402
from repair_jax.repair import frame as F  # noqa: E402
from repair_jax.repair.inference import Repairer  # noqa: E402
from repair_jax.repair.refine import refined_predictor  # noqa: E402


def main(split, checkpoint, sets, frame, passes, contraction):
    rho = None if contraction == "none" else float(contraction)
    config = dataclasses.replace(presets.anyframe(), split=split)
    t0 = time.time()
    print(machine_description(), flush=True)
    tests = run.test_sets(config, "cache", progress=False)
    raw = Repairer.from_pretrained(checkpoint, moved_parts="all", batch_size=16, frame="given")
    predict = lambda b: raw._predict(b, raw._apply)  # noqa: E731
    for name in sets.split(","):
        for p in map(int, passes.split(",")):
            if frame == "given":
                fn = refined_predictor(
                    predict, raw.budgets, passes=p, moved_parts="one", contraction=rho
                )
                m = repair.evaluate(fn, tests[name], 16)
            else:
                seed = run.test_seed(config, name.startswith("ood"))
                m = F.evaluate_any_frame(
                    predict,
                    tests[name],
                    raw.budgets,
                    16,
                    hypotheses=16,
                    seed=seed,
                    modes=("one",),
                    refine=p,
                    contraction=rho,
                )["one"]
            print(
                f"{split} {name} {frame} passes {p} contraction {contraction}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main(*sys.argv[1:7])
