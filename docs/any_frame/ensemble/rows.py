# ruff: noqa: E402, E501
"""Two fine-tunes of one base as an ensemble (issue 14, a probe).

    PYTHONPATH=. python docs/any_frame/ensemble/rows.py SPLIT CHECKPOINT_A CHECKPOINT_B SETS N FRAMES

Every model call is made by both checkpoints (the same model and budgets) and the two poses of
each segment averaged (translations; quaternions sign-aligned, summed, normalised), the first
checkpoint's inference settings (refinement, snapping, score) used. Rows as
``../mirror_tta/rows.py``: the generator's frame as is (FRAMES ``given``) and every object at its
``frame.random_frame`` (``any``), moved part placed / untouched kept, one motion, for A, B and
the ensemble.
"""

import dataclasses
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
from repair_jax.repair.refine import refined_predictor


def averaged(*predicts):
    """A predictor whose poses are the mean of the given predictors' (quaternions aligned in
    sign to the first's)."""

    def run_(stacked):
        ts, qs = zip(
            *(
                (np.asarray(t, np.float32), np.asarray(q, np.float32))
                for t, q in (p(stacked) for p in predicts)
            ),
            strict=True,
        )
        q = qs[0].copy()
        for other in qs[1:]:
            q += np.where(np.sum(qs[0] * other, -1, keepdims=True) < 0, -1.0, 1.0) * other
        q /= np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
        return np.mean(ts, axis=0), q

    return run_


if __name__ == "__main__":
    split, ck_a, ck_b, sets, n, frames = sys.argv[1:7]
    n, frames = int(n), frames.split(",")
    config = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    t0 = time.time()
    print(machine_description(), ck_a, ck_b, flush=True)
    tests = run.test_sets(config, "cache", progress=False)
    ra, rb = (
        Repairer.from_pretrained(c, moved_parts="all", batch_size=16, frame="given")
        for c in (ck_a, ck_b)
    )
    pa = lambda b: ra._predict(b, ra._apply)  # noqa: E731
    pb = lambda b: rb._predict(b, rb._apply)  # noqa: E731
    refine = ra.refine or 0
    for name in sets.split(","):
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        count = batch.points.shape[0]
        for label, predict in (("A", pa), ("B", pb), ("A+B", averaged(pa, pb))):
            if "given" in frames:
                fn = refined_predictor(predict, ra.budgets, passes=refine, moved_parts="one")
                m = repair.evaluate(fn, batch, 16)
                print(
                    f"{split} {name} n={count} given refine {refine}, {label}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                    flush=True,
                )
            if "any" in frames:
                m = F.evaluate_any_frame(
                    predict,
                    batch,
                    ra.budgets,
                    16,
                    hypotheses=16,
                    seed=run.test_seed(config, name.startswith("ood")),
                    modes=("one",),
                    refine=refine,
                    snap=bool(ra.snap),
                    score=ra.score,
                )["one"]
                print(
                    f"{split} {name} n={count} any refine {refine} snap {ra.snap} score {ra.score}, {label}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                    flush=True,
                )
