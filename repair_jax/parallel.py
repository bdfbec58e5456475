"""Data parallelism over all local devices with ``jax.sharding``.

A 1D mesh over a ``data`` axis: batches are split along their leading axis, the train state is
replicated, and ``jax.jit`` inserts the gradient all-reduce itself (GSPMD), so the same
``train_step`` runs on one CPU, several forced host devices, or every GPU of a host.

Multi-process (several hosts, or several processes on one host): call
``jax.distributed.initialize()`` (coordinator address, process count and id from the arguments
or the cluster's environment) in every process *before* anything else touches JAX;
``data_mesh()`` then spans ``jax.devices()`` of all processes. Each process builds only its own
rows of the global batch (:func:`process_rows`), :func:`shard_batch` assembles them into one
global array (``jax.make_array_from_process_local_data``) and :func:`replicate` places the same
host values (the train state, which every process initialises from the same seed) on every
device. ``tests/test_multiprocess.py`` runs two processes on one machine with CPU collectives
(gloo, jax's default).

On CPU, test several devices with ``XLA_FLAGS=--xla_force_host_platform_device_count=4``
set before JAX is imported.

JAX is imported by the functions that use it, not by this module: :func:`process_map` (the
worker pool of dataset builds) must not cost a build process JAX's import (about 3.5 of the
5 CPU seconds a build process spends starting on the 2-core machine).
"""

from __future__ import annotations

import multiprocessing
import os
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from jax.sharding import Mesh, NamedSharding

DATA_AXIS = "data"


def data_mesh(devices=None) -> Mesh:
    """A 1D mesh named ``data`` over ``devices`` (default: all devices of all processes)."""
    import jax
    from jax.sharding import Mesh

    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (DATA_AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Split the leading (batch) axis across the mesh; other axes stay whole."""
    from jax.sharding import NamedSharding, PartitionSpec

    return NamedSharding(mesh, PartitionSpec(DATA_AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """Every device holds the whole array (parameters, optimizer state, step)."""
    from jax.sharding import NamedSharding, PartitionSpec

    return NamedSharding(mesh, PartitionSpec())


def _local_positions(mesh: Mesh) -> list[int]:
    """Positions in the flattened mesh of this process's devices."""
    import jax

    return [i for i, d in enumerate(mesh.devices.flat) if d.process_index == jax.process_index()]


def process_rows(global_batch_size: int, mesh: Mesh) -> slice:
    """The rows ``[start, stop)`` of a ``[global_batch_size, ...]`` batch that this process
    builds and feeds: the rows that :func:`batch_sharding` places on its devices. One process:
    every row.

    Raises ``ValueError`` when the batch does not divide by ``mesh.size`` or this process's
    devices are not contiguous in the mesh (build the mesh over ``jax.devices()``, which lists
    the devices process by process).
    """
    import jax

    if global_batch_size % mesh.size:
        raise ValueError(
            f"global batch of {global_batch_size} rows does not divide by the {mesh.size} "
            f"devices of the data mesh"
        )
    per_device = global_batch_size // mesh.size
    mine = _local_positions(mesh)
    if not mine or mine != list(range(mine[0], mine[0] + len(mine))):
        raise ValueError(f"process {jax.process_index()} holds mesh positions {mine}: not one run")
    return slice(mine[0] * per_device, (mine[-1] + 1) * per_device)


def process_batch_fn(batch_fn, global_batch_size: int, mesh: Mesh):
    """``k -> this process's rows`` (:func:`process_rows`) of ``batch_fn(k)``, a whole global
    batch (every leaf ``[global_batch_size, ...]``): for a ``batch_fn`` that cannot build
    single rows, at the cost of every process building the whole batch."""
    import jax

    rows = process_rows(global_batch_size, mesh)
    return lambda k: jax.tree_util.tree_map(lambda x: np.asarray(x)[rows], batch_fn(k))


def shard_batch(batch, mesh: Mesh):
    """Place every array leaf of ``batch`` split along its leading axis.

    One process: ``batch`` is the whole batch. Several processes: ``batch`` holds this
    process's rows only (:func:`process_rows`, ``[global_batch_size / process_count, ...]``
    when every process has as many devices) and the result is the global array.

    Raises ``ValueError`` when a leading axis does not divide by the number of this process's
    devices in the mesh (pad the batch on the host to a multiple of ``mesh.size``).
    """
    import jax

    n = len(_local_positions(mesh))
    sharding = batch_sharding(mesh)

    def put(x):
        x = np.asarray(x) if not isinstance(x, jax.Array) else x
        if x.ndim == 0 or n == 0 or x.shape[0] % n:
            raise ValueError(
                f"batch leaf with shape {tuple(x.shape)}: leading axis must divide by the "
                f"{n} devices of the data mesh in process {jax.process_index()}"
            )
        if jax.process_count() > 1:
            return jax.make_array_from_process_local_data(sharding, np.asarray(x))
        return jax.device_put(x, sharding)

    return jax.tree_util.tree_map(put, batch)


def replicate(tree, mesh: Mesh):
    """Place every array leaf of ``tree`` on all devices of the mesh.

    Several processes: every process must pass the same values (nothing checks it); leaves
    are copied through the host (PRNG keys through their key data).
    """
    import jax

    sharding = replicated(mesh)
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)

    def put(x):
        if isinstance(x, jax.Array) and x.sharding == sharding:
            return x
        if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            data = jax.device_put(np.asarray(jax.random.key_data(x)), sharding)
            return jax.random.wrap_key_data(data, impl=jax.random.key_impl(x))
        return jax.device_put(np.asarray(x), sharding)

    return jax.tree_util.tree_map(put, tree)


def _single_threaded_worker() -> None:
    # One process per core: keep CoACD's (OpenMP) threads from oversubscribing the cores.
    os.environ.setdefault("OMP_NUM_THREADS", "1")


class WorkerPool:
    """``workers`` spawned single-threaded processes kept between calls (the processes of
    :func:`process_map`, started once): ``pool.map(fn, items)`` yields ``fn(item)`` in order
    (``ordered=False``: as each finishes); ``workers <= 1`` or fewer than 2 items: in this
    process. For callers that map many times (``Classifier.predict(objects, pool=pool)``), where
    starting processes per call would cost more than the work. Close it (or use ``with``) to end
    the processes. ``fn`` and the items must be picklable (a module-level function)."""

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._pool = None
        if self.workers > 1:
            ctx = multiprocessing.get_context("spawn")
            self._pool = ctx.Pool(self.workers, initializer=_single_threaded_worker)

    def map(self, fn, items, *, ordered: bool = True):
        items = list(items)
        if self._pool is None or len(items) < 2:
            return map(fn, items)
        return (self._pool.imap if ordered else self._pool.imap_unordered)(fn, items)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def process_map(fn, items, *, workers: int, ordered: bool = True):
    """``fn`` over ``items`` in ``workers`` spawned processes (in this process when ``workers <= 1``
    or there are fewer than 2 items), yielding results as they come: in order when ``ordered``,
    else as each finishes. The one worker pool of the library (dataset builds, test sets,
    classification preparation), started for this call (:class:`WorkerPool` keeps one); each
    worker runs single-threaded native code (``OMP_NUM_THREADS=1``). ``fn`` and the items must be
    picklable (a module-level function).
    """
    items = list(items)
    with WorkerPool(min(int(workers), len(items))) as pool:
        yield from pool.map(fn, items, ordered=ordered)
