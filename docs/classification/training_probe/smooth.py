"""Training probe: the described sets with each VFH sub-histogram blurred by a gaussian of
sigma bins (viewpoint block: sigma * 128 / 45), written as <set>_s<sigma>.pkl.

    PYTHONPATH=. python docs/classification/training_probe/smooth.py 1 <set> <set> ...

The library's repair_jax.classify.descriptors.smooth_vfh reflects at the block ends where
this probe repeated the end bin (mode "nearest"): the mass at the ends differs slightly."""

import os
import pickle
import sys

import numpy as np
from scipy.ndimage import gaussian_filter1d

from repair_jax.classify import descriptors as D

WORK = os.environ.get("PROBE_DIR", "results/classifier_probe")
s = float(sys.argv[1])
nf = D.VFH_BINS_F


def smooth(x):
    x = np.array(x, np.float64)
    for k in range(4):
        mode = "wrap" if k in (0,) else "nearest"
        x[:, k * nf : (k + 1) * nf] = gaussian_filter1d(
            x[:, k * nf : (k + 1) * nf], s, axis=1, mode=mode
        )
    x[:, 4 * nf : D.VFH_DIM] = gaussian_filter1d(
        x[:, 4 * nf : D.VFH_DIM], s * D.VFH_BINS_VP / nf, axis=1, mode="nearest"
    )
    return x.astype(np.float32)


for n in sys.argv[2:]:
    d = pickle.load(open(os.path.join(WORK, f"{n}.pkl"), "rb"))
    d["nodes"] = [smooth(x) for x in d["nodes"]]
    pickle.dump(d, open(os.path.join(WORK, f"{n}_s{sys.argv[1]}.pkl"), "wb"))
