"""Segmentation quality: backends against the ground-truth parts, per class, before and after.

    python -m experiments.segmentation --preset smoke --out /tmp/seg   # ~16 s on 2 cores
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
(``tuning_seed``), to show how much the tuning overfits. Presets (with the numbers to expect)
are in ``presets``, the scoring in ``run``, the Markdown in ``report``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments.args import check_output_folder
from experiments.segmentation import presets, report, run


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", choices=sorted(presets.PRESETS), default="default")
    parser.add_argument("--out", default="results/segmentation")
    args = parser.parse_args(argv)
    check_output_folder(parser, args.out)  # before the minutes of segmentation, not after
    command = "python -m experiments.segmentation " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    payload = run.run_preset(presets.PRESETS[args.preset](), command.strip())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n")
    md = report.results_markdown(payload, args.preset)
    (out / "results.md").write_text(md)
    print(md)
    return payload


if __name__ == "__main__":
    main()
