"""Object repair end to end (seed 6.3.2): train, evaluate against baselines, write figures.

    python -m experiments.repair --split chairs                 # default preset (CPU, < 1 h)
    python -m experiments.repair --split mugs --preset smoke --out /tmp/repair
    python -m experiments.repair --split all --preset paper     # for a GPU

Builds (or reuses, under ``--cache``) the training objects and the test sets, trains the
part-graph model and the baselines (resuming from ``--out/train_<model>`` if a run was killed),
evaluates on held-out procedural objects with ``gt`` and ``coacd`` segmentation and on the
out-of-distribution set, and writes ``results.json``, ``results.md``, ``curves.png`` and
``repairs.png`` into ``--out``; the part-graph model's final weights go to
``--out/checkpoint_graph`` (loadable with ``repair_jax.Repairer.from_pretrained(path)``).
Presets (command, time, expected result) are in ``experiments/repair/presets.py``; the run is
``experiments/repair/run.py``, the report ``experiments/repair/report.py``.

Several processes or hosts train one model data-parallel (``jax.distributed``): run the same
command in each, with ``--coordinator HOST0:PORT --num-processes N --process-id I`` (or
``--distributed`` on a cluster that sets them) and ``--out`` and ``--cache`` folders every
process sees; process 0 writes the outputs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from experiments.args import (
    check_output_folder,
    check_unique,
    given,
    non_negative_int,
    positive_int,
)
from experiments.repair.presets import PRESETS
from experiments.repair.run import run
from repair_jax.data.variety import VARIETIES
from repair_jax.repair.evaluate import ONE_MOTIONS
from repair_jax.repair.facing import FACING_PRIORS
from repair_jax.repair.frame import SCORES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--split", choices=("chairs", "tables", "mugs", "all"), default="chairs")
    p.add_argument("--preset", choices=sorted(PRESETS), default="default")
    p.add_argument("--loss", choices=("chamfer", "chamfer_l1", "emd"), default=None)
    p.add_argument("--steps", type=positive_int, default=None)
    p.add_argument("--batch-size", type=positive_int, default=None)
    p.add_argument(
        "--learning-rate",
        type=float,
        default=None,
        help="Adam's learning rate of the training (anyframe: of its fine-tune, 5e-4; the base "
        "stage keeps the default preset's 1e-3)",
    )
    p.add_argument(
        "--graph-layers", type=non_negative_int, default=None, help="0 turns the graph off"
    )
    p.add_argument(
        "--models", nargs="+", choices=("graph", "nograph", "global", "identity"), default=None
    )
    p.add_argument("--train-segmentation", choices=("gt", "coacd"), default=None)
    p.add_argument("--seed", type=non_negative_int, default=None)
    p.add_argument("--out", default=None, help="output folder (default results/repair/<split>)")
    p.add_argument("--cache", default="cache", help="cache folder for datasets and test sets")
    p.add_argument(
        "--checkpoint",
        default=None,
        help="evaluate this checkpoint (a shipped name such as 'chairs', or a checkpoint folder) "
        "as the first of --models instead of training it",
    )
    p.add_argument(
        "--init-checkpoint",
        default=None,
        help="fine-tune: start the first model from this checkpoint's parameters (a shipped "
        "name or a folder; its model must be the preset's)",
    )
    p.add_argument(
        "--frame-jitter-deg",
        type=float,
        default=None,
        help="train in the bounding-box frame of the damaged cloud at a yaw within +-this",
    )
    p.add_argument(
        "--yaw-hypotheses",
        type=non_negative_int,
        default=None,
        help="add *_anyframe rows (random yaw/scale/offset, this many yaw hypotheses); 0: none",
    )
    p.add_argument(
        "--refine",
        type=non_negative_int,
        default=None,
        help="refinement passes of the main model at evaluation (repair_jax.repair.refine: "
        "apply, predict again, compose); 0: one model pass",
    )
    p.add_argument(
        "--snap",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="any-frame rows: also try the yaws of the minimum-area rectangle of what the chosen "
        "repair leaves in place (default: the checkpoint's inference.snap, else off)",
    )
    p.add_argument(
        "--score",
        choices=SCORES,
        default=None,
        help="any-frame rows: how the yaw hypotheses are compared (default: the checkpoint's "
        "inference.score, else motion)",
    )
    p.add_argument(
        "--facing-prior",
        choices=FACING_PRIORS,
        default=None,
        help="any-frame rows: rule out the hypotheses that turn the object's top side off -y "
        "(top) or every segment off its body away from +x (handle); default: the checkpoint's "
        "inference.facing_prior, else none",
    )
    p.add_argument(
        "--one-motion",
        choices=ONE_MOTIONS,
        default=None,
        help="main model: its poses as they are (own) or relative to the common motion of the "
        "segments the one-motion prior drops (relative); default: the checkpoint's "
        "inference.one_motion, else own",
    )
    p.add_argument("--variety", choices=VARIETIES, default=None, help="generator variety")
    p.add_argument("--train-objects", type=positive_int, default=None)
    p.add_argument(
        "--points-per-part",
        type=positive_int,
        default=None,
        help="point slots per part of the padded objects (training, test sets and the "
        "checkpoint's budgets; shipped: 256)",
    )
    p.add_argument("--coacd-test-objects", type=non_negative_int, default=None)
    p.add_argument("--crease-test-objects", type=non_negative_int, default=None)
    p.add_argument(
        "--ood-train-objects",
        type=non_negative_int,
        default=None,
        help="also train on this many objects with redundant parts (left in place)",
    )
    p.add_argument(
        "--coacd-train-objects",
        type=non_negative_int,
        default=None,
        help="also train on this many objects segmented by CoACD",
    )
    p.add_argument(
        "--train-meshes",
        default=None,
        metavar="DIR",
        help="training: also the split's objects of this folder of your meshes (a "
        "manifest.json as experiments.real_meshes reads it), their parts as it takes them",
    )
    p.add_argument(
        "--base-steps",
        type=non_negative_int,
        default=None,
        help="with no --init-checkpoint: first train the model this many steps as the default "
        "preset does, then fine-tune it (preset anyframe: 4000); 0: no such stage",
    )
    p.add_argument(
        "--fine-damage",
        type=float,
        default=None,
        help="training: this share of examples damaged only slightly (0-15 degrees, 0-0.075), "
        "as a refinement pass sees them",
    )
    p.add_argument(
        "--extra-damage",
        type=float,
        default=None,
        help="training: each further part is damaged too with this probability (the tests "
        "damage one part)",
    )
    p.add_argument(
        "--damaged-weight",
        type=float,
        default=None,
        help="training: a damaged segment's loss weighs 1 + this against 1 for an undamaged one",
    )
    p.add_argument(
        "--either-reading",
        type=float,
        default=None,
        metavar="DEG",
        help="training: each example's loss is the least over its readings in its own frame "
        "(the damaged part moved, or the rest moved back with the whole), for damage turning "
        "the up axis by under DEG degrees (a two-part mug's body or handle)",
    )
    p.add_argument(
        "--part-budget",
        type=positive_int,
        default=None,
        help="run the per-part PointNet over at most this many real parts of a batch, packed "
        "(faster where objects have few parts: mugs); more real parts run over every slot",
    )
    p.add_argument(
        "--graph-aggregate",
        choices=("mean", "max"),
        default=None,
        help="how the part graph's layers pool their neighbours' messages (shipped: mean)",
    )
    p.add_argument("--no-progress", action="store_true")
    dist = p.add_argument_group(
        "several processes or hosts (jax.distributed; every process runs the same command)"
    )
    dist.add_argument("--coordinator", default=None, help="HOST:PORT of process 0")
    dist.add_argument("--num-processes", type=positive_int, default=None)
    dist.add_argument("--process-id", type=non_negative_int, default=None)
    dist.add_argument(
        "--distributed",
        action="store_true",
        help="join a jax.distributed run whose settings come from the cluster (SLURM, MPI, "
        "JAX_COORDINATOR_ADDRESS) where the three flags above are not given",
    )
    return p


def _join_distributed(args: argparse.Namespace) -> None:
    """``jax.distributed.initialize`` with the flags (missing ones from the environment), when
    any is given; before anything else uses JAX."""
    flags = (args.coordinator, args.num_processes, args.process_id)
    if not args.distributed and all(v is None for v in flags):
        return
    import jax

    jax.distributed.initialize(
        coordinator_address=args.coordinator,
        num_processes=args.num_processes,
        process_id=args.process_id,
    )


def _check_checkpoint(parser: argparse.ArgumentParser, args: argparse.Namespace, models) -> None:
    """``--checkpoint`` must name a shipped checkpoint or a checkpoint folder, and replace a
    trained model (not ``identity``)."""
    from repair_jax.checkpoint import CheckpointError, resolve_checkpoint

    try:
        resolve_checkpoint(args.checkpoint)
    except CheckpointError as e:
        parser.error(f"--checkpoint {args.checkpoint}: {e}")
    if models[0] == "identity":
        parser.error("--checkpoint replaces the first model of --models; it is 'identity'")


def _check_train_meshes(p: argparse.ArgumentParser, args) -> None:
    """``--train-meshes DIR``: a readable manifest with an entry of the split's class."""
    from experiments.real_meshes.manifest import ManifestError, read_manifest
    from repair_jax.data.datasets import SPLITS

    try:
        entries = read_manifest(args.train_meshes)
    except ManifestError as e:
        p.error(f"--train-meshes: {e}")
    classes = SPLITS[args.split]
    if not any(e.label in classes for e in entries):
        found = sorted({e.label for e in entries})
        p.error(
            f"--train-meshes {args.train_meshes}: no {' / '.join(classes)} in its manifest "
            f"(has {found})"
        )
    args.train_meshes = str(Path(args.train_meshes).resolve())  # a resumed run finds it again


