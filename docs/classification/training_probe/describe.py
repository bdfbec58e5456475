"""Training probe of the shipped classifier (issue 15), step 1 (see README.md here).
Describe graphs once: training (per_class, variety real, given+crease, random frames, extra legs
optional) and eval sets (ood_large given generator, real meshes auto x seeds)."""

import dataclasses
import os
import pickle
import sys
import time

import numpy as np

from experiments.classifier.evaluate import procedural_set, real_objects
from experiments.classifier.presets import CLASSES, default
from experiments.classifier.run import _describe_task
from repair_jax.classify.part_features import object_graph, prepare_input
from repair_jax.data.shapes import object_seed
from repair_jax.parallel import process_map

WORK = os.environ.get("PROBE_DIR", "results/classifier_probe")  # the described graphs
os.makedirs(WORK, exist_ok=True)

P = default()
# The probe describes without the VFH blur (smooth.py adds it afterwards, as it was chosen).
S = dataclasses.replace(P.features, vfh_smoothing=0.0)


def task_graph(t):
    """The shipped preset's own description of one training object, in frame ``frame_seed``."""
    (label, seed, variety, extra), seg, frame_seed = t
    return _describe_task(((label, seed, extra, variety), seg, frame_seed, S))


def eval_graph(t):
    obj, seg, seed = t
    return object_graph(prepare_input(obj, S, seed, segmentation=seg, what=obj.name), S)


def main():
    which = sys.argv[1]
    t0 = time.time()
    if which.startswith("train"):
        # train:<first>:<count>:<variety>:<extra_prob>:<seedbase>
        _, first, count, variety, pextra, base = which.split(":")
        first, count, pextra, base = int(first), int(count), float(pextra), int(base)
        tasks, labels = [], []
        for ci, c in enumerate(CLASSES):
            for i in range(first, first + count):
                s = object_seed(base + ci, i)
                r = np.random.default_rng([s, 77])
                extra = int(r.integers(1, 4)) if r.random() < pextra else 0
                for seg in ("given", "crease"):
                    tasks.append(
                        (
                            (c, s, variety, extra),
                            seg,
                            500000 + ci * 100000 + i * 2 + (seg == "crease"),
                        )
                    )
                    labels.append(c)
        graphs = list(process_map(task_graph, tasks, workers=2))
        out = dict(
            nodes=[g[0] for g in graphs],
            adjs=[g[1] for g in graphs],
            labels=labels,
            tasks=[t[0] for t in tasks],
        )
    elif which == "ood_large":
        objs = procedural_set("ood_large")
        graphs = list(
            process_map(eval_graph, [(o, "given", i) for i, o in enumerate(objs)], workers=2)
        )
        out = dict(
            nodes=[g[0] for g in graphs],
            adjs=[g[1] for g in graphs],
            labels=[o.label for o in objs],
            names=[o.name for o in objs],
        )
    elif which == "real":
        objs = real_objects("../shared/real_meshes")
        tasks = [(o, "auto", 1000 * s + i) for s in range(5) for i, o in enumerate(objs)]
        graphs = list(process_map(eval_graph, tasks, workers=2))
        out = dict(
            nodes=[g[0] for g in graphs],
            adjs=[g[1] for g in graphs],
            labels=[t[0].label for t in tasks],
            names=[t[0].name for t in tasks],
        )
    pickle.dump(out, open(os.path.join(WORK, which.replace(":", "_") + ".pkl"), "wb"))
    print(which, len(out["nodes"]), f"{time.time() - t0:.0f} s", os.getloadavg(), flush=True)


if __name__ == "__main__":
    main()
