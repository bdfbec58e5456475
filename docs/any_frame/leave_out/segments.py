"""Per-segment motions of every leave-one-out variant, for a comparison on common segments.

    PYTHONPATH=. python docs/any_frame/leave_out/segments.py SPLIT CHECKPOINT SETS N OUT.npz
    python docs/any_frame/leave_out/segments.py analyze OUT.npz

The variants of ``rows.py`` (each object as is and with each segment hidden). Saved per variant
and segment: the mean point displacement the model asks (first pass), whether the one-motion
prior keeps the segment, the displacement asked once that repair is applied (second pass), the
segment's point count, and whether the moved part is placed / untouched parts kept. ``analyze``
hides segment j when, on the segments both variants see (all but j), the variant's residual +
second-pass motion falls under ``tau`` times the object's as is, and its repair moves something.
"""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import jax.numpy as jnp
import numpy as np


def per_segment(points, point_mask, part_mask, centers, t, q):
    from repair_jax import geometry

    m = np.asarray(point_mask) & np.asarray(part_mask)[..., None]
    moved = np.asarray(
        geometry.apply_pose_about(
            jnp.asarray(points), jnp.asarray(centers), jnp.asarray(t), jnp.asarray(q)
        )
    )
    d = np.linalg.norm(moved - np.asarray(points), axis=-1) * m
    return d.sum(-1) / np.maximum(m.sum(-1), 1), m.sum(-1)


def collect(split, ck, sets, n, out):
    from docs.any_frame.leave_out.rows import scored_on_whole, setup, variants
    from repair_jax import repair
    from repair_jax.repair.evaluate import one_motion_segments
    from repair_jax.repair.refine import repaired_batch

    t0 = time.time()
    _, tests, raw, predict = setup(split, ck)
    saved = {}
    for name in sets.split(","):
        batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[name]))
        st, owner, left = variants(batch, raw.budgets)
        t, q = (np.asarray(x, np.float32) for x in predict(st))
        fields = [jnp.asarray(x) for x in (st.points, st.point_mask, st.part_mask, st.centers)]
        kt, kq = map(np.array, repair.keep_one_motion(*fields, jnp.asarray(t), jnp.asarray(q)))
        kept = np.asarray(one_motion_segments(*fields, jnp.asarray(t), jnp.asarray(q)))
        first, count = per_segment(st.points, st.point_mask, st.part_mask, st.centers, t, q)
        again = repaired_batch(st, kt, kq, raw.budgets)
        t2, q2 = (np.asarray(x, np.float32) for x in predict(again))
        second, _ = per_segment(
            again.points, again.point_mask, again.part_mask, again.centers, t2, q2
        )
        succ, untouched = scored_on_whole(batch, owner, left, kt, kq)
        saved.update(
            {
                f"{name}_{k}": v
                for k, v in dict(
                    owner=owner,
                    left=left,
                    first=first,
                    second=second,
                    kept=kept,
                    count=count,
                    succ=succ,
                    untouched=untouched,
                ).items()
            }
        )
        print(
            f"{name}: {len(owner)} variants of {batch.points.shape[0]} objects ({time.time() - t0:.0f} s)",
            flush=True,
        )
    np.savez(out, **saved)


def common_ratios(g):
    """``(ratio [V], made [V])``: each hiding variant's residual + second-pass motion over its
    object's as is, both on the segments the variant sees (all but the hidden one), and the mean
    motion its repair makes there (as-is variants: ratio inf)."""
    ratio, made = np.full(len(g["left"]), np.inf), np.zeros(len(g["left"]))
    motion = g["first"] * ~g["kept"] + g["second"]  # [V, P] what each segment is still asked
    for v in np.flatnonzero(g["left"] >= 0):
        vs = np.flatnonzero(g["owner"] == g["owner"][v])
        base = vs[g["left"][vs] < 0][0]
        w = g["count"][base] * (g["count"][base] > 0)
        w[g["left"][v]] = 0
        total = max(w.sum(), 1)
        made[v] = float((g["first"][v] * g["kept"][v] * w).sum() / total)
        ratio[v] = float((motion[v] * w).sum() / total) / max(
            float((motion[base] * w).sum() / total), 1e-9
        )
    return ratio, made


def analyze(path):
    d = np.load(path)
    sets = sorted({k.rsplit("_", 1)[0] for k in d.files if k.endswith("_owner")})
    for name in sets:
        g = {
            k: d[f"{name}_{k}"]
            for k in (
                "owner",
                "left",
                "first",
                "second",
                "kept",
                "count",
                "succ",
                "untouched",
            )
        }
        ratio, made = common_ratios(g)
        objects = np.unique(g["owner"])
        for tau in (1.0, 0.8, 0.6, 0.5, 0.4, 0.3, 0.2):
            for floor in (0.0, 0.01, 0.02):
                chosen = []
                for i in objects:
                    vs = np.flatnonzero(g["owner"] == i)
                    base = vs[g["left"][vs] < 0][0]
                    ok = vs[(made[vs] > floor) & (ratio[vs] < tau)]
                    chosen.append(ok[np.argmin(ratio[ok])] if ok.size else base)
                chosen = np.array(chosen)
                hidden = int(np.sum(g["left"][chosen] >= 0))
                print(
                    f"{name} tau {tau} floor {floor}: moved {np.mean(g['succ'][chosen]):.4f} untouched {np.nanmean(g['untouched'][chosen]):.4f} hidden {hidden}/{len(objects)}"
                )


if __name__ == "__main__":
    if sys.argv[1] == "analyze":
        analyze(sys.argv[2])
    else:
        collect(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])
