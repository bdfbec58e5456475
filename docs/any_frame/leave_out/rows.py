"""A redundant part is one whose removal makes the object look whole (issue 14, Deliver 3; a probe).

    PYTHONPATH=. python docs/any_frame/leave_out/rows.py SPLIT CHECKPOINT SETS N OUT.npz

Every held-out object in the generator's frame (FRAMES as ``experiments.repair``'s ``gt`` rows),
predicted as is and with each one of its segments left out (``part_mask`` False there, the part
graph rebuilt; the left-out segment keeps its pose). Each variant's one-motion repair is scored
by the observed cloud and the model only: residual + second-pass motion (``frame.SCORES``
"motion") and that divided by the motion the repair makes (+ ``frame.DECISIVE_EPS``,
"decisive"). Prints moved part placed / untouched kept for the plain model, the best variant
(truth known), and the variant each rule picks (over every variant, or over two: as is and the
segment the plain repair moves left out).
"""

import dataclasses
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np

from experiments.repair import presets, run
from repair_jax import parts as parts_lib
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.evaluate import one_motion_segments
from repair_jax.repair.inference import Repairer
from repair_jax.repair.refine import mean_motion

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0], np.float32)


def variants(batch, budgets):
    """``(stacked, owner, left)``: every object as is (left -1) and with each real segment left
    out, object-major; ``owner[v]`` the object, ``left[v]`` the segment left out."""
    out, owner, left = [], [], []
    for i in range(batch.points.shape[0]):
        one = repair.RepairBatch(*(np.asarray(f)[i] for f in batch))
        for j in [-1, *np.flatnonzero(one.part_mask)]:
            km = one.part_mask.copy()
            if j >= 0:
                km[j] = False
            adj = parts_lib.padded_part_adjacency(
                one.points,
                one.point_mask,
                km,
                adjacency=budgets.adjacency,
                contact_tol=budgets.contact_tol,
            )
            out.append(one._replace(part_mask=km, adjacency=adj))
            owner.append(i)
            left.append(int(j))
    return repair.stack(out), np.array(owner), np.array(left)


def score_variants(predict, st, budgets):
    t, q = (np.asarray(x, np.float32) for x in predict(st))
    fields = [jnp.asarray(x) for x in (st.points, st.point_mask, st.part_mask, st.centers)]
    kt, kq = map(np.asarray, repair.keep_one_motion(*fields, jnp.asarray(t), jnp.asarray(q)))
    moving = np.asarray(one_motion_segments(*fields, jnp.asarray(t), jnp.asarray(q)))
    res = np.asarray(F._residual(*fields, jnp.asarray(t), jnp.asarray(q)))
    sec = np.asarray(F.second_pass_motion(predict, st, t, q, budgets))
    made = np.asarray(mean_motion(fields[0], fields[1] & fields[2][..., None], fields[3], kt, kq))
    return kt, kq, moving, res + sec, made


def setup(split, ck):
    """``(config, test sets, raw repairer, predict)`` of a probe on ``split``'s held-out sets
    with checkpoint ``ck`` (its raw poses, every segment, one pass); prints the machine."""
    config = dataclasses.replace(
        presets.anyframe(),
        split=split,
        workers=1,
        coacd_test_objects=0,
        crease_test_objects=0,
    )
    print(machine_description(), ck, flush=True)
    tests = run.test_sets(config, "cache", progress=False)
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    return config, tests, raw, lambda b: raw._predict(b, raw._apply)


def scored_on_whole(batch, owner, left, kt, kq):
    """``(moved placed [V], untouched kept [V])`` of each variant's one-motion poses ``kt [V, P,
    3]``, ``kq [V, P, 4]`` on its whole object ``batch[owner[v]]``, the hidden segment
    ``left[v]`` (-1: none) at its own pose."""
    kt, kq = np.array(kt), np.array(kq)
    for v in np.flatnonzero(left >= 0):
        kt[v, left[v]] = 0.0
        kq[v, left[v]] = IDENTITY
    full = repair.RepairBatch(*(np.asarray(f)[owner] for f in batch))
    m = repair.batch_metrics(full, kt, kq)
    return np.asarray(m["moved_success"], float), np.asarray(m["untouched_success"], float)


if __name__ == "__main__":
    split, ck, sets, n, out = (
        sys.argv[1],
        sys.argv[2],
        sys.argv[3],
        int(sys.argv[4]),
        sys.argv[5],
    )
    t0 = time.time()
    config, tests, raw, predict = setup(split, ck)
    saved = {}
    for name in sets.split(","):
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        count = batch.points.shape[0]
        st, owner, left = variants(batch, raw.budgets)
        kt, kq, moving, motion, made = score_variants(predict, st, raw.budgets)
        succ, kept = scored_on_whole(batch, owner, left, kt, kq)
        decisive = motion / (made + F.DECISIVE_EPS)
        plain_seg = {
            i: np.flatnonzero(moving[v])
            for i, v in ((owner[v], v) for v in np.flatnonzero(left < 0))
        }

        def pick(values, allowed, owner=owner, count=count):
            chosen = []
            for i in range(count):
                vs = np.flatnonzero((owner == i) & allowed)
                chosen.append(vs[np.argmin(values[vs])])
            return np.array(chosen)

        every = np.ones_like(left, bool)
        two = (left < 0) | np.array([left[v] in plain_seg[owner[v]] for v in range(len(left))])
        rows = {"as is": pick(np.where(left < 0, 0.0, 1.0), every)}
        best = []
        for i in range(count):
            vs = np.flatnonzero(owner == i)
            best.append(vs[np.lexsort((-kept[vs], -succ[vs]))[0]])
        rows["best variant (truth known)"] = np.array(best)
        for label, values in (("motion", motion), ("decisive", decisive)):
            rows[f"{label}, every variant"] = pick(values, every)
            rows[f"{label}, as is or its moved segment left out"] = pick(values, two)
        for label, chosen in rows.items():
            print(
                f"{split} {name} n={count} given, {label}: moved {succ[chosen].mean():.4f} untouched {np.nanmean(kept[chosen]):.4f} "
                f"(left out: {np.mean(left[chosen] >= 0):.3f}) ({time.time() - t0:.0f} s)",
                flush=True,
            )
        saved.update(
            {
                f"{name}_{k}": v
                for k, v in dict(
                    owner=owner,
                    left=left,
                    succ=succ,
                    kept=kept,
                    motion=motion,
                    made=made,
                ).items()
            }
        )
    np.savez(out, **saved)