def parse_args(argv=None) -> argparse.Namespace:
    """The flags, checked (exit code 2 on a bad one) before any work; ``args.out`` is the
    output folder with its default filled in."""
    p = _parser()
    args = p.parse_args(argv)
    check_unique(p, args.models, "--models")
    args.out = args.out or f"results/repair/{args.split}"
    check_output_folder(p, args.out)
    check_output_folder(p, args.cache, "--cache")
    if args.checkpoint is not None:
        _check_checkpoint(p, args, args.models or PRESETS[args.preset].models)
    if args.init_checkpoint is not None:
        from repair_jax.checkpoint import CheckpointError, resolve_checkpoint

        try:
            resolve_checkpoint(args.init_checkpoint)
        except CheckpointError as e:
            p.error(f"--init-checkpoint {args.init_checkpoint}: {e}")
    if args.train_meshes is not None:
        _check_train_meshes(p, args)
    if args.frame_jitter_deg is not None and not 0 <= args.frame_jitter_deg <= 180:
        p.error(f"--frame-jitter-deg must be in [0, 180], got {args.frame_jitter_deg}")
    if args.fine_damage is not None and not 0 <= args.fine_damage <= 1:
        p.error(f"--fine-damage must be in [0, 1], got {args.fine_damage}")
    if args.extra_damage is not None and not 0 <= args.extra_damage <= 1:
        p.error(f"--extra-damage must be in [0, 1], got {args.extra_damage}")
    if args.damaged_weight is not None and not args.damaged_weight >= 0:
        p.error(f"--damaged-weight must be >= 0, got {args.damaged_weight}")
    if args.learning_rate is not None and not 0 < args.learning_rate < float("inf"):
        p.error(f"--learning-rate must be a positive number, got {args.learning_rate}")
    if args.either_reading is not None and not 0 <= args.either_reading < 90:
        p.error(f"--either-reading must be in [0, 90) degrees, got {args.either_reading}")
    if args.either_reading and args.damaged_weight:
        p.error("--either-reading and --damaged-weight exclude each other")
    return args


