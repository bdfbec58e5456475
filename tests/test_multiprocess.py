"""Two processes on one machine (``jax.distributed``, a localhost coordinator, gloo CPU
collectives) train the repair model data-parallel through ``train.fit(..., mesh=...)``: the
same parameters as one process with the same global batch, checkpoints written once, and a
stop-and-restart of both processes ends equal to an uninterrupted run.

The processes run ``tests/multiprocess_worker.py`` (a tiny PartGraphPose, the repair loss and
optimizer, a global batch of 4 objects x 4 parts x 16 points, 4 steps) in three launches,
mostly compiling (the whole module: 88 s at load 1-2 on the 2-core machine, about 4 min at
load 8): (A) two processes train ``full`` (4 steps) and ``killed`` (stopped after 2);
beside it (R) one process with 2 forced host devices trains ``plain`` (``mesh=None``, on one
device) and ``mesh2`` (a mesh over its 2 devices); then (B) two fresh processes resume
``killed`` to 4 steps.
"""

import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "tests", "multiprocess_worker.py")
STEPS, BATCH, PARTS, POINTS = 4, 4, 4, 16  # the worker's defaults
LAUNCH_TIMEOUT_S = 420  # one launch takes about 90 s at load 8 on 2 cores


def test_one_process_builds_every_row():
    # In one process every row is this process's; several processes: see the slow tests (the
    # worker builds rows parallel.process_rows(...) and matches the one-process run).
    from repair_jax import parallel

    mesh = parallel.data_mesh()
    assert parallel.process_rows(6, mesh) == slice(0, 6)
    whole = {"x": np.arange(12).reshape(6, 2)}
    rows = parallel.process_batch_fn(lambda k: whole, 6, mesh)(3)
    np.testing.assert_array_equal(rows["x"], whole["x"])


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def start(args: list[str], devices: int, log_path: str, worker: str = WORKER) -> subprocess.Popen:
    """Start ``worker`` (a script taking ``multiprocess_worker``'s flags) with ``args`` on
    ``devices`` forced host devices, its output in ``log_path``."""
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAX_PLATFORMS"] = "cpu"
    with open(log_path, "w") as log:
        cmd = [sys.executable, worker, "--fast-compile", *args]
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)


def wait_all(procs: dict[str, subprocess.Popen], logs: dict[str, str]) -> None:
    """Wait for every process (one shared deadline); on a failure or the deadline kill the
    others and fail with the end of each log."""
    deadline = time.monotonic() + LAUNCH_TIMEOUT_S
    failed = None
    while any(p.poll() is None for p in procs.values()) and failed is None:
        failed = next((n for n, p in procs.items() if p.poll() not in (None, 0)), None)
        if time.monotonic() > deadline:
            failed = "timeout"
        time.sleep(0.5)
    failed = failed or next((n for n, p in procs.items() if p.returncode != 0), None)
    for p in procs.values():
        if p.poll() is None:
            p.kill()
            p.wait(30)
    if failed is not None:
        tails = {n: open(path).read()[-2000:] for n, path in logs.items()}
        report = "\n".join(f"--- {n}\n{t}" for n, t in tails.items())
        pytest.fail(f"worker failure ({failed}):\n{report}")


def two_processes(root: str, runs: list[str], tag: str, worker: str = WORKER) -> tuple[dict, dict]:
    """Start the 2 processes of one ``jax.distributed`` run (a free localhost port)."""
    port = free_port()
    procs, logs = {}, {}
    for i in range(2):
        logs[f"{tag}{i}"] = os.path.join(root, f"{tag}.p{i}.log")
        args = ["--processes", "2", "--process-id", str(i), "--port", str(port)]
        args += ["--workdir", root, "--out", root] + [f"--run={r}" for r in runs]
        procs[f"{tag}{i}"] = start(args, 1, logs[f"{tag}{i}"], worker)
    return procs, logs


@pytest.fixture(scope="module")  # used by the slow tests only
def results(tmp_path_factory):
    """``{name: [npz of process 0, npz of process 1 (2-process runs)]}`` and the root folder."""
    root = str(tmp_path_factory.mktemp("multiprocess"))
    procs, logs = two_processes(root, ["full:data:-", "killed:data:2"], "A")
    logs["R"] = os.path.join(root, "R.log")
    one = ["--workdir", root, "--out", root, "--run=plain:none:-", "--run=mesh2:data:-"]
    procs["R"] = start(one, 2, logs["R"])
    wait_all(procs, logs)
    stopped = {i: dict(np.load(os.path.join(root, f"killed.p{i}.npz"))) for i in range(2)}
    wait_all(*two_processes(root, ["killed:data:-"], "B"))
    out = {"stopped": [stopped[0], stopped[1]]}
    for name, count in [("full", 2), ("killed", 2), ("plain", 1), ("mesh2", 1)]:
        out[name] = [dict(np.load(os.path.join(root, f"{name}.p{i}.npz"))) for i in range(count)]
    return out, root


