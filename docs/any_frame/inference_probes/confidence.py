# ruff: noqa: E402
"""Does the chosen hypothesis' score tell a user which repairs to trust? (a probe, not exposed)

    PYTHONPATH=. python docs/any_frame/inference_probes/confidence.py SPLIT SETS

Each of ``SETS`` (the ``anyframe`` preset's held-out test sets), every object at its
``frame.random_frame`` as the ``*_anyframe`` rows, repaired by ``Repairer.from_pretrained(SPLIT,
moved_parts="one").predict_poses_any_frame`` as shipped; the scores of its hypotheses are read
from that same call (``frame.predict_any_frame``'s ``scores``, wrapped to keep them). Per object:
the chosen (lowest) score, in the frame's units and so the same at any scale, and the margin to
the runner-up. Printed: the AUROC of the score for a miss (1: every miss scores above every
placed object; 0.5: no information), the same for minus the margin, the moved parts placed
among the most confident half and 80%, and the score's quantiles.
"""

import dataclasses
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
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.inference import Repairer


def auroc(score, miss) -> float:
    """P(a missed object scores above a placed one), ties half."""
    s, m = np.asarray(score), np.asarray(miss, bool)
    if m.all() or not m.any():
        return float("nan")
    above = s[m][:, None] - s[~m][None, :]
    return float(np.mean(above > 0) + 0.5 * np.mean(above == 0))


def scored_poses(rep, framed):
    """``(t, q, scores [B, H])`` of ``rep.predict_poses_any_frame(framed)``."""
    kept, original = [], F.predict_any_frame

    def keeping(*args, **kwargs):
        kept.append(original(*args, **kwargs))
        return kept[-1]

    F.predict_any_frame = keeping
    try:
        t, q = rep.predict_poses_any_frame(framed)
    finally:
        F.predict_any_frame = original
    return t, q, kept[0].scores


if __name__ == "__main__":
    split, names = sys.argv[1], sys.argv[2].split(",")
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1)
    tests = run.test_sets(config, "cache", progress=False)
    rep = Repairer.from_pretrained(split, moved_parts="one", batch_size=16)
    print(f"{split}: score {rep.score}, refine {rep.refine}, snap {rep.snap}", flush=True)
    for name in names:
        batch = tests[name]
        n, seed = len(batch.points), test_seed(config, name.startswith("ood"))
        frames = [F.random_frame(seed + i) for i in range(n)]
        framed = [
            F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, config.budgets)
            for i, fr in enumerate(frames)
        ]
        framed = repair.RepairBatch(*(np.stack(f) for f in zip(*framed, strict=True)))
        t0 = time.time()
        t, q, scores = scored_poses(rep, framed)
        back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
        m = batch_metrics(batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))
        placed = m["moved_success"] >= 0.5
        ranked = np.sort(scores, 1)
        score, margin = ranked[:, 0], ranked[:, 1] - ranked[:, 0]
        order = np.argsort(score, kind="stable")
        best = {f: np.mean(placed[order[: int(round(f * n))]]) for f in (0.5, 0.8)}
        print(
            f"{split} {name} n={n}: placed {np.mean(placed):.4f}; AUROC for a miss: score "
            f"{auroc(score, ~placed):.3f}, minus the margin {auroc(-margin, ~placed):.3f}; placed "
            f"among the most confident 50% {best[0.5]:.3f}, 80% {best[0.8]:.3f} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )
        for label, sel in (("placed", placed), ("missed", ~placed)):
            if sel.any():
                print(
                    f"  score of the {label}: 10/50/90% {np.percentile(score[sel], [10, 50, 90])}"
                )