def main(argv=None) -> dict:
    from repair_jax.machine import machine_description

    args = parse_args(argv)
    _join_distributed(args)
    overrides = given(
        split=args.split,
        loss=args.loss,
        steps=args.steps,
        batch_size=args.batch_size,
        learning_rate=args.learning_rate,
        graph_layers=args.graph_layers,
        models=tuple(args.models) if args.models else None,
        train_segmentation=args.train_segmentation,
        seed=args.seed,
        init_checkpoint=args.init_checkpoint,
        frame_jitter_deg=args.frame_jitter_deg,
        yaw_hypotheses=args.yaw_hypotheses,
        refine=args.refine,
        snap=args.snap,
        score=args.score,
        facing_prior=args.facing_prior,
        one_motion=args.one_motion,
        variety=args.variety,
        train_objects=args.train_objects,
        points_per_part=args.points_per_part,
        ood_train_objects=args.ood_train_objects,
        coacd_train_objects=args.coacd_train_objects,
        train_meshes=args.train_meshes,
        fine_damage=args.fine_damage,
        damaged_weight=args.damaged_weight,
        either_reading_deg=args.either_reading,
        extra_damage=args.extra_damage,
        part_budget=args.part_budget,
        graph_aggregate=args.graph_aggregate,
        base_steps=args.base_steps,
        coacd_test_objects=args.coacd_test_objects,
        crease_test_objects=args.crease_test_objects,
    )
    config = dataclasses.replace(PRESETS[args.preset], **overrides)
    out = args.out
    command = "python -m experiments.repair " + " ".join(sys.argv[1:] if argv is None else argv)
    results = run(
        config,
        out,
        cache_dir=args.cache,
        progress=not args.no_progress,
        command=command,
        machine=machine_description(),
        checkpoint=args.checkpoint,
    )
    import jax

    if jax.process_index() == 0:  # the process that wrote it
        print(open(f"{out}/results.md").read())
    return results


if __name__ == "__main__":
    main()
