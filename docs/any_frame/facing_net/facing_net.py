"""A learned facing: which yaw hypothesis faces the object the way the generators do? (issue 14, a probe).

A second network, the part-graph trunk of :class:`repair_jax.nn.part_graph.PartGraphPose` (same
layer names: it starts from a pose checkpoint's trunk), its nodes max-pooled into ``K`` logits:
the bin of the yaw by which the damaged object is turned away from its generator facing (bins
``2 pi b / K`` wide ``2 pi / K``). Trained with softmax cross-entropy on the training sampler's
own damaged examples (one part damaged, as the test protocol) in their bounding-box frame at a
yaw uniform in [-180, 180) degrees: the label is that yaw, free, no pose label.

    PYTHONPATH=. python docs/any_frame/facing_net/facing_net.py train SPLIT POSE_CKPT STEPS OUT
    PYTHONPATH=. python docs/any_frame/facing_net/facing_net.py eval LABEL N SEED0 OUT/facing_params.pkl OUT.npz
"""

import functools
import pickle
import sys
import time
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from docs.any_frame.detector.detector import (
    config_for,
    fit_probe,
    init_from_pose,
    part_graph_trunk,
)
from experiments.repair.data import training_arrays
from repair_jax import repair
from repair_jax.checkpoint import load_checkpoint
from repair_jax.data import shapes
from repair_jax.nn.part_graph import MLP
from repair_jax.repair import frame as F

BINS = 16


class FacingNet(nn.Module):
    """``[..., BINS]`` logits of the yaw by which the object is turned from its facing."""

    bins: int = BINS
    feature_dim: int = 256
    backbone: tuple = (64, 64, 128)
    node_dim: int = 256
    graph_layers: int = 2
    hidden: tuple = (256, 128)

    @nn.compact
    def __call__(self, points, point_mask, part_mask, centers, adjacency):
        h, _, centers = part_graph_trunk(self, points, point_mask, part_mask, centers, adjacency)
        h = jnp.concatenate([h, centers], -1)
        pooled = jnp.max(jnp.where(part_mask[..., None], h, -jnp.inf), axis=-2)
        mean = jnp.sum(jnp.where(part_mask[..., None], h, 0.0), -2) / jnp.maximum(
            part_mask.sum(-1, keepdims=True), 1
        )
        x = jnp.concatenate([pooled, mean], -1)
        return MLP(self.hidden, (0.0,) * self.bins, name="facing_head")(x)


def yaw_bin(yaw, bins=BINS):
    return np.round(np.asarray(yaw) / (2 * np.pi / bins)).astype(np.int32) % bins


