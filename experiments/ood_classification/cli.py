"""Out-of-distribution part-graph classification (seed section 5.5).

    python -m experiments.ood_classification --preset smoke --out /tmp/ood_smoke
    python -m experiments.ood_classification --preset default --out docs/ood_classification

Writes ``results.json``, ``results.md`` and ``confusion_difference.png`` into ``--out``. Presets
(with their time and expected results) are in :mod:`experiments.ood_classification.presets`, the
run in :mod:`experiments.ood_classification.run` over :mod:`repair_jax.classify`, the rendering in
:mod:`experiments.ood_classification.report`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from experiments.args import (
    check_input_file,
    check_output_folder,
    check_unique,
    non_negative_int,
    positive_int,
)
from experiments.ood_classification import presets
from experiments.ood_classification import report as ood_report
from experiments.ood_classification import run as ood_experiment


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments every OOD command shares: --preset, --out, --seeds, --workers, --cache."""
    parser.add_argument("--preset", default="smoke", choices=tuple(presets.PRESETS))
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--seeds", type=non_negative_int, nargs="+", default=None, help="override the seeds"
    )
    parser.add_argument(
        "--workers", type=positive_int, default=None, help="processes for preparation"
    )
    parser.add_argument("--cache", default=None, help="folder caching prepared objects (pickle)")


def check_run_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Post-parse checks of :func:`add_run_arguments`' flags and of ``--rewrite`` (exit code 2
    through ``parser.error``), to be called before any work."""
    check_unique(parser, args.seeds, "--seeds")
    check_output_folder(parser, args.out)
    if args.cache is not None:
        check_output_folder(parser, args.cache, "--cache")
    if getattr(args, "rewrite", None):
        check_input_file(parser, args.rewrite, "--rewrite")


def read_rewrite(parser: argparse.ArgumentParser, path: str) -> dict:
    """The ``results.json`` named by ``--rewrite``; ``parser.error`` if it is not JSON."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        parser.error(f"--rewrite {path}: not a readable results.json ({e})")


def preset_from_args(args) -> presets.OODPreset:
    """The preset named by ``--preset`` with ``--workers`` applied."""
    preset = presets.make_preset(args.preset)
    if args.workers is not None:
        preset = dataclasses.replace(preset, workers=args.workers)
    return preset


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_run_arguments(parser)
    parser.add_argument(
        "--rewrite",
        default=None,
        help="only re-render results.md and the PNG from this results.json (no new run)",
    )
    args = parser.parse_args(argv)
    check_run_arguments(parser, args)
    if args.rewrite:
        report = read_rewrite(parser, args.rewrite)
        paths = ood_report.write_report(report, args.out)
        print("wrote", ", ".join(paths.values()))
        return report
    from repair_jax.machine import machine_description

    report = ood_experiment.run_ood_experiment(
        preset_from_args(args),
        seeds=args.seeds,
        log=lambda s: print(s, flush=True),
        cache_dir=args.cache,
        on_partial=lambda r: ood_report.write_report(r, args.out),
    )
    words = sys.argv[1:] if argv is None else list(argv)
    report["command"] = " ".join(["python -m experiments.ood_classification", *words])
    report["machine"] = machine_description()
    paths = ood_report.write_report(report, args.out)
    print(ood_report.results_markdown(report))
    print("wrote", ", ".join(paths.values()))
    return report


if __name__ == "__main__":
    main()
