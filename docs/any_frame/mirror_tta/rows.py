# ruff: noqa: E402, E501
"""Mirrored input as test-time augmentation (issue 14, a probe).

    PYTHONPATH=. python docs/any_frame/mirror_tta/rows.py SPLIT CHECKPOINT SETS N AXIS FRAMES

Every model call is made twice, on the padded objects as given and reflected through the plane
``x[AXIS] = 0`` of the frame the model sees (the generators' chairs and tables are mirror
symmetric about x = 0, mugs about y = 0; the bounding-box frame is centred there), the second
pose reflected back (``t[AXIS] -> -t[AXIS]``, the quaternion's two other vector components
negated) and the two averaged (translations; quaternions sign-aligned, summed, normalised).
Rows as ``../fine_damage/rows.py``: the generator's frame as is (FRAMES ``given``) and every
object at its ``frame.random_frame`` with the checkpoint's inference settings (``any``), moved
part placed / untouched kept, one motion, with and without the augmentation.
"""

import dataclasses
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets, run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import refined_predictor


def reflected(batch, axis):
    """The padded objects reflected through ``x[axis] = 0`` (padding stays 0, graph unchanged)."""
    flip = np.ones(3, np.float32)
    flip[axis] = -1.0
    fields = {
        "points": np.asarray(batch.points) * flip,
        "centers": np.asarray(batch.centers) * flip,
    }
    if hasattr(batch, "target"):
        fields["target"] = np.asarray(batch.target) * flip
    return batch._replace(**fields)


def unreflect(t, q, axis):
    """Poses predicted on the reflected objects, as poses of the objects themselves."""
    t = np.array(t, np.float32)
    q = np.array(q, np.float32)
    t[..., axis] *= -1.0
    others = [1 + a for a in range(3) if a != axis]
    q[..., others] *= -1.0
    return t, q


def mirror_tta(predict, axis):
    def run_(stacked):
        t1, q1 = (np.asarray(x, np.float32) for x in predict(stacked))
        t2, q2 = unreflect(*predict(reflected(stacked, axis)), axis)
        sign = np.where(np.sum(q1 * q2, -1, keepdims=True) < 0, -1.0, 1.0).astype(np.float32)
        q = q1 + sign * q2
        q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
        return (t1 + t2) / 2, q

    return run_


if __name__ == "__main__":
    split, ck, sets, n, axis, frames = (
        sys.argv[1],
        sys.argv[2],
        sys.argv[3],
        int(sys.argv[4]),
        int(sys.argv[5]),
        sys.argv[6].split(","),
    )
    config = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    t0 = time.time()
    print(machine_description(), ck, f"mirror axis {axis}", flush=True)
    tests = run.test_sets(config, "cache", progress=False)
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    plain = lambda b: raw._predict(b, raw._apply)  # noqa: E731
    refine = raw.refine or 0
    for name in sets.split(","):
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        count = batch.points.shape[0]
        for label, predict in (("plain", plain), ("mirror TTA", mirror_tta(plain, axis))):
            if "given" in frames:
                fn = refined_predictor(predict, raw.budgets, passes=refine, moved_parts="one")
                m = repair.evaluate(fn, batch, 16)
                print(
                    f"{split} {name} n={count} given refine {refine}, {label}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                    flush=True,
                )
            if "any" in frames:
                m = F.evaluate_any_frame(
                    predict,
                    batch,
                    raw.budgets,
                    16,
                    hypotheses=16,
                    seed=run.test_seed(config, name.startswith("ood")),
                    modes=("one",),
                    refine=refine,
                    snap=bool(raw.snap),
                    score=raw.score,
                )["one"]
                print(
                    f"{split} {name} n={count} any refine {refine} snap {raw.snap} score {raw.score}, {label}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
                    flush=True,
                )
