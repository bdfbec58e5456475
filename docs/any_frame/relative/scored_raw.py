# ruff: noqa
"""Where the relative poses enter: everywhere (``one_motion="relative"``: the yaw hypotheses are
also scored on them) or only the chosen repair (the hypotheses scored on the model's own poses,
the chosen ones then taken relative to the rest). Held-out ``gt`` mugs in the evaluation's
random frames, the checkpoint's other settings (no refinement).

    PYTHONPATH=. python docs/any_frame/relative/scored_raw.py SPLIT CHECKPOINT SET N [FACING_PRIOR]
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import relative_to_rest
from repair_jax.repair.inference import Repairer

split, ck, name, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
prior = sys.argv[5] if len(sys.argv) > 5 else None
print(machine_description(), split, ck, name, n, "facing prior", prior, flush=True)
t0 = time.time()
config = dataclasses.replace(presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0)
tests = run.test_sets(config, "cache", progress=False)
batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
seed0 = run.test_seed(config, name.startswith("ood"))
frames = [F.random_frame(seed0 + i) for i in range(batch.points.shape[0])]
budgets = Repairer.from_pretrained(ck).budgets
framed = repair.stack([F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, budgets) for i, fr in enumerate(frames)])


def back(t, q):
    out = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
    return np.stack([b[0] for b in out]), np.stack([b[1] for b in out])


def cell(t, q):
    m = repair.batch_metrics(batch, t, q)
    return f"{100 * np.nanmean(m['moved_success']):.1f}% / {100 * np.nanmean(m['untouched_success']):.1f}% (rigid {100 * np.nanmean(m['shape_success_rigid']):.1f}%)"


f = lambda x: jnp.asarray(x)  # noqa: E731
fields = lambda b: [f(b.points), f(b.point_mask), f(b.part_mask), f(b.centers)]  # noqa: E731
for label, rel in (("own poses", "own"), ("relative everywhere", "relative")):
    rep = Repairer.from_pretrained(ck, moved_parts="one", one_motion=rel, facing_prior=prior)
    print(f"{label}: {cell(*back(*rep.predict_poses_any_frame(framed)))} ({time.time() - t0:.0f} s)", flush=True)
rep = Repairer.from_pretrained(ck, moved_parts="all", one_motion="own", facing_prior=prior)
t, q = rep.predict_poses_any_frame(framed)
rt, rq = relative_to_rest(*fields(framed), f(t), f(q))
kt, kq = repair.keep_one_motion(*fields(framed), rt, rq)
print(f"scored on own poses, the choice relative: {cell(*back(np.asarray(kt), np.asarray(kq)))} ({time.time() - t0:.0f} s)", flush=True)
