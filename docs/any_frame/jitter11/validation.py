# ruff: noqa: E402, E501
"""Validation rows, and whether the kept motion is short: the shipped path's poses (the
checkpoint's own settings) on ``N`` validation objects ``shapes.generate(LABEL, SEED0 + i)``
damaged by the protocol, in the generator's frame (one model pass, ``Repairer.predict_poses``)
and at each object's ``frame.random_frame`` (``predict_poses_any_frame``), the kept motion scaled
by each ``ALPHAS`` factor (translation and rotation angle) before scoring; ``a=1.0`` is the
checkpoint as is. Moved part placed / untouched kept, in %.

    ALPHAS=1.0 PYTHONPATH=. python docs/any_frame/jitter11/validation.py LABEL CHECKPOINT N SEED0

The `tables` shipped before this folder's fine-tune: ``git archive 16b30ff
repair_jax/checkpoints/tables | tar -x -C /tmp/old``.
"""

import os
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from repair_jax import repair
from repair_jax.data import shapes
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

label, ck, n, seed0 = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
ALPHAS = tuple(map(float, os.environ.get("ALPHAS", "0.9,1.0,1.05,1.1,1.15,1.2,1.3").split(",")))
t0 = time.time()
print(f"# {label} {ck} {n} objects from seed {seed0}; {machine_description()}", flush=True)


def scaled(t, q, a):
    q = q * np.sign(q[..., :1] + 1e-12)
    ang = 2 * np.arccos(np.clip(q[..., 0], -1, 1))
    s = np.sin(ang / 2)
    axis = np.where(s[..., None] > 1e-8, q[..., 1:] / np.maximum(s[..., None], 1e-8), 0)
    na = ang * a
    qs = np.concatenate([np.cos(na / 2)[..., None], axis * np.sin(na / 2)[..., None]], -1)
    return t * a, qs


for frame in ("given", "any"):
    rep = Repairer.from_pretrained(
        ck, moved_parts="one", frame="given" if frame == "given" else "auto"
    )
    B = rep.budgets
    exs = [
        repair.make_repair_example(shapes.generate(label, seed0 + i), seed0 + i, budgets=B)
        for i in range(n)
    ]
    batch = repair.stack(exs)
    if frame == "given":
        t, q = rep.predict_poses(batch)
    else:
        frames = [F.random_frame(seed0 + i) for i in range(n)]
        moved = repair.stack([F.to_frame(e, fr, B) for e, fr in zip(exs, frames)])
        tm, qm = rep.predict_poses_any_frame(moved)
        back = [
            F.poses_from_frame(np.asarray(tm[i]), np.asarray(qm[i]), fr)
            for i, fr in enumerate(frames)
        ]
        t, q = np.stack([b[0] for b in back]), np.stack([b[1] for b in back])
    t, q = np.asarray(t, np.float64), np.asarray(q, np.float64)
    row = []
    for a in ALPHAS:
        ts, qs = scaled(t, q, a)
        m = repair.batch_metrics(batch, ts.astype(np.float32), qs.astype(np.float32))
        row.append(
            f"a={a}: {100 * np.nanmean(m['moved_success']):.1f}/{100 * np.nanmean(m['untouched_success']):.1f}"
        )
    print(label, frame, n, " | ".join(row), f"{time.time() - t0:.0f}s", flush=True)
