"""Train-step throughput of the part-graph repair model against the machine's sgemm roof.

    python -m benchmarks.bench_repair_step                # the repair default preset's shapes
    python -m benchmarks.bench_repair_step --batch 4 --repeats 2

The default preset trains on ``[B=16, P=16, N=256, 3]`` part tensors. This prints the machine
line, the sgemm roof (measured in the same run) and, per variant, the step (or forward) time
and GFLOP/s of the per-point PointNet MLP against the roof, counted like
``bench_train_step``: ``forward = 2 B P N sum(C_in C_out)`` over every padded slot, a dense
train step = 3x forward ("model FLOPs"). Only ``--real-parts`` of the ``P`` part slots hold an
object's parts (10 of 16 here, about the chairs' mean): the rest is padding that the fixed
budget pays for, so the useful rate is that fraction of the printed one.

Variants (same run, same batch): the full step (model + part Chamfer + object term), the same
step with the loss over each example's readings (``repair_loss(either_reading_deg=3)``, two more
part and object terms and a Kabsch fit each: ``docs/any_frame/either_reading/``), the model
with 4 graph layers instead of 2 (``docs/any_frame/capacity/``), the model without edge
features, the forward pass alone, and the edge geometry alone, so the share of each piece is
measured rather than guessed. The peer row is the same step with the PointNet's
fused dense max pool looping over one part at a time (``models.POOL_POINTS_PER_STEP = 1``, the
previous code) instead of about 1024 points per step; the ratio is printed. The packed rows
run the per-part PointNet over the batch's real parts only (``PartGraphPose(part_budget=B x
real parts)``, :func:`repair_jax.nn.part_graph.packed_rows`); their GFLOP/s count every padded
slot as the others do, so their "real parts only" figure is the useful rate.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.roofline import best_time, machine_description, sgemm_gflops
from experiments.repair.run import RepairConfig, model_spec
from repair_jax import repair
from repair_jax.checkpoint import build_model
from repair_jax.nn import pointnet as models
from repair_jax.nn.part_graph import edge_geometry
from repair_jax.train import create_train_state, make_optimizer, make_train_step


def synthetic_batch(batch: int, parts: int, points: int, real_parts: int, seed: int = 0):
    """A :class:`repair_jax.repair.RepairBatch` of random parts (the step's cost does not depend
    on the values): ``real_parts`` real part slots per object, every point slot real."""
    rng = np.random.default_rng(seed)
    centers = rng.uniform(-0.5, 0.5, (batch, parts, 3)).astype(np.float32)
    pts = centers[:, :, None] + rng.normal(0, 0.05, (batch, parts, points, 3)).astype(np.float32)
    part_mask = np.zeros((batch, parts), bool)
    part_mask[:, :real_parts] = True
    point_mask = np.broadcast_to(part_mask[..., None], (batch, parts, points)).copy()
    target = pts + rng.normal(0, 0.01, pts.shape).astype(np.float32)
    adjacency = np.broadcast_to(
        part_mask[:, :, None] & part_mask[:, None, :], (batch, parts, parts)
    )
    return repair.RepairBatch(
        points=pts,
        target=target,
        point_mask=point_mask,
        part_mask=part_mask,
        centers=centers,
        adjacency=adjacency.copy(),
    )


def model_flops(config: RepairConfig, batch: int) -> float:
    """Dense forward FLOPs of the per-point MLP over every padded point slot."""
    widths = (3, *config.backbone, config.feature_dim)
    slots = batch * config.max_parts * config.points_per_part
    return sum(2.0 * slots * a * b for a, b in zip(widths[:-1], widths[1:], strict=True))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--batch", type=int, default=RepairConfig.batch_size)
    p.add_argument("--real-parts", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)

    base = RepairConfig()
    print("machine:", machine_description())
    roof = sgemm_gflops()
    print(f"roof: sgemm 1024^3 numpy {roof['numpy']:.1f}, jax {roof['jax']:.1f} GFLOP/s")
    b = synthetic_batch(args.batch, base.max_parts, base.points_per_part, args.real_parts, seed=0)
    fwd = model_flops(base, args.batch)
    print(
        f"batch {args.batch} x {base.max_parts} parts x {base.points_per_part} points "
        f"({args.real_parts} real parts), PointNet {(3, *base.backbone, base.feature_dim)}: "
        f"{fwd / 1e9:.2f} GFLOP forward, {3 * fwd / 1e9:.2f} per dense train step (3x forward)"
    )
    loss_fn = repair.repair_loss(base.loss, object_weight=base.object_weight)
    inputs = repair.model_inputs(b)

    def spec(config: RepairConfig, **model_kwargs) -> dict:
        """The graph model's spec with ``model_kwargs`` added (e.g. ``part_budget``)."""
        out = model_spec(config, "graph")
        out["kwargs"].update(model_kwargs)
        return out

    def step_time(config: RepairConfig, loss=loss_fn, **model_kwargs) -> float:
        model = build_model(spec(config, **model_kwargs))
        params = model.init(jax.random.key(0), *inputs)
        opt = make_optimizer(1e-3, clip_norm=1.0)
        step = make_train_step(model, loss, opt)
        holder = {"state": create_train_state(params, opt)}

        def run():
            holder["state"], metrics = step(holder["state"], b, jax.random.key(1))
            jax.block_until_ready(metrics)

        return best_time(run, repeats=args.repeats, min_time=0.0)

    def forward_time(config: RepairConfig, **model_kwargs) -> float:
        model = build_model(spec(config, **model_kwargs))
        params = model.init(jax.random.key(0), *inputs)
        apply = jax.jit(model.apply)
        return best_time(
            lambda: jax.block_until_ready(apply(params, *inputs)),
            repeats=args.repeats,
            min_time=0.0,
        )

    pm = jnp.asarray(b.point_mask & b.part_mask[..., None])
    edges = jax.jit(edge_geometry)
    edge_args = (jnp.where(pm[..., None], jnp.asarray(b.points), 0.0), pm, jnp.asarray(b.centers))
    default_step = step_time(base)
    readings = repair.repair_loss(
        base.loss, object_weight=base.object_weight, either_reading_deg=3.0
    )
    readings_step = step_time(base, loss=readings)
    layers4_step = step_time(dataclasses.replace(base, graph_layers=4))
    budget = args.batch * args.real_parts  # every real part of the batch, and no padded slot
    packed_step = step_time(base, part_budget=budget)
    saved = models.POOL_POINTS_PER_STEP
    models.POOL_POINTS_PER_STEP = 1  # read when the step is traced: one part per pool step
    try:
        one_part_step = step_time(base)
    finally:
        models.POOL_POINTS_PER_STEP = saved
    rows = [
        ("train step (model + part/object Chamfer)", default_step, 3 * fwd),
        ("  peer: same, pool one part per step", one_part_step, 3 * fwd),
        ("train step, loss over both readings", readings_step, 3 * fwd),
        (f"train step, PointNet packed (part_budget {budget})", packed_step, 3 * fwd),
        ("train step, 4 graph layers", layers4_step, 3 * fwd),
        (
            "train step, no edge features",
            step_time(dataclasses.replace(base, edge_features=False)),
            3 * fwd,
        ),
        ("forward only", forward_time(base), fwd),
        ("forward only, PointNet packed", forward_time(base, part_budget=budget), fwd),
        (
            "edge geometry alone",
            best_time(
                lambda: jax.block_until_ready(edges(*edge_args)),
                repeats=args.repeats,
                min_time=0.0,
            ),
            0.0,
        ),
    ]
    for name, t, flops in rows:
        line = f"{name:44s} {1e3 * t:8.1f} ms"
        if flops:
            rate = flops / t / 1e9
            line += (
                f"  {rate:6.1f} GFLOP/s (model FLOPs)  {100 * rate / roof['roof']:5.1f}% of roof"
            )
            useful = rate * args.real_parts / base.max_parts
            line += f"  [real parts only {useful:.1f} GFLOP/s]"
        print(line, flush=True)
    print(f"ratio: pool one part per step / default = {one_part_step / default_step:.2f}x")
    print(f"ratio: default / PointNet packed = {default_step / packed_step:.2f}x")
    print(f"ratio: loss over both readings / default = {readings_step / default_step:.2f}x")
    print(f"ratio: 4 graph layers / default (2) = {layers4_step / default_step:.2f}x")


if __name__ == "__main__":
    main()
