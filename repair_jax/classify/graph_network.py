"""The part-graph network: padded graph batches, training (one network or a deep ensemble) and
prediction of :class:`repair_jax.nn.classifier.PartGraphClassifier`.

Graphs of ``K_i`` parts are padded on the host to one part budget (:func:`pad_graphs`, a
:class:`GraphBatch`), trained on minibatches with optax AdamW on the cross-entropy
(:func:`train_graph_network`, :func:`train_graph_ensemble`) and predicted in fixed chunks
(:func:`predict_graph_network`, :func:`repair_jax.parts.chunks`), so that one shape compiles.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from repair_jax import parts as parts_lib
from repair_jax.nn.classifier import PartGraphClassifier
from repair_jax.train import create_train_state, fit, make_train_step


class GraphBatch(NamedTuple):
    """Padded part graphs (host numpy, or jax arrays inside the jitted step).

    Fields (``B`` graphs, ``P`` the part budget):
      nodes: ``[B, P, D]`` float32 descriptors or ``[B, P, M, 3]`` float32 part points; zeros
        for padded parts.
      adjacency: ``[B, P, P]`` bool, False for padded parts.
      part_mask: ``[B, P]`` bool, True for a real part.
      point_mask: ``[B, P, M]`` bool for part-point nodes, None for descriptor nodes.
      labels: ``[B]`` int32 class indices.
    """

    nodes: np.ndarray
    adjacency: np.ndarray
    part_mask: np.ndarray
    point_mask: np.ndarray | None
    labels: np.ndarray


def pad_graphs(
    node_sets: Sequence[np.ndarray],
    adjacencies: Sequence[np.ndarray],
    labels: Sequence[int],
    *,
    max_parts: int,
    point_masks: Sequence[np.ndarray] | None = None,
) -> GraphBatch:
    """Pad variable-size part graphs to ``max_parts`` parts (host numpy, fixed budget).

    ``node_sets[i]``: ``[K_i, D]`` or ``[K_i, M, 3]``; ``adjacencies[i]``: ``[K_i, K_i]`` bool;
    ``point_masks[i]``: ``[K_i, M]`` bool (part-point nodes only); ``labels``: ``[B]`` int.
    """
    b = len(node_sets)
    if b == 0:
        raise ValueError("no graphs to pad")
    tail = np.asarray(node_sets[0]).shape[1:]
    nodes = np.zeros((b, max_parts, *tail), np.float32)
    adj = np.zeros((b, max_parts, max_parts), bool)
    pm = np.zeros((b, max_parts), bool)
    ptm = None if point_masks is None else np.zeros((b, max_parts, tail[0]), bool)
    for i, (x, a) in enumerate(zip(node_sets, adjacencies, strict=True)):
        x = np.asarray(x, np.float32)
        k = x.shape[0]
        if k > max_parts:
            raise ValueError(f"graph {i} has {k} parts, more than max_parts={max_parts}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"graph {i}: node features contain NaN or inf")
        nodes[i, :k] = x
        adj[i, :k, :k] = a
        pm[i, :k] = True
        if ptm is not None:
            ptm[i, :k] = point_masks[i]
    return GraphBatch(nodes, adj, pm, ptm, np.asarray(labels, np.int32))


@dataclasses.dataclass(frozen=True)
class GraphNetConfig:
    """Size and training of :class:`PartGraphClassifier` (minibatch AdamW, cross-entropy)."""

    hidden: int = 64
    layers: int = 2
    pointnet_features: tuple[int, ...] = (32, 64, 128)
    num_steps: int = 300
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    batch_size: int = 64
    # Members of the deep ensemble (Lakshminarayanan et al. 2017) used by the experiment:
    # independently initialised networks (and minibatch orders) whose class probabilities are
    # averaged (:func:`train_graph_ensemble`). 1: a single network. ``pointnet_ensemble``: the
    # same for the end-to-end PointNet-per-part network of the experiment (each of its members
    # costs a PointNet training over every part cloud, so the default keeps one).
    ensemble: int = 1
    pointnet_ensemble: int = 1
    aggregate: str = "mean"
    # Training augmentation (host side, per minibatch): each real part is dropped with this
    # probability (graphs keep at least 2 parts), and gaussian noise of this std is added to
    # the (standardised) node descriptors.
    node_dropout: float = 0.0
    feature_noise: float = 0.0
    # How callers that standardise descriptor nodes on the training nodes do it
    # (``experiments.ood_classification.run.standardize_nodes``): "dim" z-scores every
    # dimension, "global" keeps the descriptor's geometry (one scale).
    standardize: str = "dim"


def _classifier_loss(model, params, batch: GraphBatch, rng):
    del rng
    logits = model.apply(params, batch.nodes, batch.adjacency, batch.part_mask, batch.point_mask)
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, batch.labels)
    acc = jnp.mean(jnp.argmax(logits, -1) == batch.labels)
    return jnp.mean(ce), {"accuracy": acc}


@functools.lru_cache(maxsize=32)
def _classifier_step(model, learning_rate: float, weight_decay: float):
    """One jitted step per model and optimiser settings, so retraining with another seed on
    batches of the same shapes does not compile again."""
    optimizer = optax.adamw(learning_rate, weight_decay=weight_decay)
    return make_train_step(model, _classifier_loss, optimizer), optimizer


@partial(jax.jit, static_argnames=("model",))
def _logits(model, params, nodes, adj, pm, ptm):
    return model.apply(params, nodes, adj, pm, ptm)


def augment_graphs(
    nodes: np.ndarray,
    part_mask: np.ndarray,
    rng: np.random.Generator,
    *,
    node_dropout: float = 0.0,
    feature_noise: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Training augmentation of padded graphs (host numpy): ``(nodes, part_mask)``.

    Each real part is dropped (masked out) with probability ``node_dropout``; a graph that
    would keep fewer than 2 parts keeps all of them. Gaussian noise of std ``feature_noise`` is
    added to the real parts' node features (``nodes: [B, P, D]``, standardised descriptors;
    padded rows stay zero). With both 0 the inputs come back unchanged and ``rng`` is not used.
    """
    if not (0.0 <= node_dropout < 1.0) or feature_noise < 0:
        raise ValueError(
            f"need 0 <= node_dropout < 1 and feature_noise >= 0, got {node_dropout}, "
            f"{feature_noise}"
        )
    if node_dropout > 0:
        keep = part_mask & (rng.random(part_mask.shape) >= node_dropout)
        part_mask = np.where((keep.sum(-1) >= 2)[:, None], keep, part_mask)
    if feature_noise > 0:
        if nodes.ndim != 3:
            raise ValueError(f"feature_noise needs descriptor nodes [B, P, D], got {nodes.shape}")
        noise = rng.normal(0.0, feature_noise, nodes.shape).astype(np.float32)
        nodes = nodes + noise * part_mask[..., None]
    return nodes, part_mask


