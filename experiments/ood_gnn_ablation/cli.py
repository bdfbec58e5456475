"""Graph-network ablation for the OOD classification experiment (which training generalises).

    python -m experiments.ood_gnn_ablation --preset smoke --out /tmp/gnn_ablation
    python -m experiments.ood_gnn_ablation --preset default --cache cache/ood \
        --out docs/ood_classification/gnn_ablation

Trains only the graph network of :mod:`experiments.ood_classification` (same objects, splits and
seeds; the preparation cache of ``experiments.ood_classification`` is shared through
``--cache``) for every variant of :data:`experiments.ood_gnn_ablation.presets.VARIANTS`
(presets, their time and results: :mod:`experiments.ood_gnn_ablation.presets`) and writes
``results.json`` and ``results.md`` into ``--out``; ``--node-distances`` instead measures how far
test parts lie from the nearest training part at the network's input (``node_distances.*``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from experiments.args import check_choices, check_unique
from experiments.ood_classification.cli import add_run_arguments, check_run_arguments, read_rewrite
from experiments.ood_gnn_ablation import presets
from experiments.ood_gnn_ablation import report as ablation_report
from experiments.ood_gnn_ablation import run as ood_ablation
from repair_jax.classify.graphs import DESCRIPTORS, PLACE_SUFFIX


def _checked_preset(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """The preset with ``--workers`` applied, after checking ``--variants``, ``--segmentation``
    and ``--descriptors`` against it (``parser.error``, exit code 2)."""
    if args.variants:
        unknown = sorted(set(args.variants) - set(presets.VARIANTS))
        if unknown:
            parser.error(f"unknown variants {unknown}; choose from {list(presets.VARIANTS)}")
    check_unique(parser, args.variants, "--variants")
    preset = presets.make_preset(args.preset)
    if args.workers is not None:
        preset = dataclasses.replace(preset, workers=args.workers)
    check_choices(parser, [args.segmentation], preset.segmentations, "--segmentation")
    rows = [*DESCRIPTORS, *(d + PLACE_SUFFIX for d in DESCRIPTORS)]
    check_choices(parser, args.descriptors, rows, "--descriptors")
    check_unique(parser, args.descriptors, "--descriptors")
    return preset


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_arguments(parser)
    parser.add_argument(
        "--rewrite", default=None, help="only re-render results.md from this results.json"
    )
    parser.add_argument(
        "--node-distances",
        action="store_true",
        help="only measure test parts' distances to the nearest training part (node_distances.md)",
    )
    parser.add_argument("--segmentation", default="gt", help="gt or coacd")
    parser.add_argument(
        "--variants", nargs="+", default=None, help=f"subset of {list(presets.VARIANTS)}"
    )
    parser.add_argument("--descriptors", nargs="+", default=None, help="override the rows")
    args = parser.parse_args(argv)
    check_run_arguments(parser, args)
    preset = _checked_preset(parser, args)
    if args.rewrite:
        report = read_rewrite(parser, args.rewrite)
        paths = ablation_report.write_ablation(report, args.out)
        print("wrote", ", ".join(paths.values()))
        return report
    from repair_jax.machine import machine_description

    variants = {v: presets.VARIANTS[v] for v in args.variants} if args.variants else None

    def log(line: str) -> None:
        print(line, flush=True)

    if args.node_distances:
        report = ood_ablation.node_distance_shift(
            preset,
            segmentation=args.segmentation,
            descriptors=args.descriptors,
            cache_dir=args.cache,
            log=log,
        )
    else:
        report = ood_ablation.run_gnn_ablation(
            preset,
            variants,
            segmentation=args.segmentation,
            descriptors=args.descriptors,
            seeds=args.seeds,
            cache_dir=args.cache,
            log=log,
        )
    words = sys.argv[1:] if argv is None else list(argv)
    report["command"] = " ".join(["python -m experiments.ood_gnn_ablation", *words])
    report["machine"] = machine_description()
    paths = ablation_report.write_ablation(report, args.out)
    with open(paths["md"]) as f:
        print(f.read())
    print("wrote", ", ".join(paths.values()))
    return report


if __name__ == "__main__":
    main()
