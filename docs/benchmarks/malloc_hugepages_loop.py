# ruff: noqa
# The real training loop of the chairs_coacd recipe (experiments.repair.run.train_model: its
# DamageSampler over the cached 1024 gt + 128 redundant + 256 CoACD chairs, max aggregate, its
# schedule, fit's logging and final checkpoint), 160 steps, as is and with
# GLIBC_TUNABLES=glibc.malloc.hugetlb=1. PYTHONPATH=. python docs/benchmarks/malloc_hugepages_loop.py
# ms/step: from the training log, steps 10-160 (after compilation); system share and page
# faults: the whole call (compilation and the checkpoint included). params sha256: a digest of
# the trained parameters (every leaf's bytes in tree order): equal digests, the same numbers.
import dataclasses, hashlib, os, resource, tempfile
import jax
import numpy as np
from pathlib import Path
from experiments.repair import presets
from experiments.repair.data import training_arrays
from experiments.repair.run import train_model
from repair_jax.machine import machine_description


def main():
    config = dataclasses.replace(
        presets.PRESETS["anyframe"],
        split="chairs",
        steps=160,
        train_objects=1024,
        variety="real3",
        coacd_train_objects=256,
        graph_aggregate="max",
    )
    arrays = training_arrays(config, Path("cache") / "datasets", progress=False)
    with tempfile.TemporaryDirectory() as work:
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        _, params, history = train_model(config, "graph", arrays, work, progress=False)
        r1 = resource.getrusage(resource.RUSAGE_SELF)
    t = {r["step"]: r["time_s"] for r in history if r["kind"] == "train"}
    digest = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(params):
        digest.update(np.asarray(leaf).tobytes())
    user, sys_ = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
    print(
        machine_description(),
        "|",
        os.environ.get("GLIBC_TUNABLES", "(unset)"),
        f"| {1e3 * (t[160] - t[10]) / 150:.1f} ms/step (steps 10-160); whole call: system"
        f" {100 * sys_ / (user + sys_):.0f}%, {(r1.ru_minflt - r0.ru_minflt) / 160:.0f} minor"
        f" faults per step; params sha256 {digest.hexdigest()[:16]}",
        flush=True,
    )


if __name__ == "__main__":
    main()