def _init_key(seed: tuple[int, ...]) -> jax.Array:
    """``PRNGKey(seed[0])`` with the further ints folded in (a one-int seed keeps its key)."""
    key = jax.random.PRNGKey(seed[0])
    for extra in seed[1:]:
        key = jax.random.fold_in(key, extra)
    return key


def _minibatch_fn(train: GraphBatch, seed: tuple[int, ...], config: GraphNetConfig):
    """``batch_fn(step) -> GraphBatch`` of jax arrays: ``min(batch_size, B)`` graphs drawn
    without replacement by ``default_rng((*seed, step))``, augmented with the same generator."""
    n = len(train.labels)
    bs = min(config.batch_size, n)
    ptm = train.point_mask

    def batch_fn(step: int) -> GraphBatch:
        rng = np.random.default_rng((*seed, step))
        idx = rng.choice(n, bs, replace=False)
        nodes, pm = augment_graphs(
            train.nodes[idx],
            train.part_mask[idx],
            rng,
            node_dropout=config.node_dropout,
            feature_noise=config.feature_noise,
        )
        return GraphBatch(
            nodes=jnp.asarray(nodes),
            adjacency=jnp.asarray(train.adjacency[idx]),
            part_mask=jnp.asarray(pm),
            point_mask=None if ptm is None else jnp.asarray(ptm[idx]),
            labels=jnp.asarray(train.labels[idx]),
        )

    return batch_fn


