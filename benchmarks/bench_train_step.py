"""Train-step throughput of the PointNet pose model against the machine's sgemm roof.

    python -m benchmarks.bench_train_step                 # batch 32 x 1024 points
    python -m benchmarks.bench_train_step --batch 8 --points 512 --repeats 2

Prints the machine line, the sgemm roof (measured in the same run) and, per configuration, the
step time, GFLOP/s and the fraction of the roof, plus the speed-up of ours over a
straightforward Flax version measured in the same run.

FLOPs are counted analytically for the per-point MLP, the part that dominates:
``forward = 2 B N sum(C_in C_out)``, and a dense train step is counted as 3x forward
("model FLOPs", the usual convention; the heads and the loss are not counted). Our fused
last layer + max pool has a sparse backward (only the arg-max point of each channel gets a
gradient), so it *executes* fewer FLOPs than it is credited with; both rates are printed.
"""

from __future__ import annotations

import argparse

import flax.linen as nn
import jax
import jax.numpy as jnp

from benchmarks.roofline import best_time, machine_description, sgemm_gflops
from experiments.box_ablation.pose import pose_loss
from experiments.box_ablation.run import box_reference_cloud, make_batch_fn
from repair_jax.nn.pointnet import MLP, PointNetPose
from repair_jax.train import create_train_state, make_optimizer, make_train_step

WIDTHS = (3, 64, 64, 64, 128, 1024)


class StraightforwardPose(nn.Module):
    """The untuned version: ``nn.Dense`` on ``[B, N, C]``, ReLU, then max over points."""

    hidden: tuple[int, ...] = (512, 256)

    @nn.compact
    def __call__(self, points, mask=None, reference_centroid=None):
        x = points
        for width in WIDTHS[1:]:
            x = nn.relu(nn.Dense(width)(x))
        x = jnp.max(x, axis=-2)
        t = MLP(self.hidden, (0.0, 0.0, 0.0))(x)
        q = MLP(self.hidden, (1.0, 0.0, 0.0, 0.0))(x)
        return t, q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def model_flops(batch: int, points: int) -> tuple[float, float]:
    """(dense fwd+bwd FLOPs = 3x forward, FLOPs our step executes) of the per-point MLP."""
    pairs = list(zip(WIDTHS[:-1], WIDTHS[1:], strict=True))
    fwd = [2.0 * batch * points * a * b for a, b in pairs]
    dense = 3.0 * sum(fwd) - fwd[0]  # no input gradient for the first layer
    executed = 3.0 * sum(fwd[:-1]) - fwd[0] + fwd[-1]  # last layer: forward only (sparse bwd)
    return dense, executed


def pose_only_loss(model, params, batch, rng):
    """A trivial loss on the pose alone: isolates the model's cost from the cloud loss."""
    del rng
    t, q = model.apply(params, batch.points, batch.mask)
    return jnp.mean(t**2) + jnp.mean((q[..., 0] - 0.5) ** 2), {}


def bench(model, batch_fn, repeats: int, loss: str = "chamfer") -> float:
    batch = batch_fn(0)
    params = model.init(jax.random.PRNGKey(0), batch.points, batch.mask)
    optimizer = make_optimizer(1e-3)
    loss_fn = pose_loss("chamfer") if loss == "chamfer" else pose_only_loss
    step = make_train_step(model, loss_fn, optimizer)
    holder = {"state": create_train_state(params, optimizer)}
    rng = jax.random.PRNGKey(1)

    def run():
        holder["state"], metrics = step(holder["state"], batch, rng)
        jax.block_until_ready(metrics)

    return best_time(run, repeats=repeats, min_time=0.0)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--points", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--skip-straightforward", action="store_true")
    args = p.parse_args(argv)

    print("machine:", machine_description())
    roof = sgemm_gflops()
    print(f"roof: sgemm 1024^3 numpy {roof['numpy']:.1f}, jax {roof['jax']:.1f} GFLOP/s")
    ref = box_reference_cloud(1024, seed=0)
    batch_fn = make_batch_fn(ref, "translation_rotation", args.batch, args.points, seed=0)
    dense, executed = model_flops(args.batch, args.points)
    print(
        f"batch {args.batch} x {args.points} points, per-point MLP {WIDTHS}: "
        f"{dense / 1e9:.2f} GFLOP per dense train step (3x forward), "
        f"ours executes {executed / 1e9:.2f}"
    )
    ours, naive = "ours (PointNetPose, fused pool)", "straightforward (nn.Dense [B,N,C] + max)"
    configs = {
        f"{ours}, model only": (PointNetPose(), "pose"),
        f"{ours}, + chamfer loss": (PointNetPose(), "chamfer"),
        f"{ours} 6d+centroid, + chamfer": (
            PointNetPose(rotation="6d", translation_mode="centroid"),
            "chamfer",
        ),
    }
    if not args.skip_straightforward:
        configs[f"{naive}, model only"] = (StraightforwardPose(), "pose")
        configs[f"{naive}, + chamfer loss"] = (StraightforwardPose(), "chamfer")
    times = {}
    for name, (model, loss) in configs.items():
        t = bench(model, batch_fn, args.repeats, loss)
        times[name] = t
        rate = dense / t / 1e9
        line = f"{name:56s} {1e3 * t:8.1f} ms/step  {rate:7.1f} GFLOP/s (model FLOPs)  "
        line += f"{100 * rate / roof['roof']:5.1f}% of roof"
        if name.startswith("ours"):
            line += f"  [executed {executed / t / 1e9:.1f} GFLOP/s]"
        print(line, flush=True)
    if not args.skip_straightforward:
        for what in ("model only", "+ chamfer loss"):
            ratio = times[f"{naive}, {what}"] / times[f"{ours}, {what}"]
            print(f"speed-up of ours over straightforward, {what} (same run): {ratio:.1f}x")


if __name__ == "__main__":
    main()
