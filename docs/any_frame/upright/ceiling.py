# ruff: noqa
"""What a two-part object allows: the damage ``M`` of one part and the inverse motion of the
other give the same cloud (the second reading's undamaged object is the first moved by ``M`` as
a whole), so in a frame of unknown position, scale and yaw the two readings differ only when
``M`` tilts the up axis; for a pure translation they are exactly alike (the other part moved by
the same length the other way), and any rule places the damaged part there half the time on
average. Counts the pure translations (rotation under 0.5 degrees) and the damages tilting z by
under 3 degrees, with the ceilings they give, and the shipped `mugs`' moved part placed on the
ambiguous (tilt under 3 degrees) and the other damages, the score up to a rigid motion beside.

    PYTHONPATH=. [CHECKPOINT=DIR] python docs/any_frame/upright/ceiling.py N [REAL_SEEDS]

N held-out `gt` mugs (the anyframe preset's test set) as given and in the evaluation's random
frames; with REAL_SEEDS, also every mug of ``../shared/real_meshes`` with known parts, damaged
by that many seeds of `experiments.real_meshes` (as loaded and moved).
"""

import dataclasses, os, sys, time, warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, "docs/any_frame/precision")
import numpy as np
from _gt import gt_batch
from experiments.real_meshes import manifest as man
from experiments.real_meshes import run as real
from experiments.real_meshes.presets import default as real_default
from experiments.repair import run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

TILT_DEG = 3.0


def damage_tilts(batch) -> tuple[np.ndarray, np.ndarray]:
    """``([B], [B])`` degrees the damaged part's rotation (Kabsch, target -> points) turns the z
    axis, and its angle."""
    pts, tg, pm, km = (
        np.asarray(f) for f in (batch.points, batch.target, batch.point_mask, batch.part_mask)
    )
    out = np.full(pts.shape[0], np.nan)
    angle = np.full(pts.shape[0], np.nan)
    for i in range(pts.shape[0]):
        moved = km[i] & np.any(np.abs(pts[i] - tg[i]).max(-1) * pm[i] > 1e-5, -1)
        if moved.sum() != 1:
            continue
        j = int(np.argmax(moved))
        a, b = tg[i, j][pm[i, j]].astype(np.float64), pts[i, j][pm[i, j]].astype(np.float64)
        u, _, vt = np.linalg.svd((a - a.mean(0)).T @ (b - b.mean(0)))
        d = np.sign(np.linalg.det(u @ vt))
        r = (u @ np.diag([1, 1, d]) @ vt).T  # b - mean = r (a - mean)
        out[i] = np.degrees(np.arccos(np.clip(r[2, 2], -1, 1)))
        angle[i] = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
    return out, angle


def report(label, tilts, m):
    tilts, angles = tilts
    moved = np.asarray(m["moved_success"], float)
    rigid = np.asarray(m["shape_success_rigid"], float)
    amb = tilts < TILT_DEG
    share = amb.mean()
    shift = angles < 0.5  # a pure translation: the two readings move a part by the same length
    print(
        f"{label}: n={len(tilts)} pure translations {int(shift.sum())} (ceiling "
        f"{100 * (1 - shift.mean() / 2):.1f}%), tilt under {TILT_DEG:g} deg {int(amb.sum())} "
        f"({100 * share:.1f}%, ceiling {100 * (1 - share / 2):.1f}%); moved placed {100 * np.nanmean(moved):.1f}% "
        f"(ambiguous {100 * np.nanmean(moved[amb]) if amb.any() else float('nan'):.1f}%, "
        f"others {100 * np.nanmean(moved[~amb]):.1f}%); up to a rigid motion {100 * np.nanmean(rigid):.1f}%",
        flush=True,
    )


def predicted(rep, batch):
    t, q = real.predict(rep, batch)
    return np.asarray(t), np.asarray(q)


t0 = time.time()
checkpoint = os.environ.get("CHECKPOINT", "mugs")
print(machine_description(), f"tilt threshold {TILT_DEG} degrees", checkpoint, flush=True)
n = int(sys.argv[1])
rep = Repairer.from_pretrained(checkpoint, moved_parts="one")
config, batch = gt_batch("mugs", n)
tilts = damage_tilts(batch)
report(
    "held-out mugs, generator's frame", tilts, repair.batch_metrics(batch, *predicted(rep, batch))
)
seed = run.test_seed(config, False)
frames = [F.random_frame(seed + i) for i in range(batch.points.shape[0])]
framed = repair.stack(
    [
        F.to_frame(repair.RepairBatch(*(f[i] for f in batch)), fr, rep.budgets)
        for i, fr in enumerate(frames)
    ]
)
t, q = predicted(rep, framed)
back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
m = repair.batch_metrics(batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back]))
report("held-out mugs, any frame", tilts, m)
print(f"({time.time() - t0:.0f} s)", flush=True)
if len(sys.argv) > 2:
    cfg = dataclasses.replace(real_default(), seeds=int(sys.argv[2]))
    for entry in man.read_manifest("../shared/real_meshes"):
        if entry.label != "mug":
            continue
        obj, _, _ = man.load_entry(entry, groups_parts=cfg.groups_parts)
        if obj.num_parts < 2:
            continue
        examples, seeds, _ = real.repair_examples(obj, rep, cfg)
        b = repair.stack(examples)
        tilts = damage_tilts(b)
        report(f"real {entry.name}, as loaded", tilts, repair.batch_metrics(b, *predicted(rep, b)))
        fr = [real.moved_frame(s, cfg) for s in seeds]
        moved = repair.stack(
            [real.to_moved_frame(ex, *f, rep.budgets) for ex, f in zip(examples, fr)]
        )
        t, q = predicted(rep, moved)
        back = [real.poses_to_loaded_frame(t[i], q[i], f[0], f[1]) for i, f in enumerate(fr)]
        m = repair.batch_metrics(b, np.stack([x[0] for x in back]), np.stack([x[1] for x in back]))
        report(f"real {entry.name}, moved", tilts, m)
    print(f"({time.time() - t0:.0f} s)", flush=True)
