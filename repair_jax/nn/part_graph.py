"""Part-graph pose models for object repair (seed section 6.3.2, Fig. 6.3a).

Every part's points go through a shared PointNet (centred on the part, with the part centre as
a feature); graph convolutions propagate part features over the part graph (after Huang et al.
2020: an edge MLP on ``[h_i, h_j]`` averaged over the neighbours ``j`` of ``i``, masked for
padded parts); two heads per part predict a translation and a rotation. A part pose acts about
the part's centre (:func:`repair_jax.geometry.apply_pose_about`), so the output for "leave the
part alone" is ``(0, 0, 0, 1, 0, 0, 0)`` for every part, and that is the output at init.

Baselines, so the value of the graph is measured and not assumed: :class:`GlobalPose` (one
PointNet over the whole cloud, a head per part slot) and :func:`identity_poses`.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from repair_jax.geometry import (
    IDENTITY_6D,
    IDENTITY_QUAT,
    matrix_to_quat,
    quat_normalize,
    rotation_6d_to_matrix,
)
from repair_jax.nn.pointnet import MLP, PointNet


def _rotation_out(rotation: str) -> tuple[float, ...]:
    if rotation == "quat":
        return IDENTITY_QUAT
    if rotation == "6d":
        return IDENTITY_6D
    raise ValueError(f"rotation must be 'quat' or '6d', got {rotation!r}")


def _to_quaternion(raw: jax.Array, rotation: str) -> jax.Array:
    if rotation == "quat":
        return quat_normalize(raw)
    return matrix_to_quat(rotation_6d_to_matrix(raw))


class GraphConv(nn.Module):
    """One message-passing layer over a padded part graph, with a residual connection.

    ``h_i' = h_i + relu(W_s h_i + W_m mean_{j ~ i} relu(E [h_i, h_j, e_ij]))`` with optional
    edge features ``e_ij``; padded parts neither send nor receive and come out as zeros. The
    edge MLP on the concatenation is computed as ``A h_i + B h_j + C e_ij`` (two ``[P, F]``
    matmuls instead of one ``[P * P, 2F]``).

    Attributes:
      features: width of the node features (input and output).
      aggregate: ``"mean"`` over the neighbours (above) or ``"max"`` (each feature's largest
        message: a neighbour that repeats another's message changes nothing).
    """

    features: int
    aggregate: str = "mean"

    @nn.compact
    def __call__(
        self,
        h: jax.Array,
        adjacency: jax.Array,
        part_mask: jax.Array,
        edge_features: jax.Array | None = None,
    ) -> jax.Array:
        """Args: ``h: [..., P, F]``, ``adjacency: [..., P, P]`` bool, ``part_mask: [..., P]``
        bool, ``edge_features: [..., P, P, E]`` or None. Returns ``[..., P, F]``."""
        p = h.shape[-2]
        edges = adjacency & part_mask[..., :, None] & part_mask[..., None, :]
        edges = edges & ~jnp.eye(p, dtype=bool)
        receiver = nn.Dense(self.features, name="edge_receiver")(h)  # A h_i (+ bias)
        sender = nn.Dense(self.features, use_bias=False, name="edge_sender")(h)  # B h_j
        pre = receiver[..., :, None, :] + sender[..., None, :, :]  # [..., P, P, F]
        if edge_features is not None:
            pre = pre + nn.Dense(self.features, use_bias=False, name="edge_geometry")(edge_features)
        msg = nn.relu(pre)
        w = edges.astype(h.dtype)[..., None]
        if self.aggregate == "mean":
            agg = jnp.sum(msg * w, axis=-2) / jnp.maximum(jnp.sum(w, axis=-2), 1.0)
        elif self.aggregate == "max":
            agg = jnp.max(msg * w, axis=-2)  # messages are >= 0 (relu): 0 where no neighbour
        else:
            raise ValueError(f"aggregate must be 'mean' or 'max', got {self.aggregate!r}")
        out = h + nn.relu(
            nn.Dense(self.features, name="self")(h)
            + nn.Dense(self.features, use_bias=False, name="message")(agg)
        )
        return jnp.where(part_mask[..., None], out, 0.0)


def edge_geometry(
    points: jax.Array, point_mask: jax.Array, centers: jax.Array, num_points: int = 32
) -> jax.Array:
    """Pairwise part geometry for the graph's edges: ``[c_j - c_i, gap_ij, v_ij]``.

    ``gap_ij`` is the smallest distance between the first ``num_points`` point slots of parts
    ``i`` and ``j`` (slots are in random order, so this is a subsample): near 0 for parts in
    contact, large for a part that was moved away. ``v_ij`` is that closest pair's vector, from
    the point of ``i`` to the point of ``j``: the translation that would bring ``i`` back into
    contact with ``j``. Pure and cheap: ``P^2 K^2`` distances.

    Args:
      points: ``[..., P, N, 3]``; point_mask: ``[..., P, N]``; centers: ``[..., P, 3]``.

    Returns:
      ``[..., P, P, 7]`` float32 (0 where either part has no points).
    """
    k = min(num_points, points.shape[-2])
    sub = points[..., :k, :]
    m = point_mask[..., :k]
    valid = m[..., :, None, :, None] & m[..., None, :, None, :]  # [..., P, P, K, K]
    a = sub[..., :, None, :, None, :]
    b = sub[..., None, :, None, :, :]
    # Per-coordinate squares fuse into one loop: the [..., P, P, K, K, 3] differences are never
    # stored (4x faster than materialising them).
    d2 = sum((a[..., c] - b[..., c]) ** 2 for c in range(3))
    d2 = jnp.where(valid, d2, jnp.asarray(1e6, d2.dtype)).reshape(*d2.shape[:-2], k * k)
    best = jnp.argmin(d2, axis=-1)  # [..., P, P] closest pair, flat index i_slot * K + j_slot
    take = lambda pts, slot: jnp.take_along_axis(pts, slot[..., None, None], axis=-2)[..., 0, :]  # noqa: E731
    vec = take(sub[..., None, :, :, :], best % k) - take(sub[..., :, None, :, :], best // k)
    any_valid = jnp.any(valid, axis=(-1, -2))
    gap = jnp.sqrt(jnp.where(any_valid, jnp.sum(vec * vec, axis=-1), 0.0))
    rel = centers[..., None, :, :] - centers[..., :, None, :]  # row i, column j: c_j - c_i
    rel = jnp.where(any_valid[..., None], rel, 0.0)
    vec = jnp.where(any_valid[..., None], vec, 0.0)
    return jnp.concatenate([rel, gap[..., None], vec], axis=-1)


def packed_rows(fn, x: jax.Array, mask: jax.Array, rows: jax.Array, budget: int) -> jax.Array:
    """``fn(x, mask)`` of the rows marked ``rows``, run over ``budget`` rows instead of all.

    Args:
      fn: a row-wise function ``fn([R, N, 3], [R, N]) -> [R, F]`` (each output row depends on
        its input row only, an all-masked row gives zeros), e.g. a :class:`PointNet`.
      x: ``[R, N, 3]``; mask: ``[R, N]`` bool; rows: ``[R]`` bool, the rows wanted (at most
        ``budget`` of them: the caller checks; rows past the budget are dropped).

    Returns:
      ``[R, F]``: ``fn`` of every wanted row, zeros elsewhere (what ``fn`` gives a masked row).
    """
    r = rows.shape[0]
    (idx,) = jnp.nonzero(rows, size=budget, fill_value=r)  # the wanted rows, then r (none)
    valid = idx < r
    idx = jnp.minimum(idx, r - 1)
    out = fn(x[idx], mask[idx] & valid[:, None])
    out = jnp.where(valid[:, None], out, 0.0)
    return jnp.zeros((r, out.shape[-1]), out.dtype).at[idx].add(out)


class PartGraphPose(nn.Module):
    """Per-part PointNet, graph convolutions over the part graph, per-part pose heads.

    Attributes:
      feature_dim: PointNet feature size per part.
      backbone: per-point widths before the last PointNet layer.
      node_dim: width of the graph node features.
      graph_layers: number of :class:`GraphConv` layers; 0 turns the graph off (each part is
        posed from its own points, its centre and the object context only).
      global_context: append the masked max over all parts' features to every node, so even
        ``graph_layers=0`` sees the whole object.
      hidden: head hidden widths.
      rotation: ``"quat"`` or ``"6d"``.
      edge_features: give every edge the parts' relative centre, contact gap and closest-pair
        vector (:func:`edge_geometry`), so the graph sees which part no longer touches its
        neighbours and which way it would have to move back.
      part_skip: the pose heads see the part's own PointNet feature beside its graph feature.
        Without it, the context and graph layers wash out the part's shape and, in our short
        probes, rotations were not learned at all.
      aggregate: how each :class:`GraphConv` layer pools its neighbours' messages: ``"mean"``
        (the shipped checkpoints) or ``"max"`` (a neighbour that repeats another's message, a
        redundant leg beside its twin, changes nothing; and a part's nearest contact is not
        averaged away by the number of parts). No parameter depends on it.
      part_budget: run the per-part PointNet, nearly all of the FLOPs, over the input's real
        parts only, packed into this many rows (:func:`packed_rows`) instead of every padded
        slot; an input with more real parts than that runs over every slot, as with None (the
        default). The parameters and, up to float rounding, the outputs are the same either way.
    """

    feature_dim: int = 256
    backbone: Sequence[int] = (64, 64, 128)
    node_dim: int = 256
    graph_layers: int = 2
    global_context: bool = True
    hidden: Sequence[int] = (256, 128)
    rotation: str = "6d"
    edge_features: bool = False
    part_skip: bool = True
    aggregate: str = "mean"
    part_budget: int | None = None

    @nn.compact
    def __call__(
        self,
        points: jax.Array,
        point_mask: jax.Array,
        part_mask: jax.Array,
        centers: jax.Array,
        adjacency: jax.Array,
    ) -> tuple[jax.Array, jax.Array]:
        """Predict a pose for every part.

        Args:
          points: ``[..., P, N, 3]`` float32 part points (world frame).
          point_mask: ``[..., P, N]`` bool.
          part_mask: ``[..., P]`` bool.
          centers: ``[..., P, 3]`` float32 part centres (each pose acts about its centre).
          adjacency: ``[..., P, P]`` bool part graph.

        Returns:
          ``(translation [..., P, 3], quaternion [..., P, 4])``; padded parts get the identity.
        """
        point_mask = point_mask & part_mask[..., None]
        local = jnp.where(point_mask[..., None], points - centers[..., None, :], 0.0)
        feat = self._part_features(local, point_mask, part_mask)  # [..., P, F]
        centers = jnp.where(part_mask[..., None], centers, 0.0)
        h = nn.relu(
            nn.Dense(self.node_dim, name="embed")(jnp.concatenate([feat, centers], axis=-1))
        )
        h = jnp.where(part_mask[..., None], h, 0.0)
        if self.global_context:
            ctx = jnp.max(jnp.where(part_mask[..., None], h, -jnp.inf), axis=-2, keepdims=True)
            ctx = jnp.where(jnp.any(part_mask, -1)[..., None, None], ctx, 0.0)
            h = nn.relu(
                nn.Dense(self.node_dim, name="context")(
                    jnp.concatenate([h, jnp.broadcast_to(ctx, h.shape)], axis=-1)
                )
            )
            h = jnp.where(part_mask[..., None], h, 0.0)
        edges = None
        if self.edge_features and self.graph_layers:
            edges = edge_geometry(
                jnp.where(point_mask[..., None], points, 0.0), point_mask, centers
            )
        for i in range(self.graph_layers):
            h = GraphConv(self.node_dim, aggregate=self.aggregate, name=f"graph_{i}")(
                h, adjacency, part_mask, edges
            )
        if self.part_skip:
            h = jnp.concatenate([h, jnp.where(part_mask[..., None], feat, 0.0)], axis=-1)
        t = MLP(self.hidden, (0.0, 0.0, 0.0), name="translation_head")(h)
        raw = MLP(self.hidden, _rotation_out(self.rotation), name="rotation_head")(h)
        q = _to_quaternion(raw, self.rotation)
        identity = jnp.asarray(IDENTITY_QUAT, q.dtype)
        return (
            jnp.where(part_mask[..., None], t, 0.0),
            jnp.where(part_mask[..., None], q, identity),
        )

    def _part_features(self, local, point_mask, part_mask):
        """The PointNet feature ``[..., P, F]`` of every part slot (zeros for a padded one)."""
        features = (*self.backbone, self.feature_dim)
        if self.part_budget is None or self.part_budget >= part_mask.size:
            return PointNet(features=features, name="pointnet")(local, point_mask)
        n = local.shape[-2]
        flat = (local.reshape(-1, n, 3), point_mask.reshape(-1, n), part_mask.reshape(-1))

        def packed(mdl, x, m, rows):
            net = PointNet(features=features, name="pointnet")
            return packed_rows(net, x, m, rows, self.part_budget)

        def every_slot(mdl, x, m, rows):
            return PointNet(features=features, name="pointnet")(x, m)

        fits = jnp.sum(flat[2]) <= self.part_budget
        feat = nn.cond(fits, packed, every_slot, self, *flat)
        return feat.reshape(*part_mask.shape, feat.shape[-1])


class GlobalPose(nn.Module):
    """Baseline: one PointNet over the whole cloud, a pose head per part slot.

    The model sees the object's points (all parts together) and the part centres; it predicts
    ``P`` poses from the single global feature.
    """

    num_parts: int
    feature_dim: int = 256
    backbone: Sequence[int] = (64, 64, 128)
    hidden: Sequence[int] = (256, 128)
    rotation: str = "6d"

    @nn.compact
    def __call__(self, points, point_mask, part_mask, centers, adjacency=None):
        """Same arguments and outputs as :class:`PartGraphPose` (``adjacency`` is ignored)."""
        p, n = points.shape[-3], points.shape[-2]
        if p != self.num_parts:
            raise ValueError(f"GlobalPose was built for {self.num_parts} parts, got {p}")
        point_mask = point_mask & part_mask[..., None]
        flat = points.reshape(*points.shape[:-3], p * n, 3)
        feat = PointNet(features=(*self.backbone, self.feature_dim), name="pointnet")(
            flat, point_mask.reshape(*point_mask.shape[:-2], p * n)
        )
        centers = jnp.where(part_mask[..., None], centers, 0.0)
        x = jnp.concatenate([feat, centers.reshape(*centers.shape[:-2], p * 3)], axis=-1)
        rot_out = _rotation_out(self.rotation)
        t = MLP(self.hidden, (0.0, 0.0, 0.0) * p, name="translation_head")(x)
        raw = MLP(self.hidden, rot_out * p, name="rotation_head")(x)
        t = t.reshape(*t.shape[:-1], p, 3)
        q = _to_quaternion(raw.reshape(*raw.shape[:-1], p, len(rot_out)), self.rotation)
        identity = jnp.asarray(IDENTITY_QUAT, q.dtype)
        return (
            jnp.where(part_mask[..., None], t, 0.0),
            jnp.where(part_mask[..., None], q, identity),
        )


def identity_poses(part_mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Baseline that predicts "no change" for every part.

    ``part_mask: [..., P]`` -> ``(translation [..., P, 3], quaternion [..., P, 4])``.
    """
    t = jnp.zeros((*part_mask.shape, 3), jnp.float32)
    q = jnp.broadcast_to(jnp.asarray(IDENTITY_QUAT, jnp.float32), (*part_mask.shape, 4))
    return t, q
