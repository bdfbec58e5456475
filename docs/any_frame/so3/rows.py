# ruff: noqa: E402
"""No known up axis through the public API: ``Repairer(frame="so3")`` (issue 14, Deliver 1).

    PYTHONPATH=. python docs/any_frame/so3/rows.py SPLIT N CHOICES

The first ``N`` held-out ``gt`` objects of the ``anyframe`` preset's test set, each turned by
``frame.random_frame(seed + i, so3=True)`` (a tilt uniform in SO(3), a yaw, a scale 0.3-5 and an
offset up to 20: the seeds of ``experiments.repair``'s ``gt_so3`` row, whose 32 objects are the
first 32 here), repaired by the shipped checkpoint ``SPLIT`` through
``Repairer.predict_poses_any_frame`` with ``moved_parts="one"`` and scored back in the
generator's frame. CHOICES, a comma list: ``so3`` (``frame="so3"`` as shipped: ``hull+pca``
up hypotheses, the relative prior; ``hull`` when ``rows_*.txt`` were run), ``so3_pca`` (``up_hypotheses="pca"``: the six principal axes), ``so3_hull`` (``"hull"``),
``so3_hull_pca`` (``"hull+pca"``: both, twice the hypotheses; ``SEED=6000``: validation
objects, the ``gt`` set of that seed), ``so3_own`` (``one_motion="own"``:
the checkpoint's own poses), ``any`` (``frame="any"``: the input taken as z-up, as a user who does
not know the up axis and does not say so gets).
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
from repair_jax.repair.evaluate import batch_metrics
from repair_jax.repair.inference import Repairer

CHOICES = {
    "so3": {"frame": "so3"},
    "so3_own": {"frame": "so3", "one_motion": "own"},
    "so3_own_pca": {"frame": "so3", "one_motion": "own", "up_hypotheses": "pca"},
    "any": {"frame": "any"},
    "so3_pca": {"frame": "so3", "up_hypotheses": "pca"},
    "so3_hull": {"frame": "so3", "up_hypotheses": "hull"},
    "so3_hull_pca": {"frame": "so3", "up_hypotheses": "hull+pca"},
}


def so3_objects(split: str, n: int, seed: int | None = None):
    """``(config, batch, frames, framed)``: the first ``n`` held-out ``gt`` objects of the
    ``anyframe`` preset (of ``seed``'s set if given: the gt set only), their SO(3) frames
    ``random_frame(test_seed + i, so3=True)`` and the objects in them (stacked)."""
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1)
    if seed is not None:
        config = dataclasses.replace(config, seed=seed, coacd_test_objects=0, crease_test_objects=0)
    batch = run.test_sets(config, "cache", progress=False)["gt"]
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in batch))
    first = run.test_seed(config, False)
    frames = [F.random_frame(first + i, so3=True) for i in range(n)]
    framed = [
        F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, config.budgets)
        for i, fr in enumerate(frames)
    ]
    framed = repair.RepairBatch(*(np.stack(f) for f in zip(*framed, strict=True)))
    return config, batch, frames, framed


if __name__ == "__main__":
    split, n, choices = sys.argv[1], int(sys.argv[2]), sys.argv[3].split(",")
    seed = int(os.environ["SEED"]) if os.environ.get("SEED") else None  # 6000: validation
    print(machine_description(), split, n, "seed", 0 if seed is None else seed, flush=True)
    config, batch, frames, framed = so3_objects(split, n, seed)
    for name in choices:
        t0 = time.time()
        rep = Repairer.from_pretrained(split, moved_parts="one", batch_size=16, **CHOICES[name])
        t, q = rep.predict_poses_any_frame(framed)
        back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
        m = batch_metrics(batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))
        first = {k: np.nanmean(v[:32]) for k, v in m.items()}
        print(
            f"{split} {name} (frame {rep.frame}, up {rep.up_hypotheses}, one_motion {rep.one_motion}, snap {rep.snap}, "
            f"refine {rep.refine}, score {rep.score}, facing prior {rep.facing_prior}): "
            f"{n} objects moved placed {np.nanmean(m['moved_success']):.4f} untouched kept "
            f"{np.nanmean(m['untouched_success']):.4f} shape up to a rigid motion "
            f"{np.nanmean(m['shape_success_rigid']):.4f}; the first 32: moved "
            f"{first['moved_success']:.4f} untouched {first['untouched_success']:.4f} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )
