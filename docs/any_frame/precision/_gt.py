"""The held-out test sets the probes of this folder read (shared loading lines)."""

import dataclasses

import numpy as np

from experiments.repair import presets, run
from repair_jax import repair


def gt_batch(split: str, n: int):
    """``(config, batch)``: the anyframe preset's config for ``split`` (gt and ood_gt only,
    built in this process: no main guard) and the first ``n`` objects of its ``gt`` test set,
    cached in ``cache``."""
    config = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    tests = run.test_sets(config, "cache", progress=False)
    return config, repair.RepairBatch(*(np.asarray(f)[:n] for f in tests["gt"]))
