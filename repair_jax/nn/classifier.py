"""The part-graph classifier (a Flax module): node encoder, graph convolutions, masked max over
parts, class head. Trained and applied by :mod:`repair_jax.classify.graph_network`."""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from repair_jax.nn.part_graph import GraphConv
from repair_jax.nn.pointnet import PointNet


class PartGraphClassifier(nn.Module):
    """Node encoder + graph convolutions + masked max over parts + class head.

    Attributes:
      num_classes: output size.
      node_encoder: ``"mlp"`` (nodes are descriptors ``[..., P, D]``) or ``"pointnet"`` (nodes
        are part clouds ``[..., P, M, 3]`` with a point mask; a shared PointNet per part).
      hidden: node feature width; layers: number of :class:`GraphConv` layers.
      pointnet_features: PointNet widths for ``"pointnet"``.
      aggregate: neighbour aggregation of the :class:`GraphConv` layers (``"mean"``, ``"max"``).
    """

    num_classes: int
    node_encoder: str = "mlp"
    hidden: int = 64
    layers: int = 2
    pointnet_features: tuple[int, ...] = (32, 64, 128)
    aggregate: str = "mean"

    @nn.compact
    def __call__(self, nodes, adjacency, part_mask, point_mask=None):
        """Class logits ``[..., num_classes]``.

        Args:
          nodes: ``[..., P, D]`` float32 descriptors, or ``[..., P, M, 3]`` part points.
          adjacency: ``[..., P, P]`` bool; part_mask: ``[..., P]`` bool (True = real part).
          point_mask: ``[..., P, M]`` bool for ``"pointnet"``.
        """
        if self.node_encoder == "pointnet":
            h = PointNet(features=self.pointnet_features, name="pointnet")(nodes, point_mask)
        elif self.node_encoder == "mlp":
            h = jnp.where(part_mask[..., None], nodes, 0.0)
            h = nn.relu(nn.Dense(self.hidden, name="node_in")(h))
        else:
            raise ValueError(f"node_encoder must be 'mlp' or 'pointnet', got {self.node_encoder!r}")
        h = nn.relu(nn.Dense(self.hidden, name="node")(h))
        h = jnp.where(part_mask[..., None], h, 0.0)
        for i in range(self.layers):
            h = GraphConv(self.hidden, aggregate=self.aggregate, name=f"conv_{i}")(
                h, adjacency, part_mask
            )
        pooled = jnp.max(jnp.where(part_mask[..., None], h, -jnp.inf), axis=-2)
        pooled = jnp.where(jnp.any(part_mask, axis=-1, keepdims=True), pooled, 0.0)
        x = nn.relu(nn.Dense(self.hidden, name="head_hidden")(pooled))
        return nn.Dense(self.num_classes, name="head_out")(x)
