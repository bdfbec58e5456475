"""Repair train-step time: 2 ``jax.distributed`` processes against 1 process, same global batch.

    python -m benchmarks.bench_multiprocess_train                    # batch 64 x 8 parts x 128
    python -m benchmarks.bench_multiprocess_train --batch 8 --repeats 2 --out /tmp/mp

Each configuration runs ``tests/multiprocess_worker.py`` (the part-graph model, the repair loss
and optimizer, synthetic objects; each process builds only its rows of the global batch): it
compiles, trains 2 steps through ``train.fit`` and then times ``--steps`` more steps, batch
already on the devices. Configurations, run back to back in rounds (``--repeats``), the median
step of each round kept:

* ``1 process``: the plain path (``mesh=None``, one CPU device using every core);
* ``1 process, 2 devices``: a mesh over 2 forced host devices in one process;
* ``2 processes``: one device each, gloo all-reduce over a localhost coordinator;
* ``2 processes, 1 thread each``: the same, each process's XLA kept to one thread (``XLA_FLAGS``
  ``--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1``), so the two do not
  oversubscribe the 2 cores.

Prints the machine line and the load average beside every round, and writes
``OUT/bench_multiprocess_train.json`` and ``OUT/train_step.png`` (default OUT:
``docs/scale_out``).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile

import numpy as np

from repair_jax.machine import machine_description

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "tests", "multiprocess_worker.py")
CONFIGS = ("1 process", "1 process, 2 devices", "2 processes", "2 processes, 1 thread each")
ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def load_average() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def run_config(config: str, size_args: list[str], timeout_s: float) -> float:
    """Median seconds per timed step of one configuration (a fresh launch)."""
    with tempfile.TemporaryDirectory() as tmp:
        run = "bench:none:-" if config == "1 process" else "bench:data:-"
        common = [sys.executable, WORKER, "--workdir", tmp, "--out", tmp, f"--run={run}"]
        common += size_args
        if config.startswith("2 processes"):
            port = _free_port()
            argvs = [
                common + ["--processes", "2", "--process-id", str(i), "--port", str(port)]
                for i in range(2)
            ]
            devices = 1
        else:
            argvs, devices = [common], 2 if config == "1 process, 2 devices" else 1
        flags = f"--xla_force_host_platform_device_count={devices}"
        flags += f" {ONE_THREAD}" if config.endswith("1 thread each") else ""
        env = dict(os.environ, XLA_FLAGS=flags)
        procs = [
            subprocess.Popen(
                a, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
            )
            for a in argvs
        ]
        try:
            outs = [p.communicate(timeout=timeout_s)[0] for p in procs]
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        for p, out in zip(procs, outs, strict=True):
            if p.returncode:
                raise RuntimeError(f"{config}: worker failed:\n{out[-3000:]}")
        times = np.load(os.path.join(tmp, "bench.p0.npz"))["times"]
    return float(np.median(times))


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    med = [float(np.median(result["seconds"][c])) for c in CONFIGS]
    fig, ax = plt.subplots(figsize=(6.5, 3.0))
    ax.barh(CONFIGS[::-1], [1e3 * m for m in med[::-1]], color=["C3", "C2", "C1", "C0"])
    for i, m in enumerate(med[::-1]):
        ax.text(
            1e3 * m, i, f" {1e3 * m:.0f} ms, speed-up {med[0] / m:.2f}x", va="center", fontsize=8
        )
    ax.set_xlabel("repair train step, ms (median of rounds)")
    ax.set_xlim(0, 1.6e3 * max(med))
    title = f"global batch {result['batch']} x {result['parts']} parts x {result['points']} points"
    loads = [float(x.split()[0]) for x in result["load"]]
    ax.set_title(f"{title}; 2 cores, load {min(loads):.1f}-{max(loads):.1f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--parts", type=int, default=8)
    p.add_argument("--points", type=int, default=128)
    p.add_argument("--width", type=int, default=64)
    p.add_argument("--steps", type=int, default=10, help="timed steps per launch")
    p.add_argument("--repeats", type=int, default=2, help="rounds over the configurations")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per launch")
    p.add_argument("--out", default=os.path.join(ROOT, "docs", "scale_out"))
    args = p.parse_args(argv)
    size_args = [
        f"--batch={args.batch}",
        f"--parts={args.parts}",
        f"--points={args.points}",
        f"--width={args.width}",
        f"--objects={2 * args.batch}",
        "--steps=2",
        f"--time-steps={args.steps}",
    ]
    print(machine_description())
    result = {
        "batch": args.batch,
        "parts": args.parts,
        "points": args.points,
        "width": args.width,
        "seconds": {c: [] for c in CONFIGS},
        "load": [],
    }
    for r in range(args.repeats):
        for config in CONFIGS:
            seconds = run_config(config, size_args, args.timeout)
            result["seconds"][config].append(seconds)
            result["load"].append(load_average())
            print(
                f"round {r}: {config:22s} {1e3 * seconds:8.1f} ms/step   load {load_average()}",
                flush=True,
            )
    base = np.median(result["seconds"]["1 process"])
    for config in CONFIGS:
        med = np.median(result["seconds"][config])
        print(f"{config:22s} median {1e3 * med:8.1f} ms/step   speed-up {base / med:.2f}x")
    os.makedirs(args.out, exist_ok=True)
    result["machine"] = machine_description()
    with open(os.path.join(args.out, "bench_multiprocess_train.json"), "w") as f:
        json.dump(result, f, indent=1)
    plot(result, os.path.join(args.out, "train_step.png"))


if __name__ == "__main__":
    main()
