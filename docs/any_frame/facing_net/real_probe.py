"""Real meshes: does the learned facing choose the hypothesis better? (counts only)

    PYTHONPATH=. python docs/any_frame/facing_net/real_probe.py CLASS CHECKPOINT DATA SEEDS FACING_PARAMS

Per object of class CLASS in DATA (a manifest folder), SEEDS damages (the real-mesh protocol, as
loaded): over the 16 raw yaw hypotheses (one pass, one motion, no snapping or refinement), the
moved part placed at the best hypothesis (truth known), at the one the residual + second-pass
score chooses, at the learned facing's, and at combinations.
"""

import pickle
import sys
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from docs.any_frame.facing_net.facing_net import (
    FacingNet,
    hypothesis_logp,
    hypothesis_votes,
)
from experiments.real_meshes import manifest as M
from experiments.real_meshes import run as R
from experiments.real_meshes.presets import RealMeshConfig
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

cls, ck, data, seeds, fparams = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    sys.argv[5],
)
K = 16
with open(fparams, "rb") as f:
    fp = pickle.load(f)
fnet = FacingNet()
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply_holding_all)
print(f"# {cls}, {ck}, {seeds} damages per object; {machine_description()}")
total = {}
for e in (e for e in M.read_manifest(data) if e.label == cls):
    obj, _, _ = M.load_entry(e)
    if obj.num_parts < 2:
        continue
    exs, _, _ = R.repair_examples(obj, raw, RealMeshConfig(seeds=seeds))
    batch, n = repair.stack(exs), len(exs)
    examples, cfr = F.canonical_batches(batch, F.yaw_hypotheses(K), raw.budgets)
    st = repair.RepairBatch(*(np.stack(f) for f in zip(*examples, strict=True)))
    th, qh = predict(st)
    fields = list(map(jnp.asarray, (st.points, st.point_mask, st.part_mask, st.centers)))
    res = np.asarray(F._residual(*fields, jnp.asarray(th), jnp.asarray(qh))).reshape(n, K)
    sec = np.asarray(F.second_pass_motion(predict, st, th, qh, raw.budgets)).reshape(n, K)
    kt, kq = map(np.asarray, repair.keep_one_motion(*fields, jnp.asarray(th), jnp.asarray(qh)))
    lp = hypothesis_logp(fnet, fp, st).reshape(n, K, -1)
    tta = hypothesis_votes(lp)
    succ = np.zeros((n, K))
    for i in range(n):
        one = repair.RepairBatch(*(f[i : i + 1] for f in batch))
        for k in range(K):
            j = i * K + k
            tb, qb = F.poses_from_frame(kt[j], kq[j].astype(np.float32), cfr[j])
            succ[i, k] = repair.batch_metrics(one, tb[None], qb[None])["moved_success"][0]
    idx, score = np.arange(n), res + sec
    picks = {
        "best": succ.max(1),
        "score": succ[idx, score.argmin(1)],
        "facing": succ[idx, tta.argmax(1)],
    }
    for m in (2, 3, 4):
        top = np.argsort(-tta, 1)[:, :m]
        picks[f"top{m}"] = succ[idx, top[idx, np.take_along_axis(score, top, 1).argmin(1)]]
    for lam in (0.1, 0.25, 0.5):
        picks[f"log-{lam}"] = succ[idx, (np.log(score + 1e-6) - lam * tta).argmin(1)]
    line = ", ".join(f"{k} {int(v.sum())}" for k, v in picks.items())
    for k, v in picks.items():
        total[k] = total.get(k, 0) + int(v.sum())
    print(f"{e.name} ({n}): {line}", flush=True)
print("all: " + ", ".join(f"{k} {v}" for k, v in total.items()))
