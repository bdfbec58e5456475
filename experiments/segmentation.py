"""Segmentation quality: CoACD parts against the ground truth, per class, before and after tuning.

    python -m experiments.segmentation --preset smoke --out /tmp/seg   # ~1 min on 2 cores
    python -m experiments.segmentation                                 # default: ~10 min, 2 cores

Writes ``results.json`` and ``results.md`` into ``--out`` (default ``results/segmentation``):
per class the adjusted Rand index of the CoACD segmentation against the ground-truth parts,
part counts and seconds per object, for the issue's baseline settings (``baseline``) and the
per-class settings of ``repair_jax.segment.config_for`` (``tuned``). The logic lives in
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

from repair_jax import segment, shapes


@dataclasses.dataclass(frozen=True)
class Preset:
    """Objects scored per class.

    Attributes:
      count: objects per class (``shapes.generate_many(label, count, seed)``).
      num_points: points sampled on each object.
      seed: base seed of the objects.
    """

    count: int
    num_points: int = 2048
    seed: int = 0


#: About a minute on a 2-core CPU: 2 objects per class; numbers are only a smoke check.
SMOKE = Preset(count=2)
#: About 10 minutes on a 2-core CPU (mugs dominate): 20 objects per class.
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
    results = segment.evaluate_segmentation(
        shapes.CLASSES, preset.count, preset.seed, num_points=preset.num_points
    )
    wall = time.perf_counter() - start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = "python -m experiments.segmentation " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    payload = {
        "command": command.strip(),
        "machine": machine,
        "preset": dataclasses.asdict(preset),
        "wall_seconds": wall,
        "results": results,
    }
    (out / "results.json").write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n")
    md = (
        "# CoACD segmentation against ground-truth parts\n\n"
        f"Command: `{payload['command']}`  \nMachine: {machine}  \n"
        f"Preset: {args.preset} ({preset.count} objects per class, {preset.num_points} points); "
        f"wall time {wall:.0f} s.\n\n"
        "`baseline`: union + CoACD with the issue's light settings, points to hulls, small hulls "
        "merged. `tuned`: `repair_jax.segment.config_for(label)` (crease-plane splitting and "
        "merging of pieces that meet without a concave crease).\n\n"
        + segment.segmentation_table(results)
    )
    (out / "results.md").write_text(md)
    print(md)
    return payload


if __name__ == "__main__":
    main()