def train_graph_network(
    train: GraphBatch,
    *,
    num_classes: int,
    node_encoder: str = "mlp",
    config: GraphNetConfig = GraphNetConfig(),
    seed: int | tuple[int, ...] = 0,
):
    """Train one :class:`PartGraphClassifier` on padded graphs; minibatches of
    ``config.batch_size`` drawn by ``default_rng((*seed, step))``, initialisation from
    ``PRNGKey(seed[0])`` with the further ints folded in (``seed`` an int or a tuple of ints).

    Returns:
      ``(model, params, history)``.
    """
    if not np.all(np.isfinite(train.nodes)):
        raise ValueError("training node features contain NaN or inf")
    seed_t = (seed,) if isinstance(seed, int) else tuple(seed)
    key = _init_key(seed_t)
    model = PartGraphClassifier(
        num_classes=num_classes,
        node_encoder=node_encoder,
        hidden=config.hidden,
        layers=config.layers,
        pointnet_features=config.pointnet_features,
        aggregate=config.aggregate,
    )
    ptm = train.point_mask
    params = model.init(
        key,
        jnp.asarray(train.nodes[:1]),
        jnp.asarray(train.adjacency[:1]),
        jnp.asarray(train.part_mask[:1]),
        None if ptm is None else jnp.asarray(ptm[:1]),
    )
    step, optimizer = _classifier_step(model, config.learning_rate, config.weight_decay)
    state, history = fit(
        train_step=step,
        state=create_train_state(params, optimizer),
        batch_fn=_minibatch_fn(train, seed_t, config),
        rng=key,
        num_steps=config.num_steps,
        log_every=max(1, min(50, config.num_steps)),
        progress=False,
    )
    return model, state.params, history


def train_graph_ensemble(
    train: GraphBatch,
    *,
    num_classes: int,
    node_encoder: str = "mlp",
    config: GraphNetConfig = GraphNetConfig(),
    seed: int = 0,
):
    """``config.ensemble`` networks of :func:`train_graph_network`; member 0 is the single
    network of ``seed``, member ``m > 0`` uses seed ``(seed, m)`` (its own initialisation and
    minibatch order). :func:`predict_graph_network` averages the members' class probabilities.

    Returns:
      ``(model, [params of each member], [history of each member])``.
    """
    if config.ensemble < 1:
        raise ValueError(f"ensemble must be >= 1, got {config.ensemble}")
    members, histories = [], []
    for m in range(config.ensemble):
        model, params, history = train_graph_network(
            train,
            num_classes=num_classes,
            node_encoder=node_encoder,
            config=config,
            seed=seed if m == 0 else (seed, m),
        )
        members.append(params)
        histories.append(history)
    return model, members, histories


def predict_graph_network(model, params, batch: GraphBatch, chunk: int = 64) -> np.ndarray:
    """Predicted class indices ``[B]`` (batches padded to ``chunk`` graphs by
    :func:`repair_jax.parts.chunks`, so one shape compiles).

    ``params``: one network's parameters, or a list of ensemble members' (the argmax of their
    mean class probabilities).
    """
    members = list(params) if isinstance(params, (list, tuple)) else [params]
    fields = [batch.nodes, batch.adjacency, batch.part_mask]
    if batch.point_mask is not None:
        fields.append(batch.point_mask)
    out = []
    for (nodes, adj, pm, *ptm), real in parts_lib.chunks(fields, chunk):
        args = (nodes, adj, pm, ptm[0] if ptm else None)
        probs = sum(jax.nn.softmax(_logits(model, p, *args), -1) for p in members)
        out.append(np.asarray(jnp.argmax(probs, -1))[:real])
    return np.concatenate(out)
