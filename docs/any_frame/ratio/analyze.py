# ruff: noqa: E501
"""Choice rules over the hypotheses dump.py recorded: the shipped score (residual + second
pass) against scores that also ask the kept repair to be decisive (a confused model that moves
nothing in an unfamiliar frame also leaves little residual and second-pass motion).

    python docs/any_frame/ratio/analyze.py OUT.npz [OUT2.npz ...]
"""

import sys

import numpy as np

for path in sys.argv[1:]:
    d = np.load(path)
    succ, res, sec, first = d["succ"], d["res"], d["sec"], d["first"]
    n = succ.shape[0]
    rows = {
        "oracle (best hypothesis, truth known)": succ.max(1),
        "residual + second (shipped)": None,
        "(residual + second) / first": (res + sec) / (first + 1e-6),
        "second / first": sec / (first + 1e-6),
    }
    for lam in (0.05, 0.1, 0.2, 0.5):
        rows[f"residual + second - {lam} first"] = res + sec - lam * first
    for eps in (0.005, 0.01, 0.02, 0.05):
        rows[f"(residual + second) / (first + {eps})"] = (res + sec) / (first + eps)
    base = succ[np.arange(n), (res + sec).argmin(1)]
    print(
        f"{path}: {n} objects, {succ.shape[1]} hypotheses; first-pass motion of the shipped pick median {np.median(first[np.arange(n), (res + sec).argmin(1)]):.3f}"
    )
    for name, score in rows.items():
        if score is None:
            got = base
        elif score.ndim == 1:
            got = score
        else:
            got = succ[np.arange(n), score.argmin(1)]
        print(
            f"  {name:42s} {100 * got.mean():5.1f}%  (won {int(np.sum(got > base))}, lost {int(np.sum(got < base))})"
        )
