# ruff: noqa
"""Train-step time of the chairs anyframe model (256 points, max aggregate), and how much of the
run is the kernel's: run it twice, as is and with GLIBC_TUNABLES=glibc.malloc.hugetlb=1
(glibc >= 2.35: transparent huge pages for malloc's large mmapped chunks), e.g.

    PYTHONPATH=. python docs/benchmarks/malloc_hugepages.py
    GLIBC_TUNABLES=glibc.malloc.hugetlb=1 PYTHONPATH=. python docs/benchmarks/malloc_hugepages.py
"""

import dataclasses, os, resource, sys, time
import jax

sys.path.insert(0, ".")
from benchmarks.bench_repair_step import synthetic_batch
from benchmarks.roofline import machine_description
from experiments.repair.run import RepairConfig, model_spec
from repair_jax import repair
from repair_jax.checkpoint import build_model
from repair_jax.train import create_train_state, make_optimizer, make_train_step


def main():
    print(
        "machine:",
        machine_description(),
        "| GLIBC_TUNABLES =",
        os.environ.get("GLIBC_TUNABLES", "(unset)"),
    )
    cfg = RepairConfig()
    b = synthetic_batch(16, 16, 256, 11, seed=0)
    spec = model_spec(cfg, "graph")
    spec["kwargs"]["aggregate"] = "max"
    model = build_model(spec)
    params = model.init(jax.random.key(0), *repair.model_inputs(b))
    opt = make_optimizer(1e-3, clip_norm=1.0)
    step = make_train_step(
        model, repair.repair_loss(cfg.loss, object_weight=cfg.object_weight), opt
    )
    state = create_train_state(params, opt)
    for _ in range(3):  # compile, warm up
        state, m = step(state, b, jax.random.key(1))
    jax.block_until_ready(m)
    n = 40
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    for _ in range(n):
        state, m = step(state, b, jax.random.key(1))
    jax.block_until_ready(m)
    t, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    user, sys_ = r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime
    faults = r1.ru_minflt - r0.ru_minflt
    print(
        f"{1e3 * t / n:.1f} ms/step over {n} steps; CPU per step user {1e3 * user / n:.1f} ms, "
        f"system {1e3 * sys_ / n:.1f} ms ({100 * sys_ / (user + sys_):.0f}%); "
        f"{faults / n:.0f} minor page faults per step"
    )


if __name__ == "__main__":
    main()
