"""Real meshes: load, segment and repair every object of a folder with a ``manifest.json``.

    python -m experiments.real_meshes --data ../shared/real_meshes --preset smoke --out /tmp/rm
    python -m experiments.real_meshes --data ../shared/real_meshes --out docs/real_meshes
    python -m experiments.real_meshes --data DIR --methods crease auto --seeds 3

The manifest (a JSON list of ``{name, file, class, up_axis, parts, source, front}``; see
``experiments/real_meshes/manifest.py``) is checked before any work: every problem is listed
with its entry and field, exit code 2. Each object is loaded (cleaned, z-up, normalised),
segmented by every ``--methods`` backend (ARI where the parts are known, the segment count
always; an error is recorded as a failure row and the run goes on) and, with two or more known
parts, damaged by the test protocol and repaired by its class's shipped checkpoint as loaded and
at a random yaw, scale and offset. Writes ``results.json``, ``results.md`` and ``<name>.png``
per object into ``--out`` (default ``results/real_meshes``). Presets (command, time, result to
expect) are in ``experiments/real_meshes/presets.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from experiments.args import (
    check_output_folder,
    check_unique,
    given,
    non_negative_int,
    positive_int,
)
from experiments.real_meshes.manifest import ManifestError, read_manifest
from experiments.real_meshes.presets import PRESETS
from repair_jax.repair.evaluate import ONE_MOTIONS
from repair_jax.repair.facing import FACING_PRIORS

#: The backends ``--methods`` takes (``gt`` is the ground truth itself: nothing to score).
METHODS = ("crease", "coacd", "auto")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--data", required=True, help="folder with manifest.json and the meshes")
    p.add_argument("--out", default="results/real_meshes", help="output folder")
    p.add_argument("--preset", choices=sorted(PRESETS), default="default")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=None)
    p.add_argument("--seeds", type=positive_int, default=None, help="repair seeds per object")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG per object")
    p.add_argument(
        "--refine",
        type=non_negative_int,
        default=None,
        help="refinement passes of the repairers (default: each checkpoint's recorded choice)",
    )
    p.add_argument(
        "--snap",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="snap the repairers' yaw to minimum-area rectangles (default: each checkpoint's "
        "recorded choice)",
    )
    p.add_argument(
        "--facing-prior",
        choices=FACING_PRIORS,
        default=None,
        help="rule out the repairers' yaw hypotheses that turn the object's facing off the "
        "models' (default: each checkpoint's recorded choice)",
    )
    p.add_argument(
        "--one-motion",
        choices=ONE_MOTIONS,
        default=None,
        help="the repairers' poses as they are (own) or relative to the common motion of the "
        "segments the one-motion prior drops (relative; default: each checkpoint's recorded "
        "choice)",
    )
    p.add_argument(
        "--checkpoint",
        action="append",
        default=None,
        metavar="CLASS=CHECKPOINT",
        help="repair objects of CLASS (chair, table, mug) with CHECKPOINT (a shipped name or a "
        "checkpoint folder) instead of the shipped one; repeat for several classes",
    )
    p.add_argument(
        "--segmented-parts",
        choices=("crease", "none"),
        default=None,
        help="repair a one-piece object on its crease segments (the default) or not at all",
    )
    return p


def _checkpoints(p: argparse.ArgumentParser, values) -> tuple[tuple[str, str], ...] | None:
    """``--checkpoint CLASS=CHECKPOINT`` flags as ``((class, checkpoint), ...)``, each checked."""
    if not values:
        return None
    from experiments.real_meshes.run import CHECKPOINTS
    from repair_jax.checkpoint import CheckpointError, resolve_checkpoint

    pairs = {}
    for value in values:
        label, sep, checkpoint = value.partition("=")
        if not sep or label not in CHECKPOINTS or not checkpoint:
            p.error(
                f"--checkpoint {value!r}: expected CLASS=CHECKPOINT, CLASS one of "
                f"{', '.join(CHECKPOINTS)}"
            )
        if label in pairs:
            p.error(f"--checkpoint: class {label!r} given twice")
        try:
            resolve_checkpoint(checkpoint)
        except CheckpointError as e:
            p.error(f"--checkpoint {value}: {e}")
        pairs[label] = checkpoint
    return tuple(sorted(pairs.items()))


def parse_args(argv=None) -> argparse.Namespace:
    """The flags, checked (exit code 2 on a bad one, a bad manifest included) before any work."""
    p = _parser()
    args = p.parse_args(argv)
    check_unique(p, args.methods, "--methods")
    check_output_folder(p, args.out)
    try:
        read_manifest(args.data)
    except ManifestError as e:
        p.error(f"--data {args.data}: {e}")
    args.checkpoints = _checkpoints(p, args.checkpoint)
    return args


def main(argv=None) -> dict:
    from experiments.real_meshes.run import run
    from repair_jax.machine import machine_description

    args = parse_args(argv)
    overrides = given(
        methods=tuple(args.methods) if args.methods else None,
        seeds=args.seeds,
        figures=False if args.no_figures else None,
        refine=args.refine,
        snap=args.snap,
        facing_prior=args.facing_prior,
        one_motion=args.one_motion,
        checkpoints=args.checkpoints,
    )
    if args.segmented_parts is not None:
        overrides["segmented_parts"] = None if args.segmented_parts == "none" else "crease"
    config = dataclasses.replace(PRESETS[args.preset](), **overrides)
    command = "python -m experiments.real_meshes " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    results = run(config, args.data, args.out, command=command, machine=machine_description())
    print(open(f"{args.out}/results.md").read())
    return results


if __name__ == "__main__":
    main()
