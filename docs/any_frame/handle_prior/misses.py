# ruff: noqa
"""Per held-out mug in its random frame (issue 14): restored up to a rigid motion or not, moved
part placed or not, how far the chosen yaw is off the mug's true facing, and where its
segments off the body sit in the generator's frame (``facing.handle_sides``: angle from +x in
degrees / offset over the body's radius), with ``PRIOR`` (``none`` or ``handle``) as the
facing prior. One line per mug.

    PRIOR=none PYTHONPATH=. python docs/any_frame/handle_prior/misses.py mugs gt 128
    PRIOR=handle PYTHONPATH=. python docs/any_frame/handle_prior/misses.py mugs gt 128
"""

import dataclasses, os, sys, warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.repair import presets
from experiments.repair import run as repair_run
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion
from repair_jax.repair.facing import handle_sides
from repair_jax.repair.inference import Repairer
from repair_jax.repair.prepare import RepairBatch


def main():
    ck, setname, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    prior = os.environ.get("PRIOR", "none")
    print(machine_description(), ck, setname, f"facing_prior {prior}")
    config = dataclasses.replace(
        presets.PRESETS["anyframe"], split="mugs", coacd_test_objects=0, crease_test_objects=0
    )
    ts = repair_run.test_sets(config, "cache", progress=False)[setname]
    batch = RepairBatch(*(np.asarray(f[:n]) for f in ts))
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    seed = repair_run.test_seed(config, setname == "ood_gt")
    for s in range(0, n, 16):
        chunk = RepairBatch(*(f[s : s + 16] for f in batch))
        frames = [F.random_frame(seed + s + i) for i in range(chunk.points.shape[0])]
        one = [
            F.to_frame(RepairBatch(*(f[i] for f in chunk)), fr, raw.budgets)
            for i, fr in enumerate(frames)
        ]
        framed = RepairBatch(*(np.stack(f) for f in zip(*one)))
        pred = F.predict_any_frame(
            raw.predict_poses, framed, raw.budgets, hypotheses=16, facing_prior=prior
        )
        back = [
            F.poses_from_frame(pred.translations[i], pred.quaternions[i], fr)
            for i, fr in enumerate(frames)
        ]
        t = np.stack([b[0] for b in back])
        q = np.stack([b[1] for b in back])
        tm, qm = keep_one_motion(
            chunk.points, chunk.point_mask, chunk.part_mask, chunk.centers, t, q
        )
        m = batch_metrics(chunk, np.asarray(tm), np.asarray(qm))
        angle, offset = handle_sides(chunk.points, chunk.point_mask, chunk.part_mask)
        for i, (fr, ch) in enumerate(zip(frames, pred.frames)):
            err = np.degrees((fr.yaw + ch.yaw + np.pi) % (2 * np.pi) - np.pi)
            sides = " ".join(f"{a:.0f}/{o:.2f}" for a, o in zip(angle[i], offset[i]) if o > 0)
            print(
                f"{s + i:3d} rigid {int(m['shape_success_rigid'][i])} "
                f"placed {int(m['moved_success'][i])} yaw_err {err:7.1f} "
                f"parts {int(chunk.part_mask[i].sum())} sides {sides}",
                flush=True,
            )


if __name__ == "__main__":
    main()
