# ruff: noqa
"""The six best-scored of the 16 yaw hypotheses of given held-out ``gt`` objects in their random
frames (first pass, before snapping), each as its yaw error against the facing (degrees) and its
score (residual plus second-pass motion; the least is chosen).

    PYTHONPATH=. python docs/any_frame/reframe/ranks.py SPLIT CHECKPOINT I,J,...
"""

import dataclasses, sys, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, ids = sys.argv[1], sys.argv[2], list(map(int, sys.argv[3].split(",")))
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
seed = run.test_seed(config, False)
chunk = repair.RepairBatch(*(np.asarray(f)[ids] for f in tests["gt"]))
frames = [F.random_frame(seed + i) for i in ids]
framed = repair.RepairBatch(
    *(
        np.stack(f)
        for f in zip(
            *[
                F.to_frame(repair.RepairBatch(*(f[j] for f in chunk)), fr, raw.budgets)
                for j, fr in enumerate(frames)
            ]
        )
    )
)
pred = F.predict_any_frame(predict, framed, raw.budgets, hypotheses=16)
yaws = F.yaw_hypotheses(16)
for j, i in enumerate(ids):
    err = np.degrees(np.angle(np.exp(1j * (yaws + frames[j].yaw))))
    order = np.argsort(pred.scores[j])
    print(i, "by score:", " ".join(f"{err[k]:+.0f}({pred.scores[j][k]:.3f})" for k in order[:6]))
