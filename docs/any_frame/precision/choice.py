# ruff: noqa
"""Any frame: how often the 16 yaw hypotheses hold a placing one (oracle) against how often the
shipped score (residual + second-pass motion, no snap) picks one, on the held-out gt test set,
every object at its ``frame.random_frame`` (the ``*_anyframe`` rows' frames). One motion.

    PYTHONPATH=. python docs/any_frame/precision/choice.py chairs 128 CHECKPOINT [CHECKPOINT ...]
"""

import sys, warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from experiments.repair import run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import keep_one_motion
from repair_jax.repair.inference import Repairer
from _gt import gt_batch  # this folder's shared loading

split, n, cks = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
K = 16
print(machine_description(), flush=True)
config, batch = gt_batch(split, n)
seed = run.test_seed(config, False)
for ck in cks:
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    predict = lambda b: raw._predict(b, raw._apply)
    succ, score, yaw_err = np.zeros((n, K)), np.zeros((n, K)), np.zeros((n, K))
    for i in range(n):
        one = repair.RepairBatch(*(np.asarray(f)[i] for f in batch))
        fr = F.random_frame(seed + i)
        moved = repair.stack([F.to_frame(one, fr, raw.budgets)])
        examples, frames = F.canonical_batches(moved, F.yaw_hypotheses(K), raw.budgets)
        st = repair.stack(examples)
        t, q = predict(st)
        score[i] = F._scores(predict, st, t, q, raw.budgets, 2)
        args = [jnp.asarray(x) for x in (st.points, st.point_mask, st.part_mask, st.centers)]
        kt, kq = (np.asarray(x) for x in keep_one_motion(*args, jnp.asarray(t), jnp.asarray(q)))
        for k in range(K):
            tb, qb = F.poses_from_frame(kt[k], kq[k], frames[k])
            tb, qb = F.poses_from_frame(tb, qb, fr)
            succ[i, k] = repair.batch_metrics(repair.stack([one]), tb[None], qb[None])[
                "moved_success"
            ][0]
            # facing error of hypothesis k: the turn that brings the object back to the generator's facing
            yaw_err[i, k] = np.degrees(abs((frames[k].yaw + fr.yaw + np.pi) % (2 * np.pi) - np.pi))
    pick = score.argmin(1)
    chosen = succ[np.arange(n), pick]
    near = yaw_err[np.arange(n), pick] <= 180 / K + 1e-6
    print(
        f"{ck}: oracle {succ.max(1).mean():.4f}, chosen {chosen.mean():.4f}; "
        f"chosen hypothesis within {180 / K:.2f} deg of the facing {near.mean():.4f}; "
        f"failures with a near / far facing {int((~(chosen > 0) & near).sum())} / {int((~(chosen > 0) & ~near).sum())}; "
        f"the hypothesis nearest the facing places {succ[np.arange(n), yaw_err.argmin(1)].mean():.4f}",
        flush=True,
    )
