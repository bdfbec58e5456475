"""Nearest training node of each part of the real 3-leg stool (all node dimensions over one
global scale), after describe.py and squat.py."""

import os
import pickle

import numpy as np

WORK = os.environ.get("PROBE_DIR", "results/classifier_probe")


def L(n):
    return pickle.load(open(os.path.join(WORK, f"{n}.pkl"), "rb"))


tr = [L(n) for n in ["train_0_120_real2_0_5000", "train_120_120_real2_0_5000", "squat"]]
nodes = [x for t in tr for x in t["nodes"]]
labels = [y for t in tr for y in t["labels"]]
allv = np.concatenate(nodes)
mu = allv.mean(0)
sc = allv.std()
d = L("real")
i = d["names"].index("stool_3leg_cassianokc")
q = (d["nodes"][i] - mu) / sc
print("dims", q.shape)
for part in range(len(q)):
    best = []
    for g, (n, lab) in enumerate(zip(nodes, labels, strict=True)):
        z = (n - mu) / sc
        dist = np.linalg.norm(z - q[part], axis=1)
        best.append((dist.min(), lab, g))
    best.sort()
    print("part", part, [(round(b[0], 2), b[1]) for b in best[:8]])
# VFH vs placement contribution
z = (d["nodes"][i] - mu) / sc
print(
    "vfh norm",
    np.linalg.norm(z[:, :-6], axis=1).round(2),
    "place norm",
    np.linalg.norm(z[:, -6:], axis=1).round(2),
)
# squat stools: vfh of legs distance to real stool legs
sq = L("squat")
legs_real = q[1:]
dl = [
    np.linalg.norm(((n - mu) / sc)[:, :-6][:, None] - legs_real[None, :, :-6], axis=2).min()
    for n in sq["nodes"]
]
print("squat legs nearest vfh dist", np.percentile(dl, [0, 50]).round(2))
tb = [n for n, lab in zip(nodes, labels, strict=True) if lab == "table"]
dl = [
    np.linalg.norm(((n - mu) / sc)[:, :-6][:, None] - legs_real[None, :, :-6], axis=2).min()
    for n in tb
]
print("table legs nearest vfh dist", np.percentile(dl, [0, 50]).round(2))
