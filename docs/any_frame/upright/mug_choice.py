# ruff: noqa
"""Of held-out mugs, how often does the shipped `mugs` move the damaged segment, and how often
is it then placed? Generator's frame and any frame, one motion.

    PYTHONPATH=. python docs/any_frame/upright/mug_choice.py N
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
import jax.numpy as jnp
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer
from repair_jax.repair.mirror import moving_segments
from repair_jax.repair.refine import keep_refined, refined_predictor

n = int(sys.argv[1])
config = dataclasses.replace(
    presets.anyframe(), split="mugs", workers=1, coacd_test_objects=0, crease_test_objects=0
)
t0 = time.time()
print(machine_description(), flush=True)
tests = run.test_sets(config, "cache", progress=False)
batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests["gt"]))
nb = batch.points.shape[0]
raw = Repairer.from_pretrained("mugs", moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
pts, tg, pm, km = (
    np.asarray(f) for f in (batch.points, batch.target, batch.point_mask, batch.part_mask)
)
damaged = km & np.any(np.abs(pts - tg).max(-1) * pm > 1e-5, -1)  # [B, P]
body = np.zeros_like(damaged)
body[:, 0] = True  # slot 0 holds the body (the larger segment)
print(f"{nb} mugs, damaged part is slot 0 (the body) in {int(damaged[:, 0].sum())}", flush=True)

t, q = map(np.asarray, refined_predictor(predict, raw.budgets, passes=0, moved_parts="one")(batch))
rows = {"generator's frame": (t, q)}
seed = run.test_seed(config, False)
frames = [F.random_frame(seed + i) for i in range(nb)]
framed = repair.RepairBatch(
    *(
        np.stack(f)
        for f in zip(
            *[
                F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, raw.budgets)
                for i, fr in enumerate(frames)
            ],
            strict=True,
        )
    )
)
ts, qs = [], []
for s in range(0, nb, 16):
    chunk = repair.RepairBatch(*(np.asarray(f)[s : s + 16] for f in framed))
    p = F.predict_any_frame(predict, chunk, raw.budgets, hypotheses=16)
    tt, qq = keep_one_motion(
        *(
            jnp.asarray(x)
            for x in (
                chunk.points,
                chunk.point_mask,
                chunk.part_mask,
                chunk.centers,
                p.translations,
                p.quaternions,
            )
        )
    )
    ts.append(np.asarray(tt))
    qs.append(np.asarray(qq))
tt, qq = np.concatenate(ts), np.concatenate(qs)
moved_any = moving_segments(km, tt, qq)  # in the moved frame, where kept identities are exact
back = [F.poses_from_frame(tt[i], qq[i], fr) for i, fr in enumerate(frames)]
rows["any frame"] = (np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))
for name, (t, q) in rows.items():
    m = batch_metrics(batch, t, q)
    moved = moving_segments(km, t, q) if name != "any frame" else moved_any
    right = np.all(moved == damaged, -1)
    placed = m["moved_success"] > 0
    for who, sel in (("body damaged", damaged[:, 0]), ("handle damaged", ~damaged[:, 0])):
        print(
            f"{name}, {who} ({int(sel.sum())}): the damaged segment alone moved {int((right & sel).sum())}, placed {int((placed & sel).sum())} (placed with the right choice {int((placed & right & sel).sum())})",
            flush=True,
        )
    print(f"{name}: placed {placed.mean():.4f} ({time.time() - t0:.0f} s)", flush=True)
