"""First-call cost of ``Repairer.repair``: the compilations a user's first repair waits for.

    PYTHONPATH=. python docs/benchmarks/first_repair.py tables chairs

For each shipped checkpoint (its defaults: yaw hypotheses, snapping, refinement), one damaged
procedural object as a segmented cloud: the first call (compilation + run), the number of XLA
compilations it triggers, and a second call on another object of the same size (run only).
Run it at two commits in one session to compare them.
"""

from __future__ import annotations

import sys
import time
import warnings

import jax
import numpy as np

from benchmarks.roofline import machine_description
from repair_jax.data import damage, sampling, shapes
from repair_jax.repair.inference import Repairer

_COMPILES = [0]


def _count(event, duration, **kw):
    if event == "/jax/core/compile/backend_compile_duration":
        _COMPILES[0] += 1


def _cloud(kind: str, seed: int):
    points, ids = sampling.sample_surface_points(shapes.generate(kind, seed), 2048, seed)
    rng = np.random.default_rng(seed)
    moved, _ = damage.damage_points(points, ids, rng, damage.DamageConfig(), part=1)
    return moved.astype(np.float32), ids


def main(names) -> None:
    print("machine:", machine_description())
    jax.monitoring.register_event_duration_secs_listener(_count)
    kinds = {"chairs": "chair", "tables": "table", "mugs": "mug"}
    for name in names:
        repairer = Repairer.from_pretrained(name, batch_size=1)
        before = _COMPILES[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            repairer.repair([_cloud(kinds[name], 1)])
            first = time.perf_counter() - t0
            compiles = _COMPILES[0] - before
            t0 = time.perf_counter()
            repairer.repair([_cloud(kinds[name], 2)])
            second = time.perf_counter() - t0
        print(
            f"{name}: first call {first:.1f} s ({compiles} compilations), second call "
            f"{second:.1f} s"
        )


if __name__ == "__main__":
    main(sys.argv[1:] or ["tables", "chairs"])
