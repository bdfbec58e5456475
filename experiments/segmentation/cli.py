"""Segmentation quality: backends against the ground-truth parts, per class, before and after.

    python -m experiments.segmentation --preset smoke --out /tmp/seg   # ~20 s on 2 cores
    python -m experiments.segmentation --preset default --out docs/segmentation  # ~4 min

Writes ``results.json`` and ``results.md`` into ``--out`` (default ``results/segmentation``):
per class the adjusted Rand index of each segmentation against the ground-truth parts, part
counts and seconds per object, on held-out objects (``seed``, not used for tuning):

* ``coacd-tuned`` (before): CoACD with the per-class settings of
  ``repair_jax.segment.config_for`` (what ``method="coacd"`` does);
* ``recommended`` (after): ``method="auto"``, the backend of
  ``repair_jax.segment.recommended_method`` per class (the crease backend with
  ``crease_config_for``).

The recommended backend is also scored on the objects its thresholds were tuned on
(``tuning_seed``), to show how much the tuning overfits. The logic lives in
``repair_jax.segment.evaluate_segmentation``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

from repair_jax import segment
from repair_jax.data import shapes


@dataclasses.dataclass(frozen=True)
class Preset:
    """Objects scored per class.

    Attributes:
      count: objects per class (``shapes.generate_many(label, count, seed)``).
      num_points: points sampled on each object.
      seed: base seed of the held-out objects the before/after table is measured on.
      tuning_seed: base seed of the objects the crease thresholds were tuned on.
    """

    count: int
    num_points: int = 2048
    seed: int = 1000
    tuning_seed: int = 0


#: About 20 s on a 2-core CPU: 2 objects per class; numbers are only a smoke check.
SMOKE = Preset(count=2)
#: About 4 minutes on a loaded 2-core CPU (CoACD dominates): 20 objects per class.
DEFAULT = Preset(count=20)
PRESETS = {"smoke": SMOKE, "default": DEFAULT}


def machine_line() -> str:
    """Platform, CPU count and load average of the machine the numbers were taken on."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    shared = " (shared: other jobs were running, timings inflated)" if load > os.cpu_count() else ""
    return (
        f"{platform.platform()}; {platform.processor() or platform.machine()}; "
        f"nproc {os.cpu_count()}; load average at start {load:.2f} (1 min){shared}"
    )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="default")
    parser.add_argument("--out", default="results/segmentation")
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset]
    machine = machine_line()
    start = time.perf_counter()
    heldout = segment.evaluate_segmentation(
        shapes.CLASSES,
        preset.count,
        preset.seed,
        num_points=preset.num_points,
        configs=segment.DEFAULT_COMPARISON,
    )
    tuning = segment.evaluate_segmentation(
        shapes.CLASSES,
        preset.count,
        preset.tuning_seed,
        num_points=preset.num_points,
        configs={"recommended": "auto"},
    )
    wall = time.perf_counter() - start
    load_end = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python -m experiments.segmentation " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    methods = {label: segment.recommended_method(label) for label in shapes.CLASSES}
    payload = {
        "command": command.strip(),
        "machine": machine,
        "load_average_at_end": load_end,
        "preset": dataclasses.asdict(preset),
        "recommended_methods": methods,
        "crease_configs": {
            label: dataclasses.asdict(segment.crease_config_for(label)) for label in shapes.CLASSES
        },
        "wall_seconds": wall,
        "results": heldout,
        "results_tuning_objects": tuning,
    }
    (out / "results.json").write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n")
    md = (
        "# Segmentation against ground-truth parts\n\n"
        f"Command: `{payload['command']}`  \nMachine: {machine}; load average at end "
        f"{load_end:.2f}  \n"
        f"Preset: {args.preset} ({preset.count} objects per class, {preset.num_points} points); "
        f"wall time {wall:.0f} s.\n\n"
        f"## Held-out objects (seed {preset.seed})\n\n"
        '`coacd-tuned` (before): `segment(obj, points, method="coacd")`, union + CoACD with '
        "the per-class settings of `config_for(label)` (crease-plane splitting and merging). "
        '`recommended` (after): `segment(obj, points, method="auto")`, per class '
        + ", ".join(f"{k}: `{v}`" for k, v in methods.items())
        + " (union's surface cut at concave creases, `crease_config_for(label)`).\n\n"
        + segment.segmentation_table(heldout)
        + f"\n## Objects the crease thresholds were tuned on (seed {preset.tuning_seed})\n\n"
        + segment.segmentation_table(tuning)
    )
    (out / "results.md").write_text(md)
    print(md)
    return payload


if __name__ == "__main__":
    main()
