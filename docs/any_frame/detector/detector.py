"""A damage-detection head: which segment was damaged? (issue 14, Deliver 3; a probe).

A second network, the part-graph trunk of :class:`repair_jax.nn.part_graph.PartGraphPose`
(same layer names, so it starts from a pose checkpoint's trunk) with a per-segment logit head
instead of the pose heads, trained with softmax cross-entropy on which segment the sampler
damaged (free in training: the damaged segment is the one whose points differ from the target).
Its argmax replaces "the segment the pose model moves most" as the one-motion prior's choice.

    PYTHONPATH=. python docs/any_frame/detector/detector.py train SPLIT POSE_CKPT STEPS OUT
"""

import dataclasses
import sys
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from experiments.repair import presets
from experiments.repair.data import training_arrays
from repair_jax import repair, train
from repair_jax.checkpoint import load_checkpoint
from repair_jax.nn.part_graph import MLP, GraphConv, PointNet, edge_geometry


def part_graph_trunk(m, points, point_mask, part_mask, centers, adjacency):
    """``(h [..., P, node_dim], feat [..., P, feature_dim], centers)``: the node features of
    :class:`repair_jax.nn.part_graph.PartGraphPose`'s trunk (its layer names, so a pose
    checkpoint's trunk loads), built inside module ``m``'s compact call (``m.feature_dim``,
    ``m.backbone``, ``m.node_dim``, ``m.graph_layers``); ``centers`` masked."""
    point_mask = point_mask & part_mask[..., None]
    local = jnp.where(point_mask[..., None], points - centers[..., None, :], 0.0)
    feat = PointNet(features=(*m.backbone, m.feature_dim), name="pointnet")(local, point_mask)
    centers = jnp.where(part_mask[..., None], centers, 0.0)
    h = nn.relu(nn.Dense(m.node_dim, name="embed")(jnp.concatenate([feat, centers], -1)))
    h = jnp.where(part_mask[..., None], h, 0.0)
    ctx = jnp.max(jnp.where(part_mask[..., None], h, -jnp.inf), axis=-2, keepdims=True)
    ctx = jnp.where(jnp.any(part_mask, -1)[..., None, None], ctx, 0.0)
    h = nn.relu(
        nn.Dense(m.node_dim, name="context")(
            jnp.concatenate([h, jnp.broadcast_to(ctx, h.shape)], -1)
        )
    )
    h = jnp.where(part_mask[..., None], h, 0.0)
    edges = edge_geometry(jnp.where(point_mask[..., None], points, 0.0), point_mask, centers)
    for i in range(m.graph_layers):
        h = GraphConv(m.node_dim, name=f"graph_{i}")(h, adjacency, part_mask, edges)
    return h, feat, centers


class DamageDetector(nn.Module):
    """``[..., P]`` logits of "this segment is the damaged one" (padding: -1e9)."""

    feature_dim: int = 256
    backbone: tuple = (64, 64, 128)
    node_dim: int = 256
    graph_layers: int = 2
    hidden: tuple = (256, 128)

    @nn.compact
    def __call__(self, points, point_mask, part_mask, centers, adjacency):
        h, feat, _ = part_graph_trunk(self, points, point_mask, part_mask, centers, adjacency)
        h = jnp.concatenate([h, jnp.where(part_mask[..., None], feat, 0.0)], -1)
        logit = MLP(self.hidden, (0.0,), name="detect_head")(h)[..., 0]
        return jnp.where(part_mask, logit, -1e9)


def damaged_parts(batch) -> jax.Array:
    """``[..., P]`` float: 1 where a segment's points differ from its target (the damage)."""
    d = jnp.linalg.norm(batch.points - batch.target, axis=-1)
    d = jnp.where(batch.point_mask & batch.part_mask[..., None], d, 0.0).max(-1)
    return (d > 1e-5).astype(jnp.float32)


def detector_loss(model, params, batch, rng):
    del rng
    logits = model.apply(params, *repair.model_inputs(batch))
    y = damaged_parts(batch)
    y = y / jnp.maximum(y.sum(-1, keepdims=True), 1.0)
    has = (y.sum(-1) > 0).astype(jnp.float32)
    ce = -(y * jax.nn.log_softmax(logits, -1)).sum(-1)
    loss = (ce * has).sum() / jnp.maximum(has.sum(), 1.0)
    acc = (jnp.take_along_axis(y, logits.argmax(-1)[..., None], -1)[..., 0] > 0).astype(jnp.float32)
    return loss, {"accuracy": (acc * has).sum() / jnp.maximum(has.sum(), 1.0)}


def init_from_pose(model, pose_params, batch):
    """The detector's parameters: the pose checkpoint's trunk, a fresh head."""
    fresh = model.init(jax.random.key(0), *repair.model_inputs(batch))
    p = dict(fresh["params"])
    for name in list(p):
        if name in pose_params["params"]:
            p[name] = pose_params["params"][name]
    return {"params": p}


def config_for(split: str):
    return dataclasses.replace(
        presets.anyframe(),
        split=split,
        workers=1,
        coacd_test_objects=0,
        crease_test_objects=0,
    )


def train_detector(split, pose_ckpt, steps, out, lr=5e-4):
    config = config_for(split)
    arrays = training_arrays(config, Path("cache") / "datasets", progress=False)
    sampler = repair.DamageSampler(
        arrays,
        config.batch_size,
        config.seed + 17,
        config.damage,
        config.budgets,
        extra_damage=0.0,
        frame_jitter_deg=config.frame_jitter_deg,
    )
    model = DamageDetector()
    pose_params = load_checkpoint(pose_ckpt)[1]
    params = init_from_pose(model, pose_params, sampler(0))
    config = {"detector": split, "pose": str(pose_ckpt), "steps": steps}
    params, history = fit_probe(model, detector_loss, params, sampler, steps, out, config, lr)
    return model, params, history


def fit_probe(model, loss, params, batch_fn, steps, out, config, lr=5e-4):
    """``(params, history)``: ``steps`` Adam steps of ``loss`` from ``params`` (warm-up 50, cosine,
    clipped at 1), checkpointed every 250 in ``out`` (a killed run resumes), logged every 10."""
    opt = train.make_optimizer(
        lr, schedule="warmup_cosine", total_steps=steps, warmup_steps=50, clip_norm=1.0
    )
    step = train.make_train_step(model, loss, opt)
    state = train.create_train_state(params, opt)
    state, history = train.fit(
        train_step=step,
        state=state,
        batch_fn=batch_fn,
        rng=jax.random.key(1),
        num_steps=steps,
        workdir=str(out),
        checkpoint_every=250,
        log_every=10,
        progress=False,
        config=config,
    )
    return state.params, history


if __name__ == "__main__":
    if sys.argv[1] == "train":
        split, ck, steps, out = sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
        t0 = time.time()
        model, params, hist = train_detector(split, ck, steps, out)
        import pickle

        with open(Path(out) / "detector_params.pkl", "wb") as f:
            pickle.dump(jax.device_get(params), f)
        accs = [h.get("accuracy") for h in hist if h.get("accuracy") is not None]
        print(
            f"trained {steps} steps in {time.time() - t0:.0f}s; training accuracy over the first / last 50 steps: "
            f"{np.mean(accs[:5]):.3f} / {np.mean(accs[-5:]):.3f}"
        )
