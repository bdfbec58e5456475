"""The machine's roof: sgemm GFLOP/s measured in the same run as every benchmark.

Every benchmark in this folder prints its throughput as a fraction of the machine's own single
precision matrix-multiply rate, measured here with numpy (BLAS) and with jax (XLA:CPU's dot),
whichever is faster. ``python -m benchmarks.roofline`` prints it alone.
"""

from __future__ import annotations

import time

import numpy as np

from repair_jax.machine import machine_description  # noqa: F401  (re-exported for the benchmarks)


def best_time(fn, *, repeats: int = 5, min_time: float = 0.2) -> float:
    """Best wall time in seconds of ``fn()`` over ``repeats`` rounds (each >= ``min_time``)."""
    fn()  # warm up (and compile)
    best = float("inf")
    for _ in range(repeats):
        n, start = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        best = min(best, elapsed / n)
    return best


def sgemm_gflops(n: int = 1024) -> dict[str, float]:
    """float32 ``[n, n] @ [n, n]`` GFLOP/s with numpy and with jax; ``"roof"`` is the max."""
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(0)
    a = rng.standard_normal((n, n), dtype=np.float32)
    b = rng.standard_normal((n, n), dtype=np.float32)
    flops = 2.0 * n**3
    t_np = best_time(lambda: a @ b)
    ja, jb = jnp.asarray(a), jnp.asarray(b)
    mm = jax.jit(jnp.matmul)
    t_jax = best_time(lambda: mm(ja, jb).block_until_ready())
    out = {"numpy": flops / t_np / 1e9, "jax": flops / t_jax / 1e9}
    out["roof"] = max(out.values())
    return out


def main() -> None:
    print("machine:", machine_description())
    g = sgemm_gflops()
    print(f"sgemm 1024^3 GFLOP/s: numpy {g['numpy']:.1f}, jax {g['jax']:.1f}, roof {g['roof']:.1f}")


if __name__ == "__main__":
    main()