def facing_loss(model, params, batch, rng):
    del rng
    inputs, label = batch
    logits = model.apply(params, *inputs)
    lp = jax.nn.log_softmax(logits, -1)
    ce = -jnp.take_along_axis(lp, label[:, None], -1)[:, 0]
    acc = (logits.argmax(-1) == label).astype(jnp.float32)
    near = (jnp.abs((logits.argmax(-1) - label + BINS // 2) % BINS - BINS // 2) <= 1).astype(
        jnp.float32
    )
    return ce.mean(), {"accuracy": acc.mean(), "within_one": near.mean()}


def facing_batches(sampler):
    """``batch_fn(step) -> ((model inputs), yaw bins [B])``: the sampler's examples (one damaged
    part) at a yaw uniform in [-180, 180) degrees, the bin of that yaw as the label."""

    def batch_fn(step):
        rng = np.random.default_rng([sampler.seed, int(step)])
        idx = rng.integers(sampler.size, size=sampler.batch_size)
        draws = [sampler._draw(int(i), rng) for i in idx]
        ex = repair.stack([sampler._build(int(i), d) for i, d in zip(idx, draws, strict=True)])
        label = yaw_bin([d.yaw for d in draws])
        return tuple(jnp.asarray(x) for x in repair.model_inputs(ex)), jnp.asarray(label)

    return batch_fn


def train_facing(split, pose_ckpt, steps, out, lr=5e-4):
    config = config_for(split)
    arrays = training_arrays(config, Path("cache") / "datasets", progress=False)
    sampler = repair.DamageSampler(
        arrays,
        config.batch_size,
        config.seed + 23,
        config.damage,
        config.budgets,
        extra_damage=0.0,
        frame_jitter_deg=180.0,
    )
    batch_fn = facing_batches(sampler)
    model = FacingNet()
    pose_params = load_checkpoint(pose_ckpt)[1]
    params = init_from_pose(model, pose_params, sampler(0))  # shapes only: the trunk, a fresh head
    config = {"facing": split, "pose": str(pose_ckpt), "steps": steps}
    params, history = fit_probe(model, facing_loss, params, batch_fn, steps, out, config, lr)
    return model, params, history


@functools.partial(jax.jit, static_argnums=0)
def _log_probs(model, params, *inputs):
    return jax.nn.log_softmax(model.apply(params, *inputs), -1)


def hypothesis_logp(model, params, stacked, chunk=64):
    """``[B', BINS]`` log-probabilities of the facing bins of every stacked example (``stacked``:
    padded objects ``points [B', P, N, 3]`` ...; chunks of ``chunk``, the last padded by repeats)."""
    apply = functools.partial(_log_probs, model)
    inputs = [np.asarray(x) for x in repair.model_inputs(stacked)]
    out = []
    for s in range(0, inputs[0].shape[0], chunk):
        part = [x[s : s + chunk] for x in inputs]
        pad = chunk - part[0].shape[0]
        if pad:
            part = [np.concatenate([x, np.repeat(x[-1:], pad, 0)]) for x in part]
        out.append(np.asarray(apply(params, *part))[: chunk - pad])
    return np.concatenate(out)


def hypothesis_votes(lp):
    """``[n, K]`` every hypothesis frame's vote that hypothesis ``k`` faces the object, averaged:
    ``lp [n, K, K]`` the facing-bin log-probabilities in each of the ``K`` hypothesis frames (frame
    ``f`` turned from the facing by bin ``b`` means hypothesis ``(f - b) mod K`` faces it)."""
    K = lp.shape[1]
    frames = np.arange(K)
    return np.stack([lp[:, frames, (frames - k) % K].mean(1) for k in range(K)], 1)


def evaluate(label, n, seed0, params_path, out, K=16):
    with open(params_path, "rb") as f:
        params = pickle.load(f)
    model = FacingNet()
    from repair_jax.repair.inference import Repairer

    B = Repairer.from_pretrained(
        {"chair": "chairs", "table": "tables", "mug": "mugs"}[label], frame="given"
    ).budgets
    exs = [
        repair.make_repair_example(shapes.generate(label, seed0 + i), seed0 + i, budgets=B)
        for i in range(n)
    ]
    frames = [F.random_frame(seed0 + i) for i in range(n)]
    moved = repair.stack([F.to_frame(e, fr, B) for e, fr in zip(exs, frames, strict=True)])
    hyp = F.yaw_hypotheses(K)
    examples, _ = F.canonical_batches(moved, hyp, B)
    st = repair.RepairBatch(*(np.stack(f) for f in zip(*examples, strict=True)))
    lp = hypothesis_logp(model, params, st).reshape(n, K, BINS)
    yaw = np.array([f.yaw for f in frames])
    off = (yaw[:, None] + hyp[None, :] + np.pi) % (2 * np.pi) - np.pi  # [n, K] turn from facing
    truth = np.abs(off).argmin(1)
    own = lp[:, :, 0]
    tta = hypothesis_votes(lp)
    for name, s in (("own frame", own), ("all frames", tta)):
        pick = s.argmax(1)
        d = np.abs((pick - truth + K // 2) % K - K // 2)
        print(
            f"{label} {n} objects (seeds {seed0}-{seed0 + n - 1}), {name}: nearest hypothesis picked "
            f"{np.mean(d == 0):.3f}, within one {np.mean(d <= 1):.3f}, opposite (8 off) {np.mean(d == K // 2):.3f}"
        )
    np.savez(out, lp=lp, own=own, tta=tta, truth=truth, off=off, yaw=yaw)


if __name__ == "__main__":
    t0 = time.time()
    if sys.argv[1] == "train":
        split, ck, steps, out = sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
        model, params, hist = train_facing(split, ck, steps, out)
        with open(Path(out) / "facing_params.pkl", "wb") as f:
            pickle.dump(jax.device_get(params), f)
        accs = [h.get("accuracy") for h in hist if h.get("accuracy") is not None]
        near = [h.get("within_one") for h in hist if h.get("within_one") is not None]
        print(
            f"trained {steps} steps in {time.time() - t0:.0f}s; training accuracy (logged steps, first / last 5): "
            f"{np.mean(accs[:5]):.3f} / {np.mean(accs[-5:]):.3f}, within one bin {np.mean(near[-5:]):.3f}"
        )
    elif sys.argv[1] == "eval":
        evaluate(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5], sys.argv[6])
        print(f"{time.time() - t0:.0f}s")
