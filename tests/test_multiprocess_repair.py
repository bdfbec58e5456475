"""The repair experiment's training (:func:`experiments.repair.run.train_model`) in two
``jax.distributed`` processes on one machine: each process builds only its rows of every global
batch (``DamageSampler(k, rows)``), and the run ends with the parameters of one process on the
same global batch.

Two launches at once (the launchers of tests/test_multiprocess.py, the worker
``tests/multiprocess_repair_worker.py``: 4 objects x 4 parts x 16 points, 4 steps, mostly
compiling): (A) two processes train ``two`` (train_model's default mesh over both); (R) one
process with 2 forced host devices trains ``plain`` (``mesh=None``, one device) and ``mesh2``
(a mesh over its 2 devices).
"""

import os

import numpy as np
import pytest

from tests.test_multiprocess import (
    ROOT,
    assert_same_params,
    assert_within_plain_atols,
    start,
    two_processes,
    wait_all,
)

WORKER = os.path.join(ROOT, "tests", "multiprocess_repair_worker.py")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict:
    """``{name: [npz of process 0, npz of process 1 (the 2-process run)]}``."""
    root = str(tmp_path_factory.mktemp("multiprocess_repair"))
    procs, logs = two_processes(root, ["two:data:-"], "A", WORKER)
    logs["R"] = os.path.join(root, "R.log")
    one = ["--workdir", root, "--out", root, "--run=plain:none:-", "--run=mesh2:data:-"]
    procs["R"] = start(one, 2, logs["R"], WORKER)
    wait_all(procs, logs)
    counts = {"two": 2, "plain": 1, "mesh2": 1}
    return {
        name: [dict(np.load(os.path.join(root, f"{name}.p{i}.npz"))) for i in range(count)]
        for name, count in counts.items()
    }


@pytest.mark.slow  # two launches of worker processes, each compiling the repair step
def test_two_processes_train_the_repair_model_of_one_process(runs):
    two0, two1 = runs["two"]
    assert_same_params(two0, two1)  # one replicated model
    np.testing.assert_array_equal(two0["cd_after"], two1["cd_after"])
    # Bit for bit one process on 2 devices: the same rows on each device (process i's rows
    # are rows i*B/2 .. (i+1)*B/2 of the one-process batch), so the same per-device program;
    # the all-reduce of 2 parties is one (commutative) addition per element.
    mesh2 = runs["mesh2"][0]
    assert_same_params(two0, mesh2)
    np.testing.assert_array_equal(two0["losses"], mesh2["losses"])
    np.testing.assert_array_equal(two0["cd_after"], mesh2["cd_after"])
    # Against one device (mesh=None): only the order of the float32 sums over the batch
    # differs, within the bound derived in tests/test_multiprocess.plain_atols (the same
    # optimizer, learning rate 1e-3 and clipping as train_model's).
    plain = runs["plain"][0]
    assert_within_plain_atols(two0, plain)  # and the bound can fail
    # The loss and the evaluation: means over the batch in another order (relative error of
    # order B*P*N*u = 1.5e-5 at most per sum, far below 1e-4), of parameters within the bound.
    np.testing.assert_allclose(two0["losses"], plain["losses"], rtol=1e-4)
    np.testing.assert_allclose(two0["cd_after"], plain["cd_after"], rtol=1e-4)
