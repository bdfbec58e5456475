# ruff: noqa
"""Prototype: pick between the chosen one-motion repair and its inverse (the other segment
moved back instead) by how upright the repaired object stands.

    PYTHONPATH=. python docs/any_frame/upright/probe.py SPLIT CHECKPOINT SETS N [MARGIN_DEG]
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
import numpy as np
import jax.numpy as jnp
from scipy.spatial import ConvexHull
from experiments.repair import presets, run
from repair_jax import geometry, repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import keep_refined, refined_predictor

sys.path.insert(0, "docs/any_frame/upright")
from _inverse import inverse_alternative

split, ck, sets, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
margin = float(sys.argv[5]) if len(sys.argv) > 5 else 5.0


def bottom_tilt(pts):
    """Degrees between -z and the hull face straight below the centroid."""
    try:
        hull = ConvexHull(pts)
    except Exception:
        return np.nan
    c = pts.mean(0)
    eq = hull.equations
    tri = pts[hull.simplices][..., :2]  # [F, 3, 2]
    a, b, cc = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, cc - a, c[:2] - a
    d00 = np.sum(v0 * v0, -1)
    d01 = np.sum(v0 * v1, -1)
    d11 = np.sum(v1 * v1, -1)
    d20 = np.sum(v2 * v0, -1)
    d21 = np.sum(v2 * v1, -1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 1e-18
    v = np.where(ok, (d11 * d20 - d01 * d21) / np.where(ok, den, 1), -1)
    w = np.where(ok, (d00 * d21 - d01 * d20) / np.where(ok, den, 1), -1)
    inside = ok & (v >= -1e-9) & (w >= -1e-9) & (v + w <= 1 + 1e-9) & (eq[:, 2] < 0)
    if not inside.any():
        return np.nan
    nz = eq[inside, 2]
    return float(np.degrees(np.arccos(np.clip(-nz.min(), -1, 1))))  # the most downward one


def upright(batch, t, q, only_two):
    t, q = np.array(t), np.array(q)
    flips = 0
    for i in range(t.shape[0]):
        pts, pm, km, c = (
            np.asarray(f[i])
            for f in (batch.points, batch.point_mask, batch.part_mask, batch.centers)
        )
        if only_two and km.sum() != 2:
            continue
        alt = inverse_alternative(pts, pm, km, c, t[i], q[i])
        if alt is None:
            continue
        real = pm & km[:, None]

        def repaired(tt, qq):
            m = np.asarray(
                geometry.apply_pose_about(
                    jnp.asarray(pts), jnp.asarray(c), jnp.asarray(tt), jnp.asarray(qq)
                )
            )
            return m[real].astype(np.float64)

        a, b = bottom_tilt(repaired(t[i], q[i])), bottom_tilt(repaired(*alt))
        if np.isfinite(a) and np.isfinite(b) and b < a - margin:
            t[i], q[i] = alt
            flips += 1
    return t, q, flips


config = dataclasses.replace(
    presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
)
t0 = time.time()
print(machine_description(), ck, f"margin {margin} deg", flush=True)
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
ref = int(raw.refine)
snap = bool(raw.snap)
for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    nb = batch.points.shape[0]
    # generator's frame
    t, q = refined_predictor(predict, raw.budgets, passes=ref, moved_parts="one")(batch)
    rows = {"given": (batch, np.asarray(t), np.asarray(q))}
    # any frame (the evaluation's random frames), poses mapped back to the generator's frame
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
    ts, qs = [], []
    for s in range(0, nb, 16):
        chunk = repair.RepairBatch(*(np.asarray(f)[s : s + 16] for f in framed))
        p = F.predict_any_frame(predict, chunk, raw.budgets, hypotheses=16, refine=ref, snap=snap)
        tt, qq = p.translations, p.quaternions
        if p.kept is not None:
            tt, qq = keep_refined(tt, qq, p.kept)
        else:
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
    rows["any"] = (framed, np.concatenate(ts), np.concatenate(qs))
    for fname, (b, t, q) in rows.items():
        for label, rule in (("chosen", None), ("upright-two", True), ("upright-largest", False)):
            tt, qq, flips = (t, q, 0) if rule is None else upright(b, t, q, rule)
            if fname == "any":
                back = [F.poses_from_frame(tt[i], qq[i], fr) for i, fr in enumerate(frames)]
                tt = np.stack([x[0] for x in back])
                qq = np.stack([x[1] for x in back])
            m = batch_metrics(batch, tt, qq)
            print(
                f"{split} {name} n={nb} {fname} {label}: moved {np.nanmean(m['moved_success']):.4f} untouched {np.nanmean(m['untouched_success']):.4f} flips {flips} ({time.time() - t0:.0f} s)",
                flush=True,
            )
