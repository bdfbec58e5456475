"""Train the shipped part-graph classifier and write its checkpoint.

    python -m experiments.classifier --preset smoke --out /tmp/clf_smoke
    python -m experiments.classifier --preset default \
        --out repair_jax/classifier_checkpoints/parts_vfh

Presets: :mod:`experiments.classifier.presets`; the run: :mod:`experiments.classifier.run`.
"""

from __future__ import annotations

import argparse
import dataclasses
import os

from experiments.args import positive_int
from experiments.classifier import presets
from experiments.classifier.run import train_and_save


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m experiments.classifier", description=__doc__)
    parser.add_argument("--preset", default="smoke", choices=tuple(presets.PRESETS))
    parser.add_argument("--out", required=True, help="checkpoint folder to create (must not exist)")
    parser.add_argument("--workers", type=positive_int, default=None)
    args = parser.parse_args(argv)
    if os.path.exists(args.out):
        parser.error(f"--out {args.out} exists; remove it or choose another folder")
    preset = presets.make_preset(args.preset)
    if args.workers is not None:
        preset = dataclasses.replace(preset, workers=args.workers)
    train_and_save(preset, args.out)


if __name__ == "__main__":
    main()
