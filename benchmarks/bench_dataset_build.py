"""Dataset build over processes (issue 16): 2 processes x 1 worker against 1 process x 1 worker.

    python -m benchmarks.bench_dataset_build --count 20 --repeats 3   # ~8 min on 2 idle cores
    python -m benchmarks.bench_dataset_build --count 6 --repeats 1 --kinds claimed   # shorter

Every run is a fresh build (split ``all``, CoACD segmentation) into an empty cache by
``python -m repair_jax.data.shards build`` subprocesses, each with ``OMP_NUM_THREADS=1``, timed
end to end (interpreter start and library import included, as a user pays them):

* ``1 process``: one process, ``--workers 1`` (the baseline);
* ``2 static``: ``--shard 0/2`` and ``--shard 1/2`` at once, ``--workers 1`` each (part ``i``
  builds the shard files ``j % 2 == i``), then ``repair_jax.data.shards.merge_dataset`` in this
  process (timed with them);
* ``2 claimed``: the same with ``--claim``: each part claims the next unbuilt shard file in the
  shared cache folder, so neither idles while the other has several left;
* ``pool``: for reference, one process with the existing worker pool, ``--workers 2``.

The runs of a repeat go back to back, so load from elsewhere falls on all of them; the load
average (``/proc/loadavg``, 1 minute) is printed beside every run. The speed-up is the
baseline's wall seconds over a run's, per repeat; the median over repeats is the figure. Beside
it, the critical CPU seconds (the busiest process's user + system time, plus the merge) and the
baseline's CPU seconds over them: the speed-up on cores that nothing else uses, which a loaded
machine's wall clock cannot show. For 2-process runs each part's CPU seconds and the second at
which it ended are printed too (a part that ends early idles). The CPU seconds of starting the
interpreter and importing the library, paid once by every process, are measured first: with
``S`` of them and ``T`` of building, 2 processes can be at most ``(S + T) / (S + T / 2)``
faster. Each sharded build is checked to give the baseline's files byte for byte. Target:
2 processes >= 1.8x on 2 cores.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from repair_jax.data import shards
from repair_jax.machine import machine_description


def load_average() -> str:
    try:
        with open("/proc/loadavg") as f:
            return f.read().split()[0]
    except OSError:
        return "n/a"


def build_command(count: int, shard_size: int, cache: str, workers: int) -> list[str]:
    return [
        sys.executable,
        "-m",
        "repair_jax.data.shards",
        "build",
        *("--split", "all", "--count", str(count), "--segmentation", "coacd"),
        *("--num-points", "2048", "--points-per-part", "256", "--adjacency", "contact"),
        *("--shard-size", str(shard_size), "--cache", cache, "--workers", str(workers)),
        "--no-progress",
    ]


def run_together(commands: list[list[str]], timeout_s: float):
    """Start the commands at once; ``(stdout, CPU seconds, end seconds)`` of each: its user +
    system time (with the children it waited for) and when it ended, from the start. Each
    must exit 0; all are killed after ``timeout_s``."""
    env = dict(os.environ, OMP_NUM_THREADS="1", JAX_PLATFORMS="cpu")
    start = time.perf_counter()
    procs = [subprocess.Popen(c, env=env, stdout=subprocess.PIPE, text=True) for c in commands]
    by_pid = {proc.pid: k for k, proc in enumerate(procs)}
    timer = threading.Timer(timeout_s, _kill, (procs,))
    timer.start()
    cpu, ends = [0.0] * len(procs), [0.0] * len(procs)
    try:
        for _ in procs:  # the one-line outputs fit the pipes: read them after the exits
            pid, status, usage = os.wait4(-1, 0)  # Popen's wait has no rusage
            k = by_pid[pid]
            ends[k] = time.perf_counter() - start
            procs[k].returncode = os.waitstatus_to_exitcode(status)
            cpu[k] = usage.ru_utime + usage.ru_stime
        outs = [proc.stdout.read() for proc in procs]
    finally:
        timer.cancel()
        _kill(procs)
        for proc in procs:
            proc.stdout.close()
    for proc in procs:
        if proc.returncode:
            raise RuntimeError(f"{proc.args} exited with {proc.returncode}")
    return outs, cpu, ends


def _kill(procs) -> None:
    for proc in procs:
        if proc.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)


KINDS = {"1 process": "one", "2 static": "static", "2 claimed": "claimed", "pool": "pool"}


def timed_build(kind: str, count: int, shard_size: int, cache: str, timeout_s: float):
    """``(wall seconds, critical CPU seconds, folder, parts)`` of one fresh build of ``kind``:
    the CPU time of its busiest process plus the merge (the wall time on free cores), and for
    2 processes ``[(CPU s, end s)]`` of each part."""
    start = time.perf_counter()
    parts = []
    if kind.startswith("2 "):
        base = build_command(count, shard_size, cache, 1)
        base += ["--claim"] if kind == "2 claimed" else []
        outs, cpu, ends = run_together([base + ["--shard", f"{i}/2"] for i in (0, 1)], timeout_s)
        merge_start = time.perf_counter()
        folder = shards.merge_dataset(outs[0].strip())
        critical = max(cpu) + time.perf_counter() - merge_start
        parts = list(zip(cpu, ends, strict=True))
    else:
        workers = 2 if kind == "pool" else 1
        (out,), (critical,), _ = run_together(
            [build_command(count, shard_size, cache, workers)], timeout_s
        )
        folder = Path(out.strip())
    return time.perf_counter() - start, critical, folder, parts


def startup_cpu_seconds() -> float:
    """CPU seconds of starting a build process: the interpreter and the library's imports."""
    code = "from repair_jax.data import datasets, shards; import repair_jax.segment, coacd"
    _, (cpu,), _ = run_together([[sys.executable, "-c", code]], 300)
    return cpu


