# ruff: noqa
"""A per-object gain on the kept motion (translation times g, rotation angle times g), chosen by
the model's own second-pass motion (what it still asks once that repair is applied), against
each gain alone and the best gain with the truth known. Generator's frame, one pass.

    PYTHONPATH=. python docs/any_frame/precision/gain_search.py chairs 128 CHECKPOINT 0.8,1.0,1.25,1.5,2.0,2.5

Output: gain_search_chairs.txt.
"""

import sys, warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, "docs/any_frame/precision")
import numpy as np, jax.numpy as jnp
from repair_jax import parts as parts_lib, repair
from repair_jax.repair.inference import Repairer
from repair_jax.repair.evaluate import keep_one_motion
from repair_jax.repair.scores import second_pass_motion
from _gt import gt_batch
from repair_jax.machine import machine_description

print(machine_description(), "|", " ".join(sys.argv[1:]), flush=True)
split, n, ck = sys.argv[1], int(sys.argv[2]), sys.argv[3]
G = [float(x) for x in sys.argv[4].split(",")]
config, batch = gt_batch(split, n)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
pred = lambda b: raw._predict(b, raw._apply)


def qpow(q, g):
    w = np.clip(q[..., :1], -1, 1)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2 * np.arctan2(s, w)
    axis = v / np.maximum(s, 1e-12)
    return np.concatenate([np.cos(g * ang / 2), axis * np.sin(g * ang / 2)], -1)


succ, score, kept = [], [], []
for chunk, r in parts_lib.chunks(batch, 16):
    t, q = pred(chunk)
    kt, kq = (
        np.asarray(a)
        for a in keep_one_motion(
            chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers, t, q
        )
    )
    S, M, U = [], [], []
    for g in G:
        tg, qg = kt * g, qpow(kq, g)
        S.append(second_pass_motion(pred, chunk, tg, qg, raw.budgets)[:r])
        m = repair.batch_metrics(chunk, tg, qg)
        M.append(m["moved_success"][:r])
        U.append(m["untouched_success"][:r])
    succ.append(np.stack(M, 1))
    score.append(np.stack(S, 1))
    kept.append(np.stack(U, 1))
succ, score, kept = (np.concatenate(x) for x in (succ, score, kept))
for j, g in enumerate(G):
    print(f"gain {g}: placed {succ[:, j].mean():.4f}")
pick = np.argmin(score, 1)
print(
    f"search (min second-pass motion): placed {succ[np.arange(len(pick)), pick].mean():.4f}; gains picked {np.bincount(pick, minlength=len(G))}"
)
print(f"oracle any gain: {succ.max(1).mean():.4f}")
i1 = G.index(1.0)
for tau in [0.5, 0.7, 0.85]:
    better = score[np.arange(len(pick)), pick] < tau * score[:, i1]
    p2 = np.where(better, pick, i1)
    print(
        f"search only when score < {tau} x gain 1's: placed {succ[np.arange(len(p2)), p2].mean():.4f} ({better.sum()} changed)"
    )
