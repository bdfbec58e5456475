"""Flax PointNet backbone and pose heads (seed section 6.3.1).

A pose is ``(translation [..., 3], quaternion [..., 4])`` with the quaternion ``(w, x, y, z)``;
the model's output for "no change" is ``(0, 0, 0, 1, 0, 0, 0)`` and that is also its output at
initialisation, for any input.

Design choices (see ``benchmarks/bench_train_step.py`` for the measurements):

* **No BatchNorm, no LayerNorm.** BatchNorm needs mutable batch statistics (awkward in a pure,
  donated train step), couples the examples of a batch and lets padded points leak into the
  statistics, which would break "padded equals unpadded". A per-point LayerNorm adds extra
  passes over the ``[B*N, C]`` activations, and the box task trains without it.
* **Big 2D GEMMs.** Leading dimensions are flattened so every per-point layer is one
  ``[B*N, C_in] @ [C_in, C_out]`` matmul, float32 (bf16 is not faster on this CPU).
* **Fused last layer and max pool.** Because ``relu`` and ``+ bias`` are monotone per channel,
  ``max_n relu(x_n W + b) == relu(max_n (x_n W) + b)``: the seed's layer is computed exactly, but
  the ``[B, N, 1024]`` activation is produced one example at a time (it stays in cache) and never
  stored. Its backward is sparse: only the arg-max point of each channel gets a gradient, so
  ``dW`` and ``dx`` are gathers/scatters of ``B * 1024`` rows instead of two dense
  ``[B*N, 128] x [128, 1024]`` GEMMs (:func:`dense_max_pool`).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from repair_jax.geometry import (
    IDENTITY_QUAT,
    matrix_to_quat,
    quat_normalize,
    quat_to_matrix,
    rotation_6d_to_matrix,
)

_H = 0.5**0.5
# Initial rotations of a multi-hypothesis head, quaternions (w, x, y, z): one representative of
# each coset of the box's symmetry group (identity and the half-turns) in the 24 rotations of the
# cube, i.e. the 6 ways to assign the box's axes to the world's: identity, 90 deg about z, x and
# y, and 120 / 240 deg about (1, 1, 1). The first hypothesis is the identity.
HYPOTHESIS_ROTATIONS = (
    IDENTITY_QUAT,
    (_H, 0.0, 0.0, _H),
    (_H, _H, 0.0, 0.0),
    (_H, 0.0, _H, 0.0),
    (0.5, 0.5, 0.5, 0.5),
    (0.5, -0.5, -0.5, -0.5),
)


# Points per iteration of the row loop of :func:`dense_max_pool`: short rows (parts of a few
# hundred points) are taken several at a time, so each step is one GEMM of about this many
# rows (1.6x faster for 256 rows of 256 points on 2 cores; rows of 1024 and more: one at a time).
POOL_POINTS_PER_STEP = 1024


def _dense_max_pool_impl(x, kernel, mask):
    """Returns ``(pooled [B, D], argmax [B, D] int32)``; pooled is ``-inf`` for empty rows."""
    rows, n = x.shape[:2]

    def one(args):
        xb, mb = args  # [N, C], [N]
        y = jnp.where(mb[:, None], xb @ kernel, -jnp.inf)  # [N, D], in cache
        m = jnp.max(y, axis=0)
        # First index attaining the max; a plain min-reduce (cheaper than argmax on XLA:CPU).
        idx = jnp.min(jnp.where(y == m, jnp.arange(n, dtype=jnp.int32)[:, None], n), axis=0)
        return m, jnp.minimum(idx, n - 1)

    batch = max(1, min(rows, POOL_POINTS_PER_STEP // n))
    return jax.lax.map(one, (x, mask), batch_size=batch if batch > 1 else None)


@jax.custom_vjp
def dense_max_pool(x: jax.Array, kernel: jax.Array, mask: jax.Array) -> jax.Array:
    """``max_n (x[b, n] @ kernel)`` over the valid points of each row, without storing ``x @ W``.

    Args:
      x: ``[B, N, C]`` float32 per-point features.
      kernel: ``[C, D]`` float32.
      mask: ``[B, N]`` bool, True for real points.

    Returns:
      ``[B, D]`` float32; ``-inf`` where a row has no valid point (callers clean it with
      ``jnp.where``). The gradient flows to the arg-max point of each channel only (ties: the
      first index), which is exactly the gradient of the dense max for distinct values.
    """
    return _dense_max_pool_impl(x, kernel, mask)[0]


def _dense_max_pool_fwd(x, kernel, mask):
    pooled, idx = _dense_max_pool_impl(x, kernel, mask)
    return pooled, (x, kernel, idx, mask)


def _dense_max_pool_bwd(res, g):
    x, kernel, idx, mask = res
    n = x.shape[1]
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    x_sel = jnp.take_along_axis(x, idx[:, :, None], axis=1)  # [B, D, C] rows at the arg-max
    d_kernel = jnp.einsum("bdc,bd->cd", x_sel, g)
    contrib = g[:, :, None] * kernel.T[None]  # [B, D, C]
    d_x = jax.vmap(lambda i, c: jax.ops.segment_sum(c, i, num_segments=n))(idx, contrib)
    return d_x, d_kernel, jnp.zeros(mask.shape, jax.dtypes.float0)


dense_max_pool.defvjp(_dense_max_pool_fwd, _dense_max_pool_bwd)


def _check_points(points: jax.Array, mask: jax.Array | None, name: str = "points"):
    if points.ndim < 2 or points.shape[-1] != 3:
        raise ValueError(f"{name} must have shape [..., N, 3], got {points.shape}")
    if points.shape[-2] == 0:
        raise ValueError(f"{name} has no points (shape {points.shape})")
    if mask is not None and tuple(mask.shape) != tuple(points.shape[:-1]):
        raise ValueError(
            f"mask must have shape {tuple(points.shape[:-1])} (points without the last axis), "
            f"got {tuple(mask.shape)}"
        )


def masked_centroid(points: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Mean of the valid points. ``points: [..., N, 3]``, ``mask: [..., N]`` -> ``[..., 3]``.

    A row without valid points gives the origin (not NaN).
    """
    if mask is None:
        return jnp.mean(points, axis=-2)
    w = mask.astype(points.dtype)[..., None]
    total = jnp.sum(jnp.where(mask[..., None], points, 0.0), axis=-2)
    count = jnp.sum(w, axis=-2)
    return total / jnp.maximum(count, 1.0)


