"""One process of a (possibly multi-process) repair training run, for tests/test_multiprocess.py
and benchmarks/bench_multiprocess_train.py.

    python tests/multiprocess_worker.py --workdir W --out O --run NAME:MESH:STOP [--run ...]
        [--processes 2 --process-id I --port P] [--steps 4] [--time-steps T] [--fast-compile]

A tiny :class:`~repair_jax.nn.part_graph.PartGraphPose` trained with the repair loss
(:func:`repair_jax.repair.repair_loss`) and the repair experiment's optimizer by
:func:`repair_jax.train.fit` on synthetic segmented objects damaged by
:class:`~repair_jax.repair.DamageSampler`. Row ``i`` of global batch ``k`` is drawn from
``(SEED, k, i)`` only, so every process builds just its own rows
(:func:`repair_jax.parallel.process_rows`) and any process count sees the same global batch.

With ``--processes 2`` the process joins a ``jax.distributed`` run (coordinator on
``localhost:PORT``, gloo CPU collectives, jax's default). Each ``--run`` trains from the same
initial state to ``--steps`` in ``W/NAME`` (resuming from its checkpoints; ``STOP``: stop after
that many steps of this call, ``-``: run to the end) with ``MESH`` ``data`` (a mesh over the
devices of every process) or ``none`` (the plain single-process path, ``mesh=None``), then writes
``O/NAME.p{process}.npz``: the final parameters (``leaf_0``, ...) and the initial ones
(``init_0``, ...), ``step``, ``steps_run`` (steps
taken by this call), the logged losses and, with ``--time-steps``, the seconds of that many more
steps.
"""

from __future__ import annotations

import argparse
import os
import time

SEED = 0


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workdir", required=True, help="each run trains in WORKDIR/NAME")
    p.add_argument("--out", required=True, help="a folder for NAME.p{process}.npz")
    p.add_argument("--run", action="append", required=True, help="NAME:MESH:STOP, repeatable")
    p.add_argument("--processes", type=int, default=1)
    p.add_argument("--process-id", type=int, default=0)
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--steps", type=int, default=4, help="num_steps of every run")
    p.add_argument("--batch", type=int, default=4, help="global batch size")
    p.add_argument("--parts", type=int, default=4)
    p.add_argument("--points", type=int, default=16, help="points per part")
    p.add_argument("--width", type=int, default=16, help="model widths")
    p.add_argument("--objects", type=int, default=6, help="stored objects to sample from")
    p.add_argument("--time-steps", type=int, default=0, help="then time this many more steps")
    p.add_argument("--fast-compile", action="store_true", help="jax_disable_most_optimizations")
    return p.parse_args(argv)


def synthetic_dataset(objects: int, parts: int, points: int):
    """Arrays of :class:`DamageSampler`: ``objects`` objects of ``parts`` box-like parts of
    ``points`` points each (``points [S, P, N, 3]``, masks all True, ``cloud [S, P*N, 3]``)."""
    import numpy as np

    rng = np.random.default_rng([SEED, 1])
    offsets = rng.uniform(-0.5, 0.5, (objects, parts, 1, 3))
    sizes = rng.uniform(0.05, 0.3, (objects, parts, 1, 3))
    pts = (offsets + sizes * rng.uniform(-1, 1, (objects, parts, points, 3))).astype(np.float32)
    ids = np.broadcast_to(np.arange(parts)[None, :, None], (objects, parts, points))
    return {
        "points": pts,
        "point_mask": np.ones((objects, parts, points), bool),
        "part_mask": np.ones((objects, parts), bool),
        "part_gt_ids": ids,
        "cloud": pts.reshape(objects, -1, 3),
        "cloud_gt_ids": ids.reshape(objects, -1),
    }


def row_batch_fn(sampler, rows: slice):
    """``batch_fn(k)``: rows ``rows`` of global batch ``k``; row ``i`` from ``(SEED, k, i)``."""
    import numpy as np

    from repair_jax.repair.prepare import stack

    def batch_fn(step: int):
        examples = []
        for i in range(rows.start, rows.stop):
            rng = np.random.default_rng([SEED, int(step), i])
            examples.append(sampler.example(int(rng.integers(sampler.size)), rng))
        return stack(examples)

    return batch_fn


