# ruff: noqa
# The real training loop of the chairs_coacd recipe (its DamageSampler over the cached 1024 gt + 128
# redundant + 256 CoACD chairs, max aggregate): 150 steps, as is and with
# GLIBC_TUNABLES=glibc.malloc.hugetlb=1. PYTHONPATH=. python docs/benchmarks/malloc_hugepages_loop.py
import dataclasses, os, resource, time
from pathlib import Path
import jax
from experiments.repair import presets
from experiments.repair.data import training_arrays
from experiments.repair.run import model_spec
from repair_jax import repair
from repair_jax.checkpoint import build_model
from repair_jax.train import create_train_state, make_optimizer, make_train_step
from repair_jax.machine import machine_description


def main():
    config = dataclasses.replace(
        presets.PRESETS["anyframe"],
        split="chairs",
        train_objects=1024,
        variety="real3",
        coacd_train_objects=256,
        graph_aggregate="max",
    )
    arrays = training_arrays(config, Path("cache") / "datasets", progress=False)
    s = repair.DamageSampler(
        arrays,
        config.batch_size,
        config.seed,
        config.damage,
        config.budgets,
        extra_damage=config.extra_damage,
        frame_jitter_deg=config.frame_jitter_deg,
    )
    spec = model_spec(config, "graph")
    model = build_model(spec)
    params = model.init(jax.random.key(0), *repair.model_inputs(s(0)))
    opt = make_optimizer(5e-4, clip_norm=1.0)
    step = make_train_step(
        model,
        repair.repair_loss(
            config.loss, object_weight=config.object_weight, damaged_weight=config.damaged_weight
        ),
        opt,
    )
    st = create_train_state(params, opt)
    for k in range(3):
        st, m = step(st, s(k), jax.random.key(1))
    jax.block_until_ready(m)
    n = 150
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    for k in range(n):
        st, m = step(st, s(k + 3), jax.random.key(1))
    jax.block_until_ready(m)
    t = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    print(
        machine_description(),
        "|",
        os.environ.get("GLIBC_TUNABLES", "(unset)"),
        f"| {1e3 * t / n:.1f} ms/step over {n} sampler+train steps; sys {100 * (r1.ru_stime - r0.ru_stime) / ((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)):.0f}%; faults/step {(r1.ru_minflt - r0.ru_minflt) / n:.0f}",
        flush=True,
    )


if __name__ == "__main__":
    main()
