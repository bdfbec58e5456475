"""Classifier throughput: objects per second at 1, 8 and 64 objects per call, with and without
segmentation.

    python -m benchmarks.bench_classifier            # the shipped default classifier
    python -m benchmarks.bench_classifier --quick    # 1 and 8 objects per call
    python -m benchmarks.bench_classifier --pool processes --workers 2   # preparation in a pool

Inputs (a mix of procedural chairs, tables and mugs, 1-6 extra parts):

* ``parts``: ``PartedObject`` with their parts (no segmentation): sampling, VFH, contacts, network;
* ``cloud``: ``(points [2048, 3], part_ids)`` clouds, already segmented: normals estimated;
* ``one mesh``: each object as one ``trimesh.Trimesh``, segmented by the recommended backend
  (``crease``) before the rest.

``Classifier.predict(objects)`` with ``batch_size`` = objects per call (one jitted chunk); the
first call (compilation) is left out, the figure is the best of ``--repeats`` calls. Host-side
preparation (sampling, VFH, contacts: ``part_features.prepared_graph`` per object) is numpy in this
process with ``--pool none`` (one core), in ``--workers`` threads with ``--pool threads`` (numpy
and the k-d trees release the GIL only part of the time), or in ``--workers`` processes of a
persistent ``repair_jax.parallel.WorkerPool`` with ``--pool processes`` (started before the
timing, as a long-lived application would keep it). The network is one XLA call per chunk,
dispatched as soon as a chunk's graphs are there.

``cpu ms/object``: the process's CPU time (all its threads, ``time.process_time``) per object of
the fastest call: on a machine shared with other jobs, the wall-clock rate is the share of the
cores this process got, and the CPU time is what the work costs (``2 cores x 1000 / cpu ms``
objects/s bounds what two cores could do with the preparation spread over them). With
``--pool processes`` it is this process's share only (the network, the results, the pickling);
the workers' CPU time is not in it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from benchmarks.roofline import machine_description
from repair_jax import parallel
from repair_jax.classify.classifier import Classifier
from repair_jax.data.sampling import sample_surface_points
from repair_jax.data.shapes import generate_many


def make_inputs(n: int) -> dict[str, list]:
    objs = []
    for ci, label in enumerate(("chair", "table", "mug")):
        objs += generate_many(label, (n + 2) // 3, 7100 + ci, ood=True)
    objs = objs[:n]
    clouds = [sample_surface_points(o, 2048, i) for i, o in enumerate(objs)]
    return {
        "parts": objs,
        "cloud": [(p, ids) for p, ids in clouds],
        "one mesh": [o.combined() for o in objs],
    }


def open_pool(kind: str, workers: int):
    """A context manager giving the ``pool`` of ``Classifier.predict`` (None for ``"none"``)."""
    if kind == "none":
        return contextlib.nullcontext(None)
    if kind == "threads":
        return ThreadPoolExecutor(workers)
    if not hasattr(parallel, "WorkerPool"):
        raise SystemExit("--pool processes needs repair_jax.parallel.WorkerPool (persistent)")
    return parallel.WorkerPool(workers)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--checkpoint", default=None, help="folder or shipped name (default)")
    parser.add_argument("--pool", choices=("none", "threads", "processes"), default="none")
    parser.add_argument("--workers", type=int, default=2, help="threads or processes of --pool")
    parser.add_argument("--inputs", default="parts,cloud,one mesh", help="comma-separated kinds")
    args = parser.parse_args(argv)
    print("machine:", machine_description())
    print(f"pool: {args.pool}" + ("" if args.pool == "none" else f", {args.workers} workers"))
    print(f"load average (1, 5, 15 min): {os.getloadavg()}")
    sizes = (1, 8) if args.quick else (1, 8, 64)
    inputs = make_inputs(max(sizes))
    print(
        f"{'input':>9} {'objects/call':>12} {'first call s':>13} {'best s/call':>12} "
        f"{'objects/s':>10} {'cpu ms/object':>14}"
    )
    kinds = [k.strip() for k in args.inputs.split(",")]
    with open_pool(args.pool, args.workers) as pool:
        for kind in kinds:
            for n in sizes:
                print(time_predict(kind, inputs[kind][:n], pool, args), flush=True)
    print(f"load average after (1, 5, 15 min): {os.getloadavg()}")


def time_predict(kind: str, objs: list, pool, args) -> str:
    """One row: the first call (compilation, the pool's imports), then the best of the repeats."""
    n = len(objs)
    clf = Classifier.from_pretrained(args.checkpoint, batch_size=n)
    t = time.perf_counter()
    clf.predict(objs, pool=pool)
    first = time.perf_counter() - t
    best, cpu = np.inf, np.inf
    for r in range(args.repeats):
        t, c = time.perf_counter(), time.process_time()
        clf.predict(objs, seed=r + 1, pool=pool)
        wall = time.perf_counter() - t
        if wall < best:
            best, cpu = wall, time.process_time() - c
    return (
        f"{kind:>9} {n:>12} {first:>13.2f} {best:>12.3f} {n / best:>10.1f} {1e3 * cpu / n:>14.1f}"
    )


if __name__ == "__main__":
    main()