class PointNet(nn.Module):
    """Shared per-point MLP and an order-invariant masked max pool (PointNet, Qi et al. 2017).

    Attributes:
      features: widths of the per-point layers; the last one is the feature size (1024 in the
        seed). ReLU after every layer.
    """

    features: Sequence[int] = (64, 64, 64, 128, 1024)

    @nn.compact
    def __call__(self, points: jax.Array, mask: jax.Array | None = None) -> jax.Array:
        """Global shape feature.

        Args:
          points: ``[..., N, 3]`` float32 (any leading dims, e.g. ``[B, P, N, 3]`` for parts).
          mask: ``[..., N]`` bool, True for real points; padded points may hold any values
            (even NaN) and do not change the result. None means all points are real.

        Returns:
          ``[..., features[-1]]`` float32; all zeros for a row without valid points.
        """
        _check_points(points, mask)
        lead, n = points.shape[:-2], points.shape[-2]
        if mask is None:
            mask = jnp.ones(points.shape[:-1], bool)
        mask = mask.reshape(-1, n)
        x = jnp.where(mask[..., None], points.reshape(-1, n, 3), 0.0).astype(jnp.float32)
        rows = x.shape[0]
        x = x.reshape(rows * n, 3)  # one big GEMM per layer
        for i, width in enumerate(self.features[:-1]):
            x = nn.relu(nn.Dense(width, name=f"mlp_{i}")(x))
        width = self.features[-1]
        c = x.shape[-1]
        kernel = self.param("pool_kernel", nn.initializers.lecun_normal(), (c, width))
        bias = self.param("pool_bias", nn.initializers.zeros_init(), (width,))
        pooled = dense_max_pool(x.reshape(rows, n, c), kernel, mask)
        valid = jnp.any(mask, axis=-1, keepdims=True)
        pooled = jnp.where(valid, pooled, 0.0)
        feature = jnp.where(valid, nn.relu(pooled + bias), 0.0)
        return feature.reshape(*lead, width)


class MLP(nn.Module):
    """ReLU MLP whose last layer is zero-kernel with a given bias (so its output starts there).

    Attributes:
      hidden: widths of the hidden layers.
      out_bias: the output size is ``len(out_bias)`` and the initial output equals it.
    """

    hidden: Sequence[int]
    out_bias: Sequence[float]

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """``x: [..., F]`` -> ``[..., len(out_bias)]``."""
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"hidden_{i}")(x))
        bias = jnp.asarray(self.out_bias, jnp.float32)
        return nn.Dense(
            len(self.out_bias),
            kernel_init=nn.initializers.zeros_init(),
            bias_init=lambda *_: bias,
            name="out",
        )(x)


def _quat_to_6d(q) -> tuple[float, ...]:
    """The 6D representation (first two matrix columns) of a quaternion, as Python floats."""
    w, x, y, z = q
    col0 = (1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y))
    col1 = (2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x))
    return tuple(float(v) for v in (*col0, *col1))