def parse_run(text: str) -> tuple[str, bool, int | None]:
    """``NAME:MESH:STOP`` (``MESH`` is ``data`` or ``none``, ``STOP`` a step count or ``-``)."""
    name, mesh, stop = text.split(":")
    if mesh not in ("data", "none"):
        raise ValueError(f"--run {text}: MESH must be 'data' or 'none'")
    return name, mesh == "data", None if stop == "-" else int(stop)


def start_jax(args):
    """Compile settings, and ``jax.distributed`` on the localhost coordinator for several
    processes (the flags of :func:`parse_args`); returns the ``jax`` module."""
    import jax

    jax.config.update("jax_disable_most_optimizations", args.fast_compile)
    if args.processes > 1:
        jax.distributed.initialize(
            coordinator_address=f"localhost:{args.port}",
            num_processes=args.processes,
            process_id=args.process_id,
            initialization_timeout=120,
        )
    return jax


def main(argv=None) -> None:
    args = parse_args(argv)
    jax = start_jax(args)
    import numpy as np

    from repair_jax import parallel, repair, train
    from repair_jax.data.damage import DamageConfig
    from repair_jax.nn.part_graph import PartGraphPose

    arrays = synthetic_dataset(args.objects, args.parts, args.points)
    sampler = repair.DamageSampler(arrays, args.batch, SEED, DamageConfig(), extra_damage=0.5)
    w = args.width
    model = PartGraphPose(feature_dim=w, backbone=(w,), node_dim=w, hidden=(w,), graph_layers=1)
    example = row_batch_fn(sampler, slice(0, 1))(0)  # the same in every process
    init = jax.jit(model.init)(jax.random.key(SEED), *repair.model_inputs(example))
    opt = train.make_optimizer(
        1e-3, schedule="warmup_cosine", total_steps=args.steps, warmup_steps=1, clip_norm=1.0
    )  # the repair experiment's optimizer
    step = train.make_train_step(model, repair.repair_loss("chamfer", object_weight=0.5), opt)
    rng = jax.random.key(SEED)
    for name, use_mesh, stop_after in map(parse_run, args.run):
        if args.processes > 1 and not use_mesh:
            raise ValueError(f"run {name}: several processes train on a mesh only")
        mesh = parallel.data_mesh() if use_mesh else None
        rows = slice(0, args.batch) if mesh is None else parallel.process_rows(args.batch, mesh)
        batch_fn = row_batch_fn(sampler, rows)
        calls = []

        def counted_step(state, batch, rng, calls=calls):
            calls.append(1)
            return step(state, batch, rng)

        state, history = train.fit(
            train_step=counted_step,
            state=train.create_train_state(jax.tree.map(jax.numpy.copy, init), opt),
            batch_fn=batch_fn,
            rng=rng,
            num_steps=args.steps,
            workdir=os.path.join(args.workdir, name),
            checkpoint_every=2,
            log_every=1,
            progress=False,
            mesh=mesh,
            config={"steps": args.steps, "batch": args.batch},
            stop_after=stop_after,
        )
        state, times = time_steps(step, state, batch_fn, rng, mesh, args.time_steps)
        leaves = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(state.params))}
        leaves.update({f"init_{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(init))})
        np.savez(
            os.path.join(args.out, f"{name}.p{jax.process_index()}.npz"),
            step=int(state.step),
            steps_run=len(calls),
            losses=np.asarray([r["loss"] for r in history if r["kind"] == "train"]),
            times=np.asarray(times),
            **leaves,
        )
    if args.processes > 1:
        jax.distributed.shutdown()


def time_steps(step, state, batch_fn, rng, mesh, count: int):
    """``(state, seconds of each step)`` after ``count`` more steps (compiled, batch on the
    devices); ``state`` is donated."""
    import jax

    from repair_jax import parallel

    times = []
    rng = rng if mesh is None else parallel.replicate(rng, mesh)
    for k in range(count):
        batch = batch_fn(k) if mesh is None else parallel.shard_batch(batch_fn(k), mesh)
        jax.block_until_ready(batch)
        t0 = time.perf_counter()
        state, _ = step(state, batch, rng)
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    return state, times


if __name__ == "__main__":
    main()