def leaves(run: dict, prefix: str = "leaf_") -> list[np.ndarray]:
    keys = sorted((k for k in run if k.startswith(prefix)), key=lambda k: int(k.split("_")[1]))
    return [run[k] for k in keys]


def assert_same_params(a: dict, b: dict) -> None:
    for x, y in zip(leaves(a), leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def plain_atols(reference: list[np.ndarray], steps: int, rows: int, lr: float) -> list[float]:
    """Per-leaf absolute tolerances between the parameters of a data-parallel run (a mesh) and
    of the plain path (``mesh=None``, one device) after ``steps`` Adam steps (learning rate
    ``lr``, gradients clipped) on batches of ``rows`` = B*P*N point rows; ``reference``: the
    plain run's final leaves.

    The only difference is the order of the float32 sums over the batch (the loss mean and
    the weight-gradient contractions over the R rows). Two summation orders of R terms differ
    by at most 2*R*u*sum|terms| (u = 2^-24): a relative gradient error delta = 2*R*u, times a
    cancellation margin C = 10 (sum|terms| / |sum| for the gradient elements that matter).
    Clipping rescales and Adam normalises (|m_hat / sqrt(v_hat)| <= 1 for these first
    steps), so each step's update changes by at most 2*C*delta*lr relative, plus one rounding
    of p + update (one spacing of the leaf's largest value) per step. Adam would turn a
    gradient element within its rounding error of 0 into up to 2*lr; none is here (measured:
    at most 3e-8).
    """
    delta = 2 * rows * 2.0**-24
    return [
        steps * np.spacing(np.abs(leaf).max()) + steps * lr * 2 * 10 * delta for leaf in reference
    ]


def assert_within_plain_atols(final: dict, plain: dict) -> None:
    """``final``'s leaves within :func:`plain_atols` of the plain run ``plain`` (the shared
    ``STEPS``, ``BATCH * PARTS * POINTS`` rows, learning rate 1e-3), and the bound far below what
    training moved the plain run's leaves (so a wrong batch split would show)."""
    atols = plain_atols(leaves(plain), STEPS, BATCH * PARTS * POINTS, 1e-3)
    for got, reference, atol in zip(leaves(final), leaves(plain), atols, strict=True):
        np.testing.assert_allclose(got, reference, rtol=0, atol=atol)
    moved = [
        np.abs(a - b).max() for a, b in zip(leaves(plain), leaves(plain, "init_"), strict=True)
    ]
    assert max(moved) > 100 * max(atols), (max(moved), max(atols))


@pytest.mark.slow  # three launches of worker processes, each compiling the repair step
def test_two_processes_equal_one_process_with_the_same_global_batch(results):
    runs, _ = results
    full0, full1 = runs["full"]
    assert int(full0["step"]) == int(full1["step"]) == STEPS
    # Every process ends with the same replicated parameters.
    assert_same_params(full0, full1)
    # Bit for bit equal to one process training on a mesh of 2 (forced host) devices: the
    # per-device program and rows are the same, and the gradient all-reduce of 2 parties is
    # one float addition per element, which is commutative, so its order cannot matter.
    assert_same_params(full0, runs["mesh2"][0])
    np.testing.assert_array_equal(full0["losses"], runs["mesh2"][0]["losses"])

    # Against the plain path (mesh=None, one device): within a derived bound (plain_atols).
    plain = runs["plain"][0]
    assert_within_plain_atols(full0, plain)  # the bound is far below what training moves
    # Loss: a mean of B*P per-part terms in another order (rtol 2*B*P*u = 1.9e-6 per step;
    # the parameters entering later steps differ by the bound above, far smaller in effect).
    np.testing.assert_allclose(full0["losses"], plain["losses"], rtol=1e-5)


@pytest.mark.slow
def test_stop_and_restart_of_both_processes_equals_an_uninterrupted_run(results):
    runs, root = results
    for stopped in runs["stopped"]:
        assert int(stopped["step"]) == 2 and int(stopped["steps_run"]) == 2
    for i, resumed in enumerate(runs["killed"]):
        # Fresh processes: each restored step 2 from the one checkpoint and ran 2 more steps.
        assert int(resumed["step"]) == STEPS and int(resumed["steps_run"]) == STEPS - 2, i
        assert_same_params(resumed, runs["full"][0])
    np.testing.assert_array_equal(runs["killed"][0]["losses"], runs["full"][0]["losses"])
    for name in ("full", "killed"):
        workdir = os.path.join(root, name)
        # One checkpoint per saved step (checkpoint_every=2, keep=2), one metrics row per step
        # (written by process 0 only, across the restart), one config.
        assert sorted(os.listdir(os.path.join(workdir, "checkpoints"))) == ["2", "4"]
        with open(os.path.join(workdir, "metrics.jsonl")) as f:
            rows = [json.loads(line) for line in f if line.strip()]
        assert [r["step"] for r in rows] == list(range(1, STEPS + 1)), rows
        with open(os.path.join(workdir, "config.json")) as f:
            assert json.load(f) == {"steps": STEPS, "batch": BATCH}