class PointNetPose(nn.Module):
    """PointNet backbone with a translation head and a rotation head.

    Attributes:
      rotation: ``"quat"`` (4 outputs, normalised; the seed's head) or ``"6d"`` (Zhou et al.
        2019, continuous; converted to a quaternion).
      feature_dim: backbone feature size (the seed: 1024).
      backbone: widths of the per-point layers before the last one.
      hidden: widths of the hidden layers of each head.
      translation_mode: ``"absolute"`` (the head outputs ``t``; the seed) or ``"centroid"``
        (``t = centroid(input) - R @ reference_centroid + head``, i.e. the head predicts a
        correction relative to the input's centroid).
      hypotheses: ``K``, the number of pose hypotheses (1: the seed's single pose). With
        ``K > 1`` (at most ``len(HYPOTHESIS_ROTATIONS)``) both heads output ``K`` poses; the
        rotation of hypothesis ``k`` starts at ``HYPOTHESIS_ROTATIONS[k]`` (spread over the
        box's symmetry cosets, the first the identity), every translation at 0. Train with a
        min over hypotheses and pick one per example at inference (``repair_jax.box``).
    """

    rotation: str = "quat"
    feature_dim: int = 1024
    backbone: Sequence[int] = (64, 64, 64, 128)
    hidden: Sequence[int] = (512, 256)
    translation_mode: str = "absolute"
    hypotheses: int = 1

    def setup(self):
        if self.rotation not in ("quat", "6d"):
            raise ValueError(f"rotation must be 'quat' or '6d', got {self.rotation!r}")
        if self.translation_mode not in ("absolute", "centroid"):
            raise ValueError(
                f"translation_mode must be 'absolute' or 'centroid', got {self.translation_mode!r}"
            )
        k = self.hypotheses
        if not isinstance(k, int) or not 1 <= k <= len(HYPOTHESIS_ROTATIONS):
            raise ValueError(
                f"hypotheses must be an int in [1, {len(HYPOTHESIS_ROTATIONS)}], got {k!r}"
            )
        self.encoder = PointNet(features=(*self.backbone, self.feature_dim))
        self.translation_head = MLP(self.hidden, (0.0, 0.0, 0.0) * k)
        if self.rotation == "quat":
            out = sum(HYPOTHESIS_ROTATIONS[:k], ())
        else:
            out = sum((_quat_to_6d(q) for q in HYPOTHESIS_ROTATIONS[:k]), ())
        self.rotation_head = MLP(self.hidden, out)

    def __call__(
        self,
        points: jax.Array,
        mask: jax.Array | None = None,
        reference_centroid: jax.Array | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        """Predict the pose that maps the reference onto ``points``.

        Args:
          points: ``[..., N, 3]`` float32, the (manipulated) input cloud.
          mask: ``[..., N]`` bool or None.
          reference_centroid: ``[..., 3]`` (broadcastable) centroid of the reference cloud the
            pose will be applied to; only used with ``translation_mode="centroid"``; default 0.

        Returns:
          ``(translation [..., 3], quaternion [..., 4])`` with a unit quaternion ``(w, x, y, z)``;
          with ``hypotheses = K > 1``: ``(translation [..., K, 3], quaternion [..., K, 4])``.
        """
        feature = self.encoder(points, mask)
        raw_t = self.translation_head(feature)
        raw_r = self.rotation_head(feature)
        if self.hypotheses > 1:
            k = self.hypotheses
            raw_t = raw_t.reshape(*raw_t.shape[:-1], k, 3)
            raw_r = raw_r.reshape(*raw_r.shape[:-1], k, raw_r.shape[-1] // k)
            points, mask = points[..., None, :, :], None if mask is None else mask[..., None, :]
            if reference_centroid is not None:
                reference_centroid = jnp.asarray(reference_centroid)[..., None, :]
        if self.rotation == "quat":
            quaternion = quat_normalize(raw_r)
            matrix = None
        else:
            matrix = rotation_6d_to_matrix(raw_r)
            quaternion = matrix_to_quat(matrix)
        if self.translation_mode == "absolute":
            return raw_t, quaternion
        centre = masked_centroid(points, mask)
        if reference_centroid is not None:
            if matrix is None:
                matrix = quat_to_matrix(quaternion)
            centre = jnp.broadcast_to(centre, raw_t.shape)
            ref = jnp.broadcast_to(reference_centroid, centre.shape)
            centre = centre - jnp.einsum("...ij,...j->...i", matrix, ref)
        return centre + raw_t, quaternion
