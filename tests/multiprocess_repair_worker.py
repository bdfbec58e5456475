"""One process of a (possibly multi-process) training run of the repair experiment
(:func:`experiments.repair.run.train_model`), for tests/test_multiprocess_repair.py.

    python tests/multiprocess_repair_worker.py --workdir W --out O --run NAME:MESH:- [--run ...]
        [--processes 2 --process-id I --port P] [--steps 4] [--fast-compile]

The flags are those of ``tests/multiprocess_worker.py`` (``STOP`` must be ``-``), and so is the
data: its synthetic box-part objects, damaged by the experiment's own
:class:`~repair_jax.repair.DamageSampler`. The experiment's config is shrunk to the worker's
sizes (a global batch of ``--batch`` objects x ``--parts`` parts x ``--points`` points, widths
``--width``, one graph layer). ``MESH``: ``data`` trains on a mesh over every device
(``train_model``'s default under ``jax.distributed``, given explicitly in one process),
``none`` on one device (``mesh=None``). Each run trains ``graph`` in ``W/NAME`` and writes
``O/NAME.p{process}.npz``: the final parameters (``leaf_0``, ...), the initial ones (``init_0``,
...), the logged train losses and the last evaluation's ``cd_after`` (every step).
"""

from __future__ import annotations

import os
import sys

from multiprocess_worker import SEED, parse_args, parse_run, start_jax, synthetic_dataset

# Run as a script: its folder (tests/) is on the path, the repository root (experiments/) not.
sys.path.insert(1, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def tiny_config(args):
    """The repair experiment's config at the worker's sizes."""
    from experiments.repair.run import RepairConfig

    w = args.width
    return RepairConfig(
        steps=args.steps,
        batch_size=args.batch,
        warmup_steps=1,
        num_points=args.parts * args.points,
        max_parts=args.parts,
        points_per_part=args.points,
        feature_dim=w,
        backbone=(w,),
        node_dim=w,
        graph_layers=1,
        hidden=(w,),
        checkpoint_every=2,
        seed=SEED,
    )


def main(argv=None) -> None:
    args = parse_args(argv)
    jax = start_jax(args)
    import numpy as np

    from experiments.repair.run import model_spec, train_model
    from repair_jax import parallel, repair
    from repair_jax.checkpoint import build_model

    config = tiny_config(args)
    arrays = synthetic_dataset(args.objects, args.parts, args.points)
    # Held-out damages of the same objects (another seed) for train_model's evaluation.
    damage, budgets = config.damage, config.budgets
    eval_batch = repair.DamageSampler(arrays, args.batch, SEED + 1, damage, budgets)(0)
    # train_model's initialisation, for the tests' "training moved the parameters" check.
    sampler = repair.DamageSampler(arrays, args.batch, SEED, damage, budgets)
    init = build_model(model_spec(config, "graph")).init(
        jax.random.key(config.seed), *repair.model_inputs(sampler(0))
    )
    for name, use_mesh, stop_after in map(parse_run, args.run):
        if stop_after is not None:
            raise ValueError(f"run {name}: train_model runs to the end (STOP must be '-')")
        # Several processes: train_model's own default, the mesh over every device.
        mesh = parallel.data_mesh() if use_mesh and jax.process_count() == 1 else None
        _, params, history = train_model(
            config,
            "graph",
            arrays,
            os.path.join(args.workdir, name),
            eval_batch=eval_batch,
            progress=False,
            mesh=mesh,
        )
        leaves = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(params))}
        leaves.update({f"init_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(init))})
        final_eval = [r for r in history if r["kind"] == "eval"][-1]
        np.savez(
            os.path.join(args.out, f"{name}.p{jax.process_index()}.npz"),
            losses=np.asarray([r["loss"] for r in history if r["kind"] == "train"]),
            cd_after=final_eval["cd_after"],
            **leaves,
        )
    if args.processes > 1:
        jax.distributed.shutdown()


if __name__ == "__main__":
    main()
