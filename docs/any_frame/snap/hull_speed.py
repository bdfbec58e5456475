# ruff: noqa
"""The prefiltered hull (repair_jax.repair.facing.convex_hull_2d) against the plain monotone
chain on 4096 normal points, 32 calls each (what one snapped 16-object chunk asks).

    PYTHONPATH=. python docs/any_frame/snap/hull_speed.py
"""

import time

import numpy as np

from repair_jax.machine import machine_description
from repair_jax.repair import facing


def plain(points):
    """The same chain on every point: no prefilter."""
    return facing._monotone_chain(np.unique(np.asarray(points, np.float64).reshape(-1, 2), axis=0))


print(machine_description())
pts = np.random.default_rng(0).normal(size=(4096, 2))
assert np.array_equal(facing.convex_hull_2d(pts), plain(pts))
for name, fn in (("prefiltered", facing.convex_hull_2d), ("plain", plain)):
    t = time.perf_counter()
    for _ in range(32):
        fn(pts)
    print(f"{name}: {time.perf_counter() - t:.2f} s for 32 hulls of 4096 points")
