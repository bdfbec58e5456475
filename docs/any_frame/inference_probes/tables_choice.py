# ruff: noqa: E402
"""Why the tables fail on CoACD segments, and a choice by each candidate's own contraction
(issue 14, the CoACD gap: a probe, not used).

    PYTHONPATH=. python docs/any_frame/inference_probes/tables_choice.py SPLIT SETS M ALPHA

Each of ``SETS`` (the ``anyframe`` preset's held-out test sets), the generator's frame, the
shipped checkpoint ``SPLIT``'s raw poses, one pass.

1. A ceiling: every segment given its true (Kabsch) pose.
2. What the one-motion prior keeps (``keep_one_motion``), against the damaged segments (over
   half of their points moved by the damage): the same set, part of it (the damaged part cut
   into several segments), or a wrong segment.
3. A choice among the ``M`` segments the model moves most (those moved at least ``ALPHA`` times
   the most): apply one candidate's pose alone, predict again, and keep the candidate whose own
   second motion is the smallest share of its first (a damaged segment placed near its place
   should be asked for little more; a model that "repairs" an intact segment was expected to
   keep pushing it); also the candidate whose repair asks the least motion of every segment, and
   an oracle of the ``M``.
"""

import collections
import dataclasses
import sys
import warnings

warnings.filterwarnings("ignore")
import jax
import jax.numpy as jnp
import numpy as np

from experiments.repair import presets, run
from repair_jax import geometry
from repair_jax.machine import machine_description
from repair_jax.repair.evaluate import batch_metrics, keep_one_motion, one_motion_segments
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import repaired_batch

IDENTITY = np.float32([1, 0, 0, 0])


def motion(b, t, q):
    """``[B, P]`` mean point displacement of each segment under the poses."""
    pm = np.asarray(b.point_mask) & np.asarray(b.part_mask)[..., None]
    moved = np.asarray(geometry.apply_pose_about(b.points, b.centers, t, q))
    d = np.linalg.norm(moved - np.asarray(b.points), axis=-1)
    return (d * pm).sum(-1) / np.maximum(pm.sum(-1), 1)


def kinds(b, kept, placed) -> None:
    pm = np.asarray(b.point_mask) & np.asarray(b.part_mask)[..., None]
    d = np.linalg.norm(np.asarray(b.points) - np.asarray(b.target), axis=-1)
    share = ((d > 1e-4) & pm).sum(-1) / np.maximum(pm.sum(-1), 1)
    count, hit = collections.Counter(), collections.Counter()
    for i in range(len(share)):
        damaged, chosen = set(np.flatnonzero(share[i] > 0.5)), set(np.flatnonzero(kept[i]))
        if chosen == damaged:
            kind = "the damaged segments"
        elif chosen and chosen < damaged:
            kind = "part of the damaged segments"
        elif not chosen & damaged:
            kind = "a wrong segment"
        else:
            kind = "the damaged and others"
        count[kind] += 1
        hit[kind] += placed[i]
    for kind, c in count.most_common():
        print(f"  kept motion moves {kind}: {c} objects, {hit[kind] / c:.2f} of them placed")


if __name__ == "__main__":
    split, names, m, alpha = (
        sys.argv[1],
        sys.argv[2].split(","),
        int(sys.argv[3]),
        float(sys.argv[4]),
    )
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    config = dataclasses.replace(presets.anyframe(), split=split, workers=1)
    tests = run.test_sets(config, "cache", progress=False)
    rep = Repairer.from_pretrained(split, moved_parts="all", batch_size=16, frame="given")
    for name in names:
        b = tests[name]
        n, p = b.part_mask.shape
        mask = np.asarray(b.point_mask) & np.asarray(b.part_mask)[..., None]
        tk, qk = jax.vmap(geometry.kabsch)(np.asarray(b.points), np.asarray(b.target), mask)
        ceiling = batch_metrics(b, np.asarray(tk), np.asarray(qk))["moved_success"]
        t, q = map(np.asarray, rep.predict_poses(b))
        fields = [jnp.asarray(x) for x in (b.points, b.point_mask, b.part_mask, b.centers, t, q)]
        t1, q1 = map(np.asarray, keep_one_motion(*fields))
        kept = np.asarray(one_motion_segments(*fields))
        shipped = batch_metrics(b, t1, q1)
        first = np.where(b.part_mask, motion(b, t, q), -1.0)
        order = np.argsort(-first, axis=1)[:, :m]
        rows = np.arange(n)
        ratio, total, placed = (np.full((n, m), np.inf) for _ in range(3))
        for r in range(m):
            seg = order[:, r]
            alone = np.zeros((n, p), bool)
            alone[rows, seg] = True
            tc = np.where(alone[..., None], t, 0.0).astype(np.float32)
            qc = np.where(alone[..., None], q, IDENTITY).astype(np.float32)
            placed[:, r] = batch_metrics(b, tc, qc)["moved_success"]
            again = repaired_batch(b, tc, qc, rep.budgets)
            second = motion(again, *map(np.asarray, rep.predict_poses(again)))
            ok = first[rows, seg] >= alpha * first[:, 0]
            own = second[rows, seg] / np.maximum(first[rows, seg], 1e-9)
            ratio[:, r] = np.where(ok, own, np.inf)
            total[:, r] = np.where(ok, np.where(b.part_mask, second, 0).sum(-1), np.inf)
        by_ratio = placed[rows, np.argmin(ratio, 1)]
        by_total = placed[rows, np.argmin(total, 1)]
        print(
            f"{split} {name} n={n}: true poses (ceiling) {np.nanmean(ceiling):.4f}; shipped one "
            f"motion {np.nanmean(shipped['moved_success']):.4f} (kept "
            f"{np.nanmean(shipped['untouched_success']):.4f}); of the {m} moved most (>= {alpha} x "
            f"the most): own contraction {np.nanmean(by_ratio):.4f} (another candidate for "
            f"{np.mean(np.argmin(ratio, 1) > 0):.3f}), least second motion {np.nanmean(by_total):.4f}"
            f", oracle {np.nanmean(np.nanmax(placed, 1)):.4f}",
            flush=True,
        )
        for label, sel in (("placed", placed[:, 0] > 0), ("not placed", placed[:, 0] == 0)):
            q50 = np.percentile(ratio[sel, 0], [10, 50, 90]) if sel.any() else []
            print(
                f"  own contraction of the first candidate, {label}: 10/50/90% {np.round(q50, 2)}"
            )
        kinds(b, kept, shipped["moved_success"])
