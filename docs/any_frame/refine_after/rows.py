# ruff: noqa: E402, E501
"""Refinement after the choice (issue 14, a probe).

    PYTHONPATH=. python docs/any_frame/refine_after/rows.py SPLIT CHECKPOINT SETS N PASSES

``predict_any_frame(refine=R, snap=True)`` refines all six snap candidates and chooses among them
by their refined repairs. Here the choice is the unrefined one (``refine=0``: the shipped `chairs`'
choice), and only then is the chosen hypothesis refined ``R`` passes in its frame
(:func:`repair_jax.repair.refine.refine_poses`, the default contraction): the choice and the
precision decoupled. ``frame.predict_any_frame`` is replaced for the run (``after_choice``), so
``evaluate_any_frame`` and ``Repairer`` use it unchanged. Rows: every held-out object at its
``frame.random_frame``, the checkpoint's snapping and score, moved part placed / untouched kept,
one motion; PASSES a comma list (0 is the shipped pipeline).
"""

import dataclasses
import os
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refine_poses

ORIGINAL = F.predict_any_frame
# CONTRACTION=c in the environment: the refinement's contraction bound instead of the caller's.
CONTRACTION = float(os.environ["CONTRACTION"]) if os.environ.get("CONTRACTION") else None


def after_choice(
    predict, batch, budgets, *, refine=0, contraction=F.DEFAULT_CONTRACTION, reframe=False, **kw
):
    """:func:`frame.predict_any_frame` choosing unrefined, then refining the chosen hypothesis."""
    pred = ORIGINAL(predict, batch, budgets, refine=0, contraction=contraction, **kw)
    if not refine:
        return pred
    framed = F._stack(
        batch,
        [
            F.to_frame(type(batch)(*(np.asarray(f)[i] for f in batch)), fr, budgets)
            for i, fr in enumerate(pred.frames)
        ],
    )
    t, q = predict(framed)  # the chosen hypothesis' poses, again
    bound = contraction if CONTRACTION is None else CONTRACTION
    t, q, kept = refine_poses(predict, framed, t, q, budgets, passes=refine, contraction=bound)
    back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(pred.frames)]
    return F.AnyFramePrediction(
        np.stack([b[0] for b in back]),
        np.stack([b[1] for b in back]),
        pred.frames,
        pred.scores,
        kept,
    )


if __name__ == "__main__":
    split, ck, sets, n, passes = (
        sys.argv[1],
        sys.argv[2],
        sys.argv[3],
        int(sys.argv[4]),
        sys.argv[5],
    )
    config = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    t0 = time.time()
    print(machine_description(), ck, flush=True)
    tests = run.test_sets(config, "cache", progress=False)
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    plain = lambda b: raw._predict(b, raw._apply)  # noqa: E731
    F.predict_any_frame = after_choice
    for name in sets.split(","):
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        for p in (int(x) for x in passes.split(",")):
            m = F.evaluate_any_frame(
                plain,
                batch,
                raw.budgets,
                16,
                hypotheses=16,
                seed=run.test_seed(config, name.startswith("ood")),
                modes=("one",),
                refine=p,
                snap=bool(raw.snap),
                score=raw.score,
            )["one"]
            print(
                f"{split} {name} n={batch.points.shape[0]} any, snap {raw.snap} score {raw.score}, {p} passes after the choice (contraction {CONTRACTION or F.DEFAULT_CONTRACTION}): moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                flush=True,
            )
