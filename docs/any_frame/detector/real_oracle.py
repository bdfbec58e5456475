# ruff: noqa: E402
"""Real meshes: is a failure the choice of the hypothesis, the choice of the segment, or the pose?

    PYTHONPATH=. python docs/any_frame/detector/real_oracle.py CLASS CHECKPOINT DATA SEEDS

Per object of class CLASS in DATA (a manifest folder), SEEDS damages (the real-mesh protocol, as
loaded): the shipped choice (``Repairer``, its checkpoint's settings) and, over the 16 raw yaw
hypotheses (one pass, no snapping or refinement), the moved part placed by the one-motion prior
at the best hypothesis (truth known), and with the damaged segment's own pose kept (the segment
known too). Prints counts only.
"""

import sys
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from experiments.real_meshes import manifest as M
from experiments.real_meshes import run as R
from experiments.real_meshes.presets import RealMeshConfig
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

cls, ck, data, seeds = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
K = 16
shipped = Repairer.from_pretrained(ck, moved_parts="one")
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
print(f"# {cls}, {ck}, {seeds} damages per object; {machine_description()}")
for e in (e for e in M.read_manifest(data) if e.label == cls):
    obj, _, _ = M.load_entry(e)
    if obj.num_parts < 2:
        continue
    exs, _, _ = R.repair_examples(obj, shipped, RealMeshConfig(seeds=seeds))
    batch, n = repair.stack(exs), len(exs)
    t, q = R.predict(shipped, batch)
    chosen = np.asarray(repair.batch_metrics(batch, t, q)["moved_success"])
    examples, cfr = F.canonical_batches(batch, F.yaw_hypotheses(K), raw.budgets)
    st = repair.RepairBatch(*(np.stack(f) for f in zip(*examples, strict=True)))
    th, qh = raw._predict(st, raw._apply_holding_all)
    fields = map(jnp.asarray, (st.points, st.point_mask, st.part_mask, st.centers))
    kt, kq = map(np.asarray, repair.keep_one_motion(*fields, jnp.asarray(th), jnp.asarray(qh)))
    th, qh = np.asarray(th), np.asarray(qh)
    moved = np.abs(batch.points - batch.target).max(-1).max(-1).argmax(-1)  # the damaged part
    one_motion, own_pose = np.zeros((n, K)), np.zeros((n, K))
    for i in range(n):
        one = repair.RepairBatch(*(f[i : i + 1] for f in batch))
        for k in range(K):
            j = i * K + k
            t1, q1 = np.zeros_like(th[j]), np.tile([1.0, 0.0, 0.0, 0.0], (th.shape[1], 1))
            t1[moved[i]], q1[moved[i]] = th[j][moved[i]], qh[j][moved[i]]
            for out, (a, b) in ((one_motion, (kt[j], kq[j])), (own_pose, (t1, q1))):
                tb, qb = F.poses_from_frame(a, b.astype(np.float32), cfr[j])
                out[i, k] = repair.batch_metrics(one, tb[None], qb[None])["moved_success"][0]
    print(
        f"{e.name}: placed {int(chosen.sum())} of {n} as shipped; best hypothesis (truth known) "
        f"{int(one_motion.max(1).sum())}; best hypothesis with the damaged segment known "
        f"{int(own_pose.max(1).sum())}; damages no hypothesis places even so: "
        f"{int((own_pose.max(1) == 0).sum())}",
        flush=True,
    )