def files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _parse_kinds(text: str) -> tuple[str, ...]:
    names = [k.strip() for k in text.split(",") if k.strip()]
    unknown = [k for k in names if k not in KINDS.values()]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown kinds {unknown}; choose from {list(KINDS.values())}"
        )
    return ("1 process",) + tuple(
        k for k, short in KINDS.items() if short in names and k != "1 process"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=20, help="objects per build")
    parser.add_argument("--shard-size", type=int, default=1, help="objects per shard file")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--kinds",
        type=_parse_kinds,
        default=_parse_kinds("static,claimed,pool"),
        help="builds beside the 1-process baseline: static, claimed, pool (comma separated)",
    )
    parser.add_argument("--timeout", type=float, default=600, help="seconds per build")
    parser.add_argument("--png", default=None, help="also draw the median wall times here")
    args = parser.parse_args(argv)
    kinds = args.kinds
    print(f"machine: {machine_description()}")
    print(f"load average before: {load_average()}")
    print(f"start-up (interpreter + imports): {startup_cpu_seconds():.1f} CPU s per process")
    print(f"{args.count} objects (chair, table, mug in turn), coacd, shards of {args.shard_size}")
    print(
        "| repeat | build | wall s | load avg before | wall speed-up | critical CPU s "
        "| CPU speed-up | parts: CPU s / end s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    ratios = {kind: ([], []) for kind in kinds[1:]}
    walls_all = {kind: [] for kind in kinds}
    for repeat in range(args.repeats):
        wall, cpu = {}, {}
        with tempfile.TemporaryDirectory() as tmp:
            for kind in kinds:
                load = load_average()
                cache = str(Path(tmp, kind.replace(" ", "-")))
                wall[kind], cpu[kind], folder, parts = timed_build(
                    kind, args.count, args.shard_size, cache, args.timeout
                )
                if kind == "1 process":
                    reference = files(folder)
                elif files(folder) != reference:
                    raise AssertionError(f"{kind}: the files differ from the 1-process build")
                walls_all[kind].append(wall[kind])
                speedup = wall["1 process"] / wall[kind], cpu["1 process"] / cpu[kind]
                if kind in ratios:
                    ratios[kind][0].append(speedup[0])
                    ratios[kind][1].append(speedup[1])
                detail = ", ".join(f"{c:.1f} / {e:.1f}" for c, e in parts) or "-"
                print(
                    f"| {repeat} | {kind} | {wall[kind]:.1f} | {load} | {speedup[0]:.2f}x "
                    f"| {cpu[kind]:.1f} | {speedup[1]:.2f}x | {detail} |",
                    flush=True,
                )
    for kind, (walls, cpus) in ratios.items():
        print(
            f"{kind}: median wall speed-up {statistics.median(walls):.2f}x "
            f"(runs: {', '.join(f'{w:.2f}x' for w in walls)}), CPU (free cores) "
            f"{statistics.median(cpus):.2f}x over {len(walls)} repeats"
        )
    print(f"load average after: {load_average()}")
    if args.png:
        _figure(args.png, {k: statistics.median(v) for k, v in walls_all.items()}, args.count)


def _figure(path: str, walls: dict[str, float], count: int) -> None:
    """A bar chart of the median wall time of each build, with its speed-up over 1 process."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {
        "1 process": "1 process",
        "2 static": "2 processes, static parts",
        "2 claimed": "2 processes, claimed shards",
        "pool": "1 process, 2 workers",
    }
    fig, ax = plt.subplots(figsize=(6, 2.2), dpi=110)
    names = list(walls)[::-1]
    bars = ax.barh([labels[k] for k in names], [walls[k] for k in names], color="C0")
    for bar, k in zip(bars, names, strict=True):
        ax.text(
            bar.get_width(),
            bar.get_y() + bar.get_height() / 2,
            f" {walls[k]:.1f} s, {walls['1 process'] / walls[k]:.2f}x",
            va="center",
            fontsize=8,
        )
    ax.set_xlim(0, 1.35 * max(walls.values()))
    ax.set_xlabel(f"dataset build of {count} CoACD objects, wall s (median)")
    ax.set_title(f"{machine_description().split(';')[0]}; load {load_average()}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    main()
