# ruff: noqa: E402
"""The shipped inference of a checkpoint against variants of it, in any frame (a probe).

    PYTHONPATH=. python docs/any_frame/inference_probes/rows.py SPLIT SETS N VARIANTS

The first ``N`` objects of each of ``SETS`` (a comma list of the ``anyframe`` preset's held-out
test sets: ``gt``, ``coacd``, ``crease``, ``ood_gt``; ``SEED=6000``: the validation ``gt`` and
``ood_gt`` sets), every object at its ``frame.random_frame`` as ``experiments.repair``'s
``*_anyframe`` rows, repaired by the shipped checkpoint ``SPLIT`` through
``frame.evaluate_any_frame`` with the checkpoint's own inference choices (yaw hypotheses,
refinement passes, snap, score, facing prior) changed as each of ``VARIANTS`` says (a comma list
of :data:`VARIANTS`), the one-motion prior kept (``moved_parts="one"``): moved part placed and
untouched parts kept, scored in the generator's frame. ``CHECKPOINT=DIR`` repairs with that
checkpoint instead of the shipped one (variant ``shipped``: that checkpoint's own inference).
"""

import dataclasses
import os
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets, run
from experiments.repair.data import test_seed
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

#: How each variant changes the checkpoint's inference.
VARIANTS = {
    "shipped": {},
    "facing": {"hypotheses": 1, "moved": False},  # facing known: position and scale unknown
    "nosnap": {"snap": False},
    "noprior": {"facing_prior": "none"},
    "h32": {"hypotheses": 32},
    "refine2": {"refine": 2},
    "refine6": {"refine": 6},
}


def placed_and_kept(rep, batch, budgets, seed, **overrides) -> dict:
    """``frame.evaluate_any_frame``'s one-motion metrics of ``batch`` repaired by ``rep`` with
    its own inference choices, changed by ``overrides`` (e.g. ``hypotheses=1, moved=False``:
    the facing known)."""
    base = {
        "hypotheses": rep.yaw_hypotheses,
        "refine": rep.refine,
        "snap": bool(rep.snap),
        "score": rep.score,
        "facing_prior": rep.facing_prior,
    }
    return F.evaluate_any_frame(
        lambda b: rep._predict(b, rep._apply_holding_all),
        batch,
        budgets,
        16,
        seed=seed,
        modes=("one",),
        **{**base, **overrides},
    )["one"]


if __name__ == "__main__":
    split, sets, n = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
    variants = sys.argv[4].split(",")
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1)
    if os.environ.get("SEED"):
        seed = int(os.environ["SEED"])
        config = dataclasses.replace(config, seed=seed, coacd_test_objects=0, crease_test_objects=0)
    tests = run.test_sets(config, "cache", progress=False)
    # CHECKPOINT=DIR: a checkpoint of your own instead of the shipped one of SPLIT.
    rep = Repairer.from_pretrained(
        os.environ.get("CHECKPOINT", split), moved_parts="one", batch_size=16
    )
    print(
        f"seed {config.seed}; {split}'s inference: {rep.yaw_hypotheses} yaw hypotheses, refine "
        f"{rep.refine}, snap {rep.snap}, score {rep.score}, facing prior {rep.facing_prior}",
        flush=True,
    )
    for name in sets:
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        seed = test_seed(config, name.startswith("ood"))
        for v in variants:
            t0 = time.time()
            got = placed_and_kept(rep, batch, config.budgets, seed, **VARIANTS[v])
            print(
                f"{split} {name} n={len(batch.points)} {v}: moved placed "
                f"{got['moved_success']:.4f} untouched kept {got['untouched_success']:.4f} "
                f"({time.time() - t0:.0f} s)",
                flush=True,
            )
