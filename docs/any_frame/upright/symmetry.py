# ruff: noqa
"""For two-segment objects, the chosen one-motion repair or its inverse (the other segment moved
back instead: the same shape up to a rigid motion), by how rotationally symmetric about the
vertical the largest segment (a mug's body) stands after each: mean squared nearest-neighbour
distance between it and itself turned by 90, 180 and 270 degrees about the vertical through its
centroid, over its squared horizontal radius. The inverse is kept where its score is under
RATIO times the chosen one's. Mugs are evaluated on a validation set (the anyframe preset's test
protocol with the config seed shifted by SEEDSHIFT: other objects, other damages).

    PYTHONPATH=. python docs/any_frame/upright/symmetry.py SPLIT CHECKPOINT SETS N SEEDSHIFT
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
import jax.numpy as jnp
from experiments.repair import presets, run
from repair_jax import geometry, repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import keep_refined

sys.path.insert(0, "docs/any_frame/upright")
from _inverse import inverse_alternative

split, ck, sets, n, shift = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    int(sys.argv[4]),
    int(sys.argv[5]),
)


def asym(p):
    """Mean squared NN distance between p and p turned about the vertical through its mean, over
    90/180/270 degrees, divided by p's squared horizontal radius."""
    c = p.mean(0)
    x = p - c
    r2 = np.mean(np.sum(x[:, :2] ** 2, -1))
    out = 0.0
    for a in (np.pi / 2, np.pi, 1.5 * np.pi):
        ca, sa = np.cos(a), np.sin(a)
        y = x @ np.array([[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]])
        d = np.sum((x[:, None] - y[None]) ** 2, -1)
        out += 0.5 * (d.min(0).mean() + d.min(1).mean())
    return out / 3 / r2


def choose(batch, t, q, ratio):
    t, q = np.array(t), np.array(q)
    flips, rows = 0, []
    for i in range(t.shape[0]):
        pts, pm, km, c = (
            np.asarray(f[i])
            for f in (batch.points, batch.point_mask, batch.part_mask, batch.centers)
        )
        if km.sum() != 2:
            rows.append(None)
            continue
        alt = inverse_alternative(pts, pm, km, c, t[i], q[i])
        if alt is None:
            rows.append(None)
            continue
        ext = [np.ptp(pts[k][pm[k]], 0).max() if km[k] else -1 for k in range(len(km))]
        body = int(np.argmax(ext))

        def score(tt, qq):
            m = np.asarray(
                geometry.apply_pose_about(
                    jnp.asarray(pts), jnp.asarray(c), jnp.asarray(tt), jnp.asarray(qq)
                )
            )
            return asym(m[body][pm[body]].astype(np.float64))

        a, b = score(t[i], q[i]), score(*alt)
        rows.append((a, b))
        if b < ratio * a:
            t[i], q[i] = alt
            flips += 1
    return t, q, flips, rows


config = dataclasses.replace(
    presets.anyframe(),
    split=split,
    workers=1,
    coacd_test_objects=0,
    crease_test_objects=0,
    seed=presets.anyframe().seed + shift,
)
t0 = time.time()
print(machine_description(), ck, "seed shift", shift, flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
ref, snap = int(raw.refine), bool(raw.snap)
for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    nb = batch.points.shape[0]
    seed = run.test_seed(config, name.startswith("ood"))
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
    rows = {}
    for fname, b in (("given", batch), ("any", framed)):
        ts, qs = [], []
        for s in range(0, nb, 16):
            chunk = repair.RepairBatch(*(np.asarray(f)[s : s + 16] for f in b))
            if fname == "given":
                tt, qq = predict(chunk)
            else:
                p = F.predict_any_frame(
                    predict, chunk, raw.budgets, hypotheses=16, refine=ref, snap=snap
                )
                tt, qq = p.translations, p.quaternions
            tt, qq = keep_one_motion(
                *(
                    jnp.asarray(x)
                    for x in (
                        chunk.points,
                        chunk.point_mask,
                        chunk.part_mask,
                        chunk.centers,
                        tt,
                        qq,
                    )
                )
            )
            ts.append(np.asarray(tt))
            qs.append(np.asarray(qq))
        rows[fname] = (b, np.concatenate(ts), np.concatenate(qs))
    for fname, (b, t, q) in rows.items():
        base = None
        for ratio in (None, 0.3, 0.5, 0.7):
            tt, qq, flips, sc = (t, q, 0, None) if ratio is None else choose(b, t, q, ratio)
            if fname == "any":
                back = [F.poses_from_frame(tt[i], qq[i], fr) for i, fr in enumerate(frames)]
                tt = np.stack([x[0] for x in back])
                qq = np.stack([x[1] for x in back])
            m = batch_metrics(batch, tt, qq)
            ms = np.asarray(m["moved_success"])
            if ratio is None:
                base = ms
            print(
                f"{split} {name} n={nb} {fname} ratio {ratio}: moved {np.nanmean(ms):.4f} untouched {np.nanmean(m['untouched_success']):.4f} rigid {np.nanmean(m['shape_success_rigid']):.4f} flips {flips} won {int(np.sum(ms > base))} lost {int(np.sum(ms < base))} ({time.time() - t0:.0f} s)",
                flush=True,
            )
            if ratio == 0.5:
                lr = [np.log(r[1] / r[0]) for r in sc if r is not None]
                print(
                    "   log(alt/chosen) quantiles",
                    np.round(np.quantile(lr, [0, 0.1, 0.25, 0.5, 0.75, 0.9, 1]), 2).tolist(),
                )
