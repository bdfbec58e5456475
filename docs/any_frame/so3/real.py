# ruff: noqa: E402
"""The real meshes with no known up axis: ``Repairer(frame="so3")`` (a probe).

    PYTHONPATH=. python docs/any_frame/so3/real.py ../shared/real_meshes SEEDS

``experiments.real_meshes``'s protocol (its loading, crease segments for a one-piece object,
``make_repair_example`` per seed with the checkpoint's damage, ``moved_parts="one"``), each
example given in ``random_frame(seed, so3=True)`` (a uniform SO(3) turn, a yaw, a scale 0.3-5
and an offset up to 20), repaired by the shipped checkpoint of its class with
``frame="so3"`` and scored back in the loaded frame; beside it the same examples in
``random_frame(seed)`` (up known: the experiment's ``moved`` frame) with the shipped settings.
Prints moved part placed / untouched kept per class.
"""

import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from experiments.real_meshes import manifest as manifest_lib
from experiments.real_meshes import presets
from experiments.real_meshes import run as real
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F

if __name__ == "__main__":
    data, seeds = sys.argv[1], int(sys.argv[2])
    config = presets.default()
    config = type(config)(**{**config.__dict__, "seeds": seeds, "figures": False})
    print(machine_description(), "seeds", seeds, flush=True)
    rows = {}
    repairers = {}
    for entry in manifest_lib.read_manifest(data):
        t0 = time.time()
        obj, row = real._load_row(entry, config)
        if obj is None:
            print(entry.name, "not loaded:", row["error"], flush=True)
            continue
        target = obj if row["known_parts"] else real._segmented(obj, row, config)
        if target is None:
            print(entry.name, "no segments", flush=True)
            continue
        label = entry.label
        if label not in repairers:
            ck = real.CHECKPOINTS[label]
            repairers[label] = {
                "so3": repair.Repairer.from_pretrained(ck, moved_parts="one", frame="so3"),
                "up known": repair.Repairer.from_pretrained(ck, moved_parts="one"),
            }
        examples, used, _ = real.repair_examples(target, repairers[label]["so3"], config)
        batch = repair.stack(examples)
        for name, rep in repairers[label].items():
            frames = [F.random_frame(s, so3=name == "so3") for s in used]
            moved = repair.stack(
                [F.to_frame(ex, fr, rep.budgets) for ex, fr in zip(examples, frames, strict=True)]
            )
            t, q = rep.predict_poses_any_frame(moved)
            back = [F.poses_from_frame(t[i], q[i], fr) for i, fr in enumerate(frames)]
            m = repair.batch_metrics(
                batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back])
            )
            got = rows.setdefault((label, name), {"moved": [], "kept": []})
            got["moved"] += list(m["moved_success"])
            got["kept"] += list(m["untouched_success"])
            print(
                f"{entry.name} ({label}) {name}: placed {np.nanmean(m['moved_success']):.2f} "
                f"kept {np.nanmean(m['untouched_success']):.2f}",
                flush=True,
            )
        print(f"  {time.time() - t0:.0f} s", flush=True)
    for (label, name), got in sorted(rows.items()):
        print(
            f"{label} {name}: moved part placed {np.nanmean(got['moved']):.3f} untouched kept "
            f"{np.nanmean(got['kept']):.3f} ({len(got['moved'])} examples)",
            flush=True,
        )
