"""Training probe, step 2: train an ensemble on described sets (a+b+...) with GraphNetConfig
overrides (JSON), print 150-object OOD and real-mesh (5 seed bases) accuracy."""

import dataclasses
import json
import os
import pickle
import sys
import time

import numpy as np

from experiments.classifier.presets import CLASSES, default
from repair_jax.classify.classifier import fit_classifier

P = default()
WORK = os.environ.get("PROBE_DIR", "results/classifier_probe")


def load(n):
    return pickle.load(open(os.path.join(WORK, f"{n}.pkl"), "rb"))


def main():
    sets = sys.argv[1].split("+")
    kw = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
    seed = int(kw.pop("seed", 0))
    suffix = kw.pop("suffix", "")  # evaluate on ood_large<suffix>, real<suffix> (smooth.py)
    nodes, adjs, labels = [], [], []
    for n in sets:
        d = load(n)
        nodes += d["nodes"]
        adjs += d["adjs"]
        labels += d["labels"]
    cfg = dataclasses.replace(P.gnn, **kw)
    t = time.time()
    clf = fit_classifier(
        nodes, adjs, labels, classes=CLASSES, settings=P.features, config=cfg, seed=seed
    )
    tt = time.time() - t
    out = [f"{sets} {kw} seed={seed} n={len(nodes)} train {tt:.0f}s load {os.getloadavg()[0]:.1f}"]
    for ev in ("ood_large" + suffix, "real" + suffix):
        d = load(ev)
        p = clf.predict_graphs(d["nodes"], d["adjs"]).mean(1)
        pred = np.array(CLASSES)[p.argmax(-1)]
        ok = pred == np.array(d["labels"])
        named = zip(d["names"], pred, ok, strict=True)
        wrong = sorted({f"{nm}->{pr}" for nm, pr, k in named if not k})
        if ev.startswith("real"):
            per = ok.reshape(5, -1).mean(1)
            for nm in ("stool_3leg_cassianokc", "chair_sled_iamaod"):
                idx = [j for j, x in enumerate(d["names"]) if x == nm]
                out.append(f"  {nm} p(chair) {np.round(p[idx, 0], 3).tolist()}")
            out.append(
                f"  real per seed {np.round(100 * per, 1).tolist()} "
                f"mean {100 * ok.mean():.1f}%  wrong {wrong}"
            )
        else:
            out.append(f"  ood_large {100 * ok.mean():.1f}%  wrong {wrong}")
    print("\n".join(out), flush=True)


main()
