# ruff: noqa: E501
"""The hypothesis choice with the learned facing, on the dumped per-hypothesis data.

    python docs/any_frame/facing_net/analyze.py DUMP.npz FACING.npz [DUMP FACING ...]

DUMP: ``../selection2/dump.py`` (success and scores of every hypothesis, one pass, no snap);
FACING: ``facing_net.py eval`` on the same objects and frames.
"""

import sys

import numpy as np


def rows(dump, facing):
    d, f = np.load(dump), np.load(facing)
    succ, score = d["succ"], d["res"] + d["sec"]
    n, K = succ.shape
    lp = f["tta"]
    idx = np.arange(n)
    out = {
        "oracle (best of 16)": succ.max(1).mean(),
        "residual + second pass (shipped)": succ[idx, score.argmin(1)].mean(),
    }
    out["nearest the facing (truth)"] = succ[idx, f["truth"]].mean()
    out["learned facing alone"] = succ[idx, lp.argmax(1)].mean()
    for m in (2, 3, 4, 6):
        top = np.argsort(-lp, 1)[:, :m]
        pick = top[idx, np.take_along_axis(score, top, 1).argmin(1)]
        out[f"score among the facing's top {m}"] = succ[idx, pick].mean()
    for lam in (0.1, 0.25, 0.5, 1.0, 2.0):
        pick = (np.log(score + 1e-6) - lam * lp).argmin(1)
        out[f"log score - {lam} log p(facing)"] = succ[idx, pick].mean()
    return n, out


if __name__ == "__main__":
    args = sys.argv[1:]
    for a, b in zip(args[::2], args[1::2], strict=True):
        n, out = rows(a, b)
        print(f"{a} ({n} objects)")
        for k, v in out.items():
            print(f"  {k}: {v:.3f}")
