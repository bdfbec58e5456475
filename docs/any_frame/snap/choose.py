"""Choice rules over the candidates that candidates.py recorded (see there)."""

# ruff: noqa
import sys

import numpy as np

d = np.load(sys.argv[1])
s, sc = d["succ"], d["score"]
post = d["post"] if "post" in d else sc  # no refinement: the same score
n = len(s)
I = np.arange(n)


def show(name, pick):
    print(
        f"{name:40s} moved {np.nanmean(s[I, pick, 0]):.4f} untouched {np.nanmean(s[I, pick, 1]):.4f}"
    )


show("shipped", np.zeros(n, int))
for nm, S in (("pre", sc), ("post", post)):
    show(f"{nm}: min all 6", np.argmin(S, 1))
    show(f"{nm}: min orig+4U", np.argmin(S[:, :5], 1))
    show(f"{nm}: min orig+R", np.where(S[:, 5] <= S[:, 0], 5, 0))
    show(f"{nm}: min 4U+R (no orig)", 1 + np.argmin(S[:, 1:], 1))
# pre-score top-2 then post
o = np.argsort(sc, 1)[:, :2]
pk = np.where(post[I, o[:, 0]] <= post[I, o[:, 1]], o[:, 0], o[:, 1])
show("pre top2 -> post", pk)
err = d["err"]  # facing error mod 90 degrees of each candidate's yaw
for name, col in (("shipped choice", 0), ("staying rectangle", 1), ("repaired rectangle", 5)):
    e = err[:, col]
    print(f"facing error, {name}: median {np.median(e):.1f} deg, p90 {np.percentile(e, 90):.1f}")
print(f"oracle (best of 6, truth known): moved {np.nanmean(np.nanmax(s[:, :, 0], 1)):.4f}")
