"""Training probe: N extra squat-stool chairs (variety real2), described as step 1 does."""

import os
import pickle
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from describe import WORK, task_graph

from repair_jax.data import variety
from repair_jax.parallel import process_map


def main():
    seeds = []
    s = 700000
    while len(seeds) < int(sys.argv[1]):
        rng = np.random.default_rng([s, 0, 2])
        if (
            rng.random() >= variety.P_BASE
            and variety.choice(rng, variety.KINDS_BY_VARIETY["real2"]["chair"]) == "squat_stool"
        ):
            seeds.append(s)
        s += 1
    tasks = [
        (("chair", sd, "real2", 0), seg, 900000 + 2 * i + (seg == "crease"))
        for i, sd in enumerate(seeds)
        for seg in ("given", "crease")
    ]
    t = time.time()
    g = list(process_map(task_graph, tasks, workers=2))
    pickle.dump(
        dict(
            nodes=[x[0] for x in g],
            adjs=[x[1] for x in g],
            labels=["chair"] * len(g),
            tasks=[x[0] for x in tasks],
        ),
        open(os.path.join(WORK, "squat.pkl"), "wb"),
    )
    print(len(g), time.time() - t)


if __name__ == "__main__":
    main()
