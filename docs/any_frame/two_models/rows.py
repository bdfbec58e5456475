# ruff: noqa: E402, E501
"""Choose the frame with one model, predict the pose with another (issue 14, a probe).

    PYTHONPATH=. python docs/any_frame/two_models/rows.py SPLIT CHOICE_CKPT POSE_CKPT SETS N

Any-frame rows (every object at its ``frame.random_frame``, 16 yaw hypotheses): the chosen frame
of ``predict_any_frame`` with CHOICE_CKPT's model and its checkpoint's inference settings
(snapping, score), then in that frame one pass of POSE_CKPT's model, the one-motion prior, the
poses mapped back. Moved part placed / untouched kept, one motion; the choice model's own poses
beside it.
"""

import dataclasses
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import _nanmean, batch_metrics
from repair_jax.repair.inference import Repairer

split, choice_ck, pose_ck, sets, n = sys.argv[1:6]
n = int(n)
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
t0 = time.time()
print(machine_description(), choice_ck, pose_ck, flush=True)
tests = run.test_sets(config, "cache", progress=False)
choice = Repairer.from_pretrained(choice_ck, moved_parts="all", batch_size=16, frame="given")
pose = Repairer.from_pretrained(pose_ck, moved_parts="all", batch_size=16, frame="given")

snap, score = bool(choice.snap), choice.score
predict_c = lambda b: choice._predict(b, choice._apply)  # noqa: E731
predict_p = lambda b: pose._predict(b, pose._apply)  # noqa: E731
B = choice.budgets
for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    count = batch.points.shape[0]
    seed = run.test_seed(config, name.startswith("ood"))
    rows = {"choice model's poses": [], "pose model at the chosen frame": []}
    for s in range(0, count, 16):
        chunk = repair.RepairBatch(*(f[s : s + 16] for f in batch))
        frames = [F.random_frame(seed + s + i) for i in range(chunk.points.shape[0])]
        framed = repair.stack(
            [
                F.to_frame(repair.RepairBatch(*(f[i] for f in chunk)), fr, B)
                for i, fr in enumerate(frames)
            ]
        )
        pred = F.predict_any_frame(predict_c, framed, B, hypotheses=16, snap=snap, score=score)
        canon = repair.stack(
            [
                F.to_frame(repair.RepairBatch(*(f[i] for f in framed)), fr, B)
                for i, fr in enumerate(pred.frames)
            ]
        )
        t2, q2 = predict_p(canon)
        for label, (t, q, frs) in (
            ("choice model's poses", (pred.translations, pred.quaternions, None)),
            ("pose model at the chosen frame", (np.asarray(t2), np.asarray(q2), pred.frames)),
        ):
            back = []
            for i, fr in enumerate(frames):
                ti, qi = t[i], q[i]
                if frs is not None:
                    ti, qi = F.poses_from_frame(ti, qi, frs[i])
                back.append(F.poses_from_frame(ti, qi, fr))
            tb, qb = np.stack([b[0] for b in back]), np.stack([b[1] for b in back])
            tm, qm = repair.keep_one_motion(
                *(
                    jnp.asarray(x)
                    for x in (chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers)
                ),
                jnp.asarray(tb),
                jnp.asarray(qb),
            )
            rows[label].append(batch_metrics(chunk, np.asarray(tm), np.asarray(qm)))
    for label, got in rows.items():
        m = {k: _nanmean(np.concatenate([r[k] for r in got])) for k in got[0]}
        print(
            f"{split} {name} n={count} any frame, snap {snap}, score {score}, {label}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
            flush=True,
        )
