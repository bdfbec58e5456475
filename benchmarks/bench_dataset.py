"""Dataset build throughput: objects per second with gt and coacd segmentation, 1 and 2 workers.

    python -m benchmarks.bench_dataset            # 6 chairs/tables/mugs per run (~2 min, 2 cores)
    python -m benchmarks.bench_dataset --count 3  # shorter

Each run builds a fresh dataset (split ``all``) into a temporary cache with
``repair_jax.data.datasets.build_dataset`` and times it end to end, worker start-up included. The
target of the objects issue: the CoACD path at 2 s per object or less per core.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

from repair_jax.data import datasets
from repair_jax.parts import Budgets


def machine_line() -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"{platform.platform()}; {platform.processor() or platform.machine()}; "
        f"nproc {os.cpu_count()}; load average {load:.2f}"
    )


def time_build(segmentation: str, workers: int, count: int, budgets: Budgets) -> float:
    with tempfile.TemporaryDirectory() as cache:
        start = time.perf_counter()
        datasets.build_dataset(
            "all",
            count,
            0,
            segmentation,
            budgets,
            cache_dir=cache,
            workers=workers,
            progress=False,
            shard_size=max(1, count // (2 * workers)),
        )
        return time.perf_counter() - start


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=6, help="objects per run (all classes)")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args(argv)
    budgets = Budgets(num_points=2048, max_parts=16, points_per_part=256, adjacency="contact")
    print(f"machine: {machine_line()}")
    print(f"{args.count} objects (chair, table, mug alternating), budgets {budgets}")
    print("| segmentation | workers | seconds | objects/s | s/object/core |")
    print("|---|---|---|---|---|")
    for segmentation in ("gt", "coacd"):
        for workers in args.workers:
            seconds = time_build(segmentation, workers, args.count, budgets)
            print(
                f"| {segmentation} | {workers} | {seconds:.1f} | {args.count / seconds:.2f} | "
                f"{seconds * workers / args.count:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
