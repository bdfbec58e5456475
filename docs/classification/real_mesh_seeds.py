"""Real-mesh accuracy of the shipped classifier over 5 sampling seed bases, in the generator's
frame and at a random yaw, scale and offset (`experiments.classifier.evaluate.in_frame`).

    PYTHONPATH=. python docs/classification/real_mesh_seeds.py --data ../shared/real_meshes \
        > docs/classification/real_mesh_seeds.txt

Object i of seed base s is sampled with seed 1000 s + i (`Classifier.predict(..., seed=1000 s)`;
`results.md` uses s = 0). Prints the machine, the load, the accuracy per seed base and the
mean, and every miss as (seed base index, predicted label, its probability, segments).
"""

import argparse
import os

import numpy as np

from experiments.classifier.evaluate import in_frame
from experiments.real_meshes.manifest import load_entry, read_manifest
from repair_jax.classify.classifier import Classifier
from repair_jax.machine import machine_description


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default="../shared/real_meshes")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--checkpoint", default=None, help="folder (default: the shipped model)")
    args = parser.parse_args()
    print(machine_description(), "load", os.getloadavg())
    clf = Classifier.from_pretrained(args.checkpoint)
    objs = [load_entry(e)[0] for e in read_manifest(args.data)]
    for frame in ("generator", "moved"):
        accs, wrong = [], {}
        for s in range(args.seeds):
            res = clf.predict(in_frame(objs, frame), seed=1000 * s)
            for o, r in zip(objs, res, strict=True):
                if r.label != o.label:
                    miss = (s, r.label, round(float(r.probabilities[r.label]), 3))
                    wrong.setdefault(o.name, []).append((*miss, int(r.segments.max()) + 1))
            accs.append(np.mean([r.label == o.label for r, o in zip(res, objs, strict=True)]))
        per_seed = [round(100 * float(a), 1) for a in accs]
        print(f"{frame}: accuracy per seed base {per_seed}, mean {100 * np.mean(accs):.1f}%")
        for name, misses in wrong.items():
            print(f"  wrong: {name} {misses}")
    print("load", os.getloadavg())


if __name__ == "__main__":
    main()
