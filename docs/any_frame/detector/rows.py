# ruff: noqa: E402, E501
"""The detector's choice of the damaged segment against the one-motion prior's, on held-out sets.

    PYTHONPATH=. python docs/any_frame/detector/rows.py SPLIT POSE_CKPT DETECTOR_DIR SETS N FRAMES

SETS: e.g. gt,ood_gt; FRAMES: given and/or any (comma separated). Rules: ``motion`` (shipped:
the segment the pose model moves most), ``detector`` (the detector's argmax), ``product``
(argmax of detector probability x motion). Any frame: the shipped settings (16 hypotheses, the
checkpoint's score, snap, refine), with the rule inside every use of the one-motion prior.
"""

import importlib
import pickle
import sys
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from detector import DamageDetector, config_for

from experiments.repair import run
from repair_jax import geometry, repair
from repair_jax.machine import machine_description as machine_line
from repair_jax.repair import frame as F
from repair_jax.repair import refine as RF
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refined_predictor

E = importlib.import_module("repair_jax.repair.evaluate")

split, ck, det_dir, sets, n, frames = sys.argv[1:7]
n = int(n)
det = DamageDetector()
with open(Path(det_dir) / "detector_params.pkl", "rb") as f:
    det_params = pickle.load(f)
RULE = {"rule": "motion"}
_orig = E.one_motion_segments


def full_adjacency(part_mask):
    a = part_mask[..., :, None] & part_mask[..., None, :]
    return a & ~jnp.eye(part_mask.shape[-1], dtype=bool)


def chosen_segments(
    points, point_mask, part_mask, centers, translation, quaternion, *, tolerance=0.1
):
    if RULE["rule"] == "motion":
        return _orig(
            points, point_mask, part_mask, centers, translation, quaternion, tolerance=tolerance
        )
    pm = point_mask & part_mask[..., None]
    w = pm.astype(points.dtype)
    count = jnp.maximum(jnp.sum(w, -1), 1.0)
    own = geometry.apply_pose_about(points, centers, translation, quaternion)
    disp = jnp.sum(jnp.linalg.norm(own - points, axis=-1) * w, -1) / count
    logits = det.apply(
        det_params, points, point_mask, part_mask, centers, full_adjacency(part_mask)
    )
    prob = jax.nn.softmax(logits, -1)
    score = prob if RULE["rule"] == "detector" else prob * disp
    score = jnp.where(part_mask, score, -1.0)
    top = jnp.argmax(score, -1)
    pick = lambda a: jnp.take_along_axis(a, top[..., None, None], axis=-2)  # noqa: E731
    t_top, q_top, c_top = pick(translation), pick(quaternion), pick(centers)
    theirs = geometry.apply_pose_about(
        points,
        jnp.broadcast_to(c_top, centers.shape),
        jnp.broadcast_to(t_top, translation.shape),
        jnp.broadcast_to(q_top, quaternion.shape),
    )
    mismatch = jnp.sum(jnp.linalg.norm(theirs - own, axis=-1) * w, -1) / count
    d_top = jnp.take_along_axis(disp, top[..., None], axis=-1)
    return part_mask & (
        (jnp.arange(disp.shape[-1]) == top[..., None]) | (mismatch <= tolerance * d_top)
    )


E.one_motion_segments = chosen_segments
F.one_motion_segments = chosen_segments
RF.one_motion_segments = chosen_segments
REFINE = int(__import__("os").environ.get("REFINE", "0"))
RULES = tuple(__import__("os").environ.get("RULES", "motion,detector,product").split(","))

config = config_for(split)
tests = run.test_sets(config, "cache", progress=False)
print(f"# {split}, pose {ck}, detector {det_dir}; {machine_line()}")
for name in sets.split(","):
    batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
    for fr in frames.split(","):
        for rule in RULES:
            RULE["rule"] = rule
            jax.clear_caches()
            t0 = time.time()
            if fr == "given":
                rep = Repairer.from_pretrained(ck, moved_parts="all", frame="given")
                predict = refined_predictor(
                    lambda b, rep=rep: rep._predict(b, rep._apply_holding_all),
                    rep.budgets,
                    passes=REFINE,
                    moved_parts="one",
                )
                t, q = predict(batch)
                m = repair.batch_metrics(batch, np.asarray(t), np.asarray(q))
                ms, us = np.nanmean(m["moved_success"]), np.nanmean(m["untouched_success"])
            else:
                rep = Repairer.from_pretrained(ck, moved_parts="all", frame="given")
                inf = rep.config.get("inference", {})
                predict = lambda b, rep=rep: rep._predict(b, rep._apply_holding_all)  # noqa: E731
                out = F.evaluate_any_frame(
                    predict,
                    batch,
                    rep.budgets,
                    16,
                    modes=("one",),
                    refine=inf.get("refine", 0),
                    snap=inf.get("snap", False),
                    score=inf.get("score", "motion"),
                )["one"]
                ms, us = out["moved_success"], out["untouched_success"]
            print(
                f"{name:7s} {fr:6s} {rule:9s} placed {100 * ms:5.1f}%  kept {100 * us:5.1f}%  ({time.time() - t0:.0f}s)",
                flush=True,
            )
