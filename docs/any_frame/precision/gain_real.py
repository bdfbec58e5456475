# ruff: noqa
"""``gain_search.py`` on the real meshes: each predicted pose ``(t, q)`` (about its segment's
centre) scaled to ``(g t, q^g)`` (rotation angle times ``g`` about the same axis) for a sweep of
gains ``g``, scored again: held-out ``gt`` objects in the generator's frame (N of them; 0 for
none) and every development mesh of the class with known parts (the protocol of
``experiments.real_meshes``, as loaded).

    PYTHONPATH=. python docs/any_frame/precision/gain_real.py SPLIT CHECKPOINT N REAL_SEEDS
"""

import dataclasses, sys, time, warnings

warnings.filterwarnings("ignore")
sys.path.insert(0, "docs/any_frame/precision")
import numpy as np
from _gt import gt_batch
from experiments.real_meshes import manifest as man
from experiments.real_meshes import run as real
from experiments.real_meshes.presets import default as real_default
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair.inference import Repairer

GAINS = (0.8, 1.0, 1.1, 1.2, 1.3, 1.5, 2.0)
LABEL = {"chairs": "chair", "tables": "table", "mugs": "mug"}


def scaled(t, q, g):
    """``(g t, q^g)`` for ``t [..., 3]``, unit ``q [..., 4]`` (w, x, y, z)."""
    q = np.where(q[..., :1] < 0, -q, q)
    w = np.clip(q[..., 0], -1.0, 1.0)
    half = np.arccos(w)
    s = np.sin(half)
    axis = np.where(s[..., None] > 1e-9, q[..., 1:] / np.maximum(s, 1e-12)[..., None], 0.0)
    qg = np.concatenate([np.cos(g * half)[..., None], np.sin(g * half)[..., None] * axis], -1)
    return g * t, qg


def sweep(label, batch, t, q):
    t, q = np.asarray(t), np.asarray(q)
    cells = []
    for g in GAINS:
        m = repair.batch_metrics(batch, *scaled(t, q, g))
        cells.append(
            f"g={g:g}: {100 * np.nanmean(m['moved_success']):.1f}% / "
            f"{100 * np.nanmean(m['untouched_success']):.1f}%"
        )
    print(f"{label} (n={batch.points.shape[0]}): " + "; ".join(cells), flush=True)


t0 = time.time()
split, checkpoint, n, seeds = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
print(machine_description(), split, checkpoint, "gains", GAINS, flush=True)
print("moved part placed / untouched kept, one motion, the checkpoint's inference", flush=True)
rep = Repairer.from_pretrained(checkpoint, moved_parts="one")
if n:
    _, batch = gt_batch(split, n)
    sweep("held-out gt, generator's frame", batch, *real.predict(rep, batch))
    print(f"({time.time() - t0:.0f} s)", flush=True)
cfg = dataclasses.replace(real_default(), seeds=seeds)
for entry in man.read_manifest("../shared/real_meshes"):
    if entry.label != LABEL[split]:
        continue
    obj, _, _ = man.load_entry(entry, groups_parts=cfg.groups_parts)
    if obj.num_parts < 2:
        continue
    examples, _, _ = real.repair_examples(obj, rep, cfg)
    b = repair.stack(examples)
    sweep(f"real {entry.name}, as loaded", b, *real.predict(rep, b))
print(f"({time.time() - t0:.0f} s)", flush=True)
