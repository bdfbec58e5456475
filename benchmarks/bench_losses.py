"""Chamfer and Sinkhorn-EMD speed and accuracy against peers measured in the same run.

``python -m benchmarks.bench_losses`` (about 2-3 minutes on a 2-core CPU) or ``--quick``.

Chamfer: forward + gradient of the summed loss over a batch of B=32 pairs of N=M=1024 points.
Peers: a dense straightforward JAX Chamfer (|x|^2 - 2 x.y + |y|^2, min both ways) batched with
``jax.vmap`` and with ``jax.lax.map``, and ``torch.cdist`` (if torch is installed). The
throughput line counts 8 FLOP per (x_i, y_j) pair of each example (3 sub, 3 mul, 2 add: one
evaluation of the distance matrix) and compares it with the machine's sgemm roof.

Sinkhorn: 1024-point pairs (two uniform random clouds; a box cloud vs a rotated and translated
copy), value, relative error vs ``exact_emd``, L1 marginal error of the final plan, and ms per
pair, for ours at a few budgets and for ott-jax's Sinkhorn (euclidean cost, lse mode, stopping
at marginal error 1e-3) at a few epsilons. Each ott row is matched with the fastest of our
settings that is at least as accurate (relative error and marginal error both no larger).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.roofline import best_time, machine_description, sgemm_gflops
from repair_jax import losses
from repair_jax.geometry import apply_pose, random_quaternion


def _dense_chamfer(x, y):
    d = jnp.sum(x * x, -1)[:, None] - 2.0 * x @ y.T + jnp.sum(y * y, -1)[None, :]
    return jnp.mean(jnp.min(d, 1)) + jnp.mean(jnp.min(d, 0))


def _fwd_grad(loss_of_batch):
    return jax.jit(jax.value_and_grad(lambda a, b: jnp.sum(loss_of_batch(a, b)), argnums=(0, 1)))


def bench_chamfer(b: int, n: int, roof: float, repeats: int) -> None:
    rng = np.random.default_rng(0)
    xn = rng.random((b, n, 3), dtype=np.float32)
    yn = rng.random((b, n, 3), dtype=np.float32)
    x, y = jnp.asarray(xn), jnp.asarray(yn)
    rows = {}
    cands = {
        "dense JAX, vmap": _fwd_grad(jax.vmap(_dense_chamfer)),
        "dense JAX, lax.map": _fwd_grad(
            lambda a, c: jax.lax.map(lambda t: _dense_chamfer(*t), (a, c))
        ),
        "ours, vmap of per-example": _fwd_grad(jax.vmap(losses.chamfer_distance)),
        "ours (chamfer_distance_batched)": _fwd_grad(losses.chamfer_distance_batched),
    }
    ref = None
    for name, f in cands.items():
        val = float(f(x, y)[0])
        ref = val if ref is None else ref
        if abs(val - ref) > 1e-4 * abs(ref):
            print(f"  WARNING: {name} value {val} differs from {ref}")
        rows[name] = best_time(lambda f=f: jax.block_until_ready(f(x, y)), repeats=repeats)
    try:
        import torch

        torch.set_num_threads(max(torch.get_num_threads(), 1))
        tx = torch.tensor(xn, requires_grad=True)
        ty = torch.tensor(yn, requires_grad=True)

        def torch_step():
            d = torch.cdist(tx, ty) ** 2
            loss = (d.min(2).values.mean(1) + d.min(1).values.mean(1)).sum()
            tx.grad = ty.grad = None
            loss.backward()
            return loss

        rows[f"torch.cdist (torch {torch.__version__})"] = best_time(torch_step, repeats=repeats)
    except ImportError:
        print("  torch not installed: torch.cdist peer skipped")
    ours = rows["ours (chamfer_distance_batched)"]
    flops = 8.0 * b * n * n
    print(f"\nChamfer forward+gradient, B={b}, N=M={n} (summed loss; best of {repeats})")
    print(
        f"  {'method':40s} {'ms':>9s} {'ours faster by':>15s} {'GFLOP/s-eq':>11s} {'of roof':>8s}"
    )
    for name, t in rows.items():
        g = flops / t / 1e9
        print(f"  {name:40s} {t * 1e3:9.1f} {t / ours:14.1f}x {g:11.1f} {g / roof:8.1%}")


def _box_cloud(n: int, seed: int = 0) -> np.ndarray:
    import trimesh

    mesh = trimesh.creation.box(extents=[0.2, 0.4, 1.0])
    p, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return p.astype(np.float32)


def _problems(n: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(0)
    box = _box_cloud(n)
    q = random_quaternion(jax.random.PRNGKey(3))
    moved = np.asarray(apply_pose(jnp.asarray(box), jnp.array([0.3, -0.2, 0.1]), q))
    return {
        "random": (rng.random((n, 3), dtype=np.float32), rng.random((n, 3), dtype=np.float32)),
        "box vs moved box": (box, moved),
    }


def _time_once(fn, repeats: int) -> float:
    fn()  # compile
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_sinkhorn(
    n: int, ott_eps: list[float], ours_cfgs: dict[str, losses.SinkhornSettings], repeats: int
) -> None:
    problems = _problems(n)
    try:
        from ott.geometry import costs, pointcloud
        from ott.problems.linear import linear_problem
        from ott.solvers.linear import sinkhorn

        have_ott = True
    except ImportError:
        have_ott = False
        print("  ott-jax not installed: ott peer skipped")

    def ott_fn(eps):
        def f(x, y):
            geom = pointcloud.PointCloud(x, y, cost_fn=costs.Euclidean(), epsilon=eps)
            out = sinkhorn.Sinkhorn(threshold=1e-3, max_iterations=5000)(
                linear_problem.LinearProblem(geom)
            )
            p = out.matrix
            err = jnp.sum(jnp.abs(p.sum(1) - 1 / x.shape[0])) + jnp.sum(
                jnp.abs(p.sum(0) - 1 / y.shape[0])
            )
            return out.primal_cost, err, out.n_iters

        return jax.jit(f)

    print(
        f"\nSinkhorn EMD, N=M={n} (euclidean cost); rel err vs exact_emd; marg = L1 marginal error"
    )
    for pname, (xn, yn) in problems.items():
        exact = losses.exact_emd(xn, yn)
        x, y = jnp.asarray(xn), jnp.asarray(yn)
        print(f"  {pname}: exact_emd = {exact:.5f}")
        print(
            f"    {'solver':44s} {'value':>8s} {'rel err':>9s} {'marg':>8s} {'iters':>6s} "
            f"{'ms/pair':>8s}"
        )
        ours_rows = []
        for cname, cfg in ours_cfgs.items():
            f = jax.jit(lambda a, b, cfg=cfg: losses.sinkhorn_emd_with_info(a, b, settings=cfg))
            v, info = f(x, y)
            t = _time_once(lambda f=f, x=x, y=y: jax.block_until_ready(f(x, y)), repeats)
            rel = float(v) / exact - 1
            marg = float(info["marginal_error"])
            iters = cfg.num_iters
            ours_rows.append((cname, rel, marg, t))
            print(
                f"    {'ours ' + cname:44s} {float(v):8.5f} {rel:+9.3%} {marg:8.1e} {iters:6d} "
                f"{t * 1e3:8.1f}"
            )
        # Gradient (envelope theorem) at the default: forward + gradient time.
        g = jax.jit(jax.value_and_grad(losses.sinkhorn_emd, argnums=(0, 1)))
        tg = _time_once(lambda g=g, x=x, y=y: jax.block_until_ready(g(x, y)), repeats)
        print(
            f"    {'ours default, forward+gradient':44s} {'':8s} {'':9s} {'':8s} {'':6s} "
            f"{tg * 1e3:8.1f}"
        )
        if not have_ott:
            continue
        for eps in ott_eps:
            f = ott_fn(eps)
            v, err, it = f(x, y)
            t = _time_once(
                lambda f=f, x=x, y=y: jax.block_until_ready(f(x, y)), max(1, repeats // 2)
            )
            rel = float(v) / exact - 1
            marg = float(err)
            match = [r for r in ours_rows if abs(r[1]) <= abs(rel) and r[2] <= max(marg, 1e-3)]
            ratio = ""
            if match:
                best = min(match, key=lambda r: r[3])
                ratio = f"  -> ours '{best[0]}' {t / best[3]:.1f}x faster"
            print(
                f"    {f'ott-jax Sinkhorn eps={eps:g}':44s} {float(v):8.5f} {rel:+9.3%} "
                f"{marg:8.1e} {int(it):6d} {t * 1e3:8.1f}{ratio}"
            )


def bench_sinkhorn_batched(b: int, n: int, repeats: int) -> None:
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.random((b, n, 3), dtype=np.float32))
    y = jnp.asarray(rng.random((b, n, 3), dtype=np.float32))
    fmap = _fwd_grad(losses.sinkhorn_emd_batched)
    fvmap = _fwd_grad(jax.vmap(losses.sinkhorn_emd))
    tm = _time_once(lambda: jax.block_until_ready(fmap(x, y)), repeats)
    tv = _time_once(lambda: jax.block_until_ready(fvmap(x, y)), repeats)
    print(f"\nSinkhorn EMD forward+gradient, B={b}, N=M={n}, default settings")
    print(f"  sinkhorn_emd_batched (lax.map): {tm * 1e3:8.1f} ms ({tm / b * 1e3:.1f} ms/pair)")
    print(f"  jax.vmap(sinkhorn_emd):         {tv * 1e3:8.1f} ms ({tv / b * 1e3:.1f} ms/pair)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small shapes, few repeats")
    args = parser.parse_args()
    print("machine:", machine_description())
    gf = sgemm_gflops()
    print(
        f"sgemm 1024^3 GFLOP/s: numpy {gf['numpy']:.1f}, jax {gf['jax']:.1f}, roof {gf['roof']:.1f}"
    )
    ours_cfgs = {
        "default (eps 1e-3, 220 it)": losses.SinkhornSettings(),
        "light (eps 1e-3, 120 it)": losses.SinkhornSettings(num_iters=120, stage_iters=5),
        "precise (eps 5e-4, 300 it)": losses.SinkhornSettings(epsilon=5e-4, num_iters=300),
    }
    if args.quick:
        bench_chamfer(8, 512, gf["roof"], repeats=2)
        bench_sinkhorn(256, [0.01], ours_cfgs, repeats=2)
        bench_sinkhorn_batched(2, 256, repeats=1)
    else:
        bench_chamfer(32, 1024, gf["roof"], repeats=5)
        bench_sinkhorn(1024, [0.01, 0.003], ours_cfgs, repeats=3)
        bench_sinkhorn_batched(4, 1024, repeats=2)


if __name__ == "__main__":
    main()
