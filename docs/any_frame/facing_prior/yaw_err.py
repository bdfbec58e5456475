# ruff: noqa
# per held-out chair: chosen yaw error (any frame, snapped, shipped pipeline) vs success; facing-known success
import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer
from repair_jax.repair.prepare import RepairBatch

split, ck, name, refine = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
print(machine_description(), ck, name, "refine", refine, flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
batch = tests[name]
seed = run.test_seed(config, name.startswith("ood"))
rows = []


def run_chunk(chunk, frames, hyp, snap):
    framed = [
        F.to_frame(RepairBatch(*(f[i] for f in chunk)), fr, raw.budgets)
        for i, fr in enumerate(frames)
    ]
    framed = RepairBatch(*(np.stack(f) for f in zip(*framed, strict=True)))
    pred = F.predict_any_frame(
        predict, framed, raw.budgets, hypotheses=hyp, snap=snap, refine=refine
    )
    back = [
        F.poses_from_frame(pred.translations[i], pred.quaternions[i], fr)
        for i, fr in enumerate(frames)
    ]
    t = np.stack([b[0] for b in back])
    q = np.stack([b[1] for b in back])
    if pred.kept is not None:
        t, q = F.keep_refined(t, q, pred.kept)
    else:
        t, q = keep_one_motion(chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers, t, q)
    m = batch_metrics(chunk, np.asarray(t), np.asarray(q))
    return pred, m


n = batch.points.shape[0]
for start in range(0, n, 16):
    chunk = RepairBatch(*(np.asarray(f)[start : start + 16] for f in batch))
    frames = [F.random_frame(seed + start + i) for i in range(chunk.points.shape[0])]
    pred, m = run_chunk(chunk, frames, 16, True)
    _, mf = run_chunk(chunk, [F.Frame(0.0, 1.0, np.zeros(3))] * len(frames), 1, False)
    for i, fr in enumerate(frames):
        err = np.degrees((fr.yaw + pred.frames[i].yaw + np.pi) % (2 * np.pi) - np.pi)
        rows.append((start + i, err, float(m["moved_success"][i]), float(mf["moved_success"][i])))
        print(
            f"obj {start + i:3d} yaw_err {err:7.1f} any {rows[-1][2]:.0f} facing {rows[-1][3]:.0f}",
            flush=True,
        )
r = np.array(rows)
print("any", r[:, 2].mean(), "facing", r[:, 3].mean())
for lo, hi in ((0, 12), (12, 30), (30, 60), (60, 120), (120, 181)):
    s = (np.abs(r[:, 1]) >= lo) & (np.abs(r[:, 1]) < hi)
    print(
        f"|yaw err| in [{lo},{hi}): {s.sum()} objects, any placed {r[s, 2].sum():.0f}, facing placed {r[s, 3].sum():.0f}"
    )
print(
    "any fail & facing ok:",
    int(((r[:, 2] == 0) & (r[:, 3] == 1)).sum()),
    " any ok & facing fail:",
    int(((r[:, 2] == 1) & (r[:, 3] == 0)).sum()),
)
