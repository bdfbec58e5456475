# ruff: noqa: E402, B905, E501, UP031
import sys

import numpy as np

d = np.load(sys.argv[1])
succ, res, sec, seg, TB, QB = d["succ"], d["res"], d["sec"], d["seg"], d["TB"], d["QB"]
n, K = succ.shape
score = res + sec


def rate(pick):
    return succ[np.arange(n), pick].mean()


print(
    "oracle",
    succ.max(1).mean(),
    "res+sec",
    rate(score.argmin(1)),
    "res",
    rate(res.argmin(1)),
    "sec",
    rate(sec.argmin(1)),
)
print("any-success hypotheses frac", succ.mean())
# vote strategies
for top in (2, 3, 4, 6, 8, 16):
    picks = []
    for i in range(n):
        order = np.argsort(score[i])[:top]
        segs, counts = np.unique(seg[i, order], return_counts=True)
        # tie-break: seg whose best score is lowest
        best = None
        for s_, c_ in zip(segs, counts):
            bs = score[i, order][seg[i, order] == s_].min()
            key = (-c_, bs)
            if best is None or key < best[0]:
                best = (key, s_)
        s_ = best[1]
        cand = [k for k in order if seg[i, k] == s_]
        picks.append(min(cand, key=lambda k: score[i, k]))
    print("vote top", top, rate(np.array(picks)))
for tau in (0.3, 0.5, 1.0, 2.0):
    picks = []
    for i in range(n):
        w = np.exp(-(score[i] - score[i].min()) / (tau * np.median(score[i]) + 1e-9))
        segs = np.unique(seg[i])
        tot = [w[seg[i] == s_].sum() for s_ in segs]
        s_ = segs[int(np.argmax(tot))]
        cand = [k for k in range(K) if seg[i, k] == s_]
        picks.append(min(cand, key=lambda k: score[i, k]))
    print("soft vote tau", tau, rate(np.array(picks)))
# pose medoid among top-m: the moved segment's pose back in the input frame
for top in (3, 4, 6, 8):
    picks = []
    for i in range(n):
        order = np.argsort(score[i])[:top]
        # displacement of each hypothesis' moved segment pose: compare translation vectors (all segs)
        P = TB[i, order].reshape(top, -1)
        D = np.linalg.norm(P[:, None] - P[None], axis=-1).sum(1)
        picks.append(order[int(np.argmin(D))])
    print("medoid top", top, rate(np.array(picks)))
# failures: rank of best successful
fail = succ[np.arange(n), score.argmin(1)] == 0
for i in np.where(fail)[0]:
    o = np.argsort(score[i])
    print(
        i,
        "succ in score order",
        succ[i, o].astype(int),
        "seg",
        seg[i, o],
        "scores",
        np.round(score[i, o][:5], 4),
    )
