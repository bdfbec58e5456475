"""Data parallelism over all local devices with ``jax.sharding``.

A 1D mesh over a ``data`` axis: batches are split along their leading axis, the train state is
replicated, and ``jax.jit`` inserts the gradient all-reduce itself (GSPMD), so the same
``train_step`` runs on one CPU, several forced host devices, or every GPU of a host.

Multi-host: call ``jax.distributed.initialize()`` (coordinator address, process count and id
from the arguments or the cluster's environment) in every process *before* anything else
touches JAX; ``data_mesh()`` then spans ``jax.devices()`` of all processes and each process
feeds its own slice of the global batch (``jax.make_array_from_process_local_data``).

On CPU, test several devices with ``XLA_FLAGS=--xla_force_host_platform_device_count=4``
set before JAX is imported.
"""

from __future__ import annotations

import multiprocessing
import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DATA_AXIS = "data"


def data_mesh(devices=None) -> Mesh:
    """A 1D mesh named ``data`` over ``devices`` (default: all devices of all processes)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (DATA_AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Split the leading (batch) axis across the mesh; other axes stay whole."""
    return NamedSharding(mesh, PartitionSpec(DATA_AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """Every device holds the whole array (parameters, optimizer state, step)."""
    return NamedSharding(mesh, PartitionSpec())


def shard_batch(batch, mesh: Mesh):
    """Place every array leaf of ``batch`` split along its leading axis.

    Raises ``ValueError`` when a leading axis does not divide by the number of devices (pad the
    batch on the host to a multiple of ``mesh.size``).
    """
    n = mesh.size

    def put(x):
        x = np.asarray(x) if not isinstance(x, jax.Array) else x
        if x.ndim == 0 or x.shape[0] % n:
            raise ValueError(
                f"batch leaf with shape {tuple(x.shape)}: leading axis must divide by the "
                f"{n} devices of the data mesh"
            )
        if jax.process_count() > 1:
            return jax.make_array_from_process_local_data(batch_sharding(mesh), x)
        return jax.device_put(x, batch_sharding(mesh))

    return jax.tree_util.tree_map(put, batch)


def replicate(tree, mesh: Mesh):
    """Place every array leaf of ``tree`` on all devices of the mesh."""
    return jax.device_put(tree, replicated(mesh))


def _single_threaded_worker() -> None:
    # One process per core: keep CoACD's (OpenMP) threads from oversubscribing the cores.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def process_map(fn, items, *, workers: int, ordered: bool = True):
    """``fn`` over ``items`` in ``workers`` spawned processes (in this process when ``workers <= 1``
    or there are fewer than 2 items), yielding results as they come: in order when ``ordered``,
    else as each finishes. The one worker pool of the library (dataset builds, test sets,
    classification preparation); each worker runs single-threaded native code
    (``OMP_NUM_THREADS=1``). ``fn`` and the items must be picklable (a module-level function).
    """
    items = list(items)
    if workers <= 1 or len(items) < 2:
        yield from map(fn, items)
        return
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(min(int(workers), len(items)), initializer=_single_threaded_worker) as pool:
        yield from (pool.imap if ordered else pool.imap_unordered)(fn, items)
