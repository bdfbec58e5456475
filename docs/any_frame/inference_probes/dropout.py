# ruff: noqa: E402
"""Is the placement error variance over the input's points, or bias? (a probe, not used)

    PYTHONPATH=. python docs/any_frame/inference_probes/dropout.py SPLIT N K KEEP SETS

The first ``N`` objects of each of ``SETS`` (the ``anyframe`` preset's held-out test sets), the
generator's frame, the shipped checkpoint ``SPLIT``'s raw poses with the one-motion prior
(``keep_one_motion``), one pass: as given, and from ``K`` views that each keep a random share
``KEEP`` of every segment's points (``point_mask``; every segment keeps its first point). Printed:
moved part placed as given, the mean over the views, with the views' poses averaged (translation
mean, sign-aligned quaternion mean), and by an oracle that takes any view that places it.
"""

import dataclasses
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer

if __name__ == "__main__":
    split, n, k, keep = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1)
    sets = run.test_sets(config, "cache", progress=False)
    rep = Repairer.from_pretrained(split, moved_parts="all", batch_size=16)
    for name in sys.argv[5].split(","):
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in sets[name]))
        fields = (batch.points, batch.point_mask, batch.part_mask, batch.centers)
        t0 = time.time()

        def one(t, q, fields=fields):
            return [np.asarray(x) for x in keep_one_motion(*map(jnp.asarray, (*fields, t, q)))]

        m0 = batch_metrics(batch, *one(*rep.predict_poses(batch)))
        rng = np.random.default_rng(0)
        ts, qs, placed = [], [], []
        for _ in range(k):
            mask = batch.point_mask & (rng.random(batch.point_mask.shape) < keep)
            mask[..., 0] |= batch.point_mask[..., 0]
            t, q = rep.predict_poses(batch._replace(point_mask=mask))
            ts.append(t)
            qs.append(q)
            placed.append(batch_metrics(batch, *one(t, q))["moved_success"])
        qs = np.stack(qs)  # [K, B, P, 4]
        qs = np.where(np.sum(qs * qs[:1], -1, keepdims=True) < 0, -qs, qs).mean(0)
        qs /= np.linalg.norm(qs, axis=-1, keepdims=True)
        m1 = batch_metrics(batch, *one(np.mean(ts, 0), qs))
        print(
            f"{split} {name} n={len(batch.points)} K={k} keep={keep}: moved placed as given "
            f"{np.nanmean(m0['moved_success']):.4f} (kept {np.nanmean(m0['untouched_success']):.4f})"
            f", mean over views {np.mean(placed):.4f}, views averaged "
            f"{np.nanmean(m1['moved_success']):.4f} (kept {np.nanmean(m1['untouched_success']):.4f})"
            f", any view (oracle) {np.mean(np.max(placed, 0)):.4f} ({time.time() - t0:.0f} s)",
            flush=True,
        )
