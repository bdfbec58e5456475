"""A small FoldingNet point-cloud autoencoder (Yang et al. 2018); its code is a learned descriptor.

* :class:`FoldingNet`: a PointNet encoder (:class:`repair_jax.nn.pointnet.PointNet`, masked max
  pool) to a ``code``-d vector, and a folding decoder: a fixed ``grid_size x grid_size`` 2D grid in
  ``[-1, 1]^2`` is folded into 3D by an MLP on ``[code, grid point]`` and folded again by a
  second MLP on ``[code, first fold]``.
* :func:`normalize_clouds`: every cloud centred on its (masked) centroid and scaled to unit
  radius, on the host; the descriptor is therefore translation and scale invariant, like ESF and
  VFH.
* :func:`train_foldingnet`: Adam on the Chamfer distance
  (:func:`repair_jax.losses.chamfer_distance_batched`) between the folded grid and the masked
  input (a :class:`CloudBatch`), via :func:`repair_jax.train.make_train_step` /
  :func:`repair_jax.train.fit`.
* :func:`encode`: ``encode(params, points, mask) -> [..., code]``, the descriptor (jitted per
  shape; pad clouds to a fixed point budget so it compiles once).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from functools import partial
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import losses
from repair_jax import parts as parts_lib
from repair_jax.nn.pointnet import PointNet
from repair_jax.train import create_train_state, fit, make_optimizer, make_train_step


def folding_grid(grid_size: int) -> np.ndarray:
    """The decoder's fixed 2D grid, ``[grid_size**2, 2] float32`` in ``[-1, 1]^2``, row-major."""
    if grid_size < 2:
        raise ValueError(f"grid_size must be >= 2, got {grid_size}")
    u = np.linspace(-1.0, 1.0, grid_size, dtype=np.float32)
    gx, gy = np.meshgrid(u, u, indexing="ij")
    return np.stack([gx.reshape(-1), gy.reshape(-1)], axis=1)


class _Fold(nn.Module):
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for i, w in enumerate(self.hidden):
            x = nn.relu(nn.Dense(w, name=f"hidden_{i}")(x))
        return nn.Dense(3, name="out")(x)


class FoldingNet(nn.Module):
    """PointNet encoder + two-fold FoldingNet decoder.

    Attributes:
      code: size of the code (the descriptor).
      encoder_features: PointNet per-point widths (the last is the pooled feature size).
      grid_size: the decoder folds ``grid_size**2`` grid points (the reconstruction size).
      fold_hidden: hidden widths of each folding MLP.
    """

    code: int = 128
    encoder_features: Sequence[int] = (64, 128, 256)
    grid_size: int = 16
    fold_hidden: Sequence[int] = (128, 128)

    def setup(self):
        self.pointnet = PointNet(features=tuple(self.encoder_features))
        self.to_code = nn.Dense(self.code)
        self.fold1 = _Fold(tuple(self.fold_hidden))
        self.fold2 = _Fold(tuple(self.fold_hidden))

    def encode(self, points: jax.Array, mask: jax.Array | None = None) -> jax.Array:
        """``points: [..., N, 3]`` float32, ``mask: [..., N]`` bool -> code ``[..., code]``."""
        return self.to_code(self.pointnet(points, mask))

    def decode(self, code: jax.Array) -> jax.Array:
        """``code: [..., code]`` -> reconstruction ``[..., grid_size**2, 3]``."""
        grid = jnp.asarray(folding_grid(self.grid_size))
        m = grid.shape[0]
        c = jnp.broadcast_to(code[..., None, :], (*code.shape[:-1], m, code.shape[-1]))
        g = jnp.broadcast_to(grid, (*code.shape[:-1], m, 2))
        first = self.fold1(jnp.concatenate([c, g], axis=-1))
        return self.fold2(jnp.concatenate([c, first], axis=-1))

    def __call__(self, points: jax.Array, mask: jax.Array | None = None) -> jax.Array:
        """Reconstruction ``[..., grid_size**2, 3]`` of ``points: [..., N, 3]``."""
        return self.decode(self.encode(points, mask))


def normalize_clouds(points: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Centre every cloud on its masked centroid and scale it to unit max radius (host numpy).

    Args:
      points: ``[..., N, 3]`` float; mask: ``[..., N]`` bool or None (all real).

    Returns:
      ``[..., N, 3] float32``; padded points are set to 0.

    Raises:
      ValueError: a cloud without valid points, or NaN/inf in a valid point.
    """
    pts = np.asarray(points, np.float64)
    if pts.ndim < 2 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape [..., N, 3], got {pts.shape}")
    m = np.ones(pts.shape[:-1], bool) if mask is None else np.asarray(mask, bool)
    if m.shape != pts.shape[:-1]:
        raise ValueError(f"mask must have shape {pts.shape[:-1]}, got {m.shape}")
    count = m.sum(axis=-1)
    if np.any(count == 0):
        raise ValueError(f"{int(np.sum(count == 0))} cloud(s) have no valid points")
    pts = np.where(m[..., None], pts, 0.0)
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or inf")
    centre = pts.sum(axis=-2, keepdims=True) / count[..., None, None]
    out = np.where(m[..., None], pts - centre, 0.0)
    radius = np.linalg.norm(out, axis=-1).max(axis=-1)
    out = out / np.maximum(radius, 1e-9)[..., None, None]
    return out.astype(np.float32)


@dataclasses.dataclass(frozen=True)
class FoldingConfig:
    """Model size and training settings of :func:`train_foldingnet`.

    The defaults (400 steps of 16 clouds of 128 points) train in about a minute on 2 CPU cores.
    """

    code: int = 128
    encoder_features: tuple[int, ...] = (64, 128, 128)
    grid_size: int = 12
    fold_hidden: tuple[int, ...] = (96, 96)
    batch_size: int = 16
    num_steps: int = 400
    learning_rate: float = 1e-3

    def model(self) -> FoldingNet:
        return FoldingNet(
            code=self.code,
            encoder_features=self.encoder_features,
            grid_size=self.grid_size,
            fold_hidden=self.fold_hidden,
        )


class CloudBatch(NamedTuple):
    """A batch of clouds for :func:`chamfer_loss`.

    Fields:
      points: ``[B, N, 3] float32`` clouds (:func:`normalize_clouds`).
      mask: ``[B, N] bool``, True for a real point.
    """

    points: jax.Array
    mask: jax.Array


def chamfer_loss(model: FoldingNet, params, batch: CloudBatch, rng):
    """Mean Chamfer distance of the reconstructions of ``batch`` (a :class:`CloudBatch`)."""
    del rng
    recon = model.apply(params, batch.points, batch.mask)
    cd = losses.chamfer_distance_batched(recon, batch.points, None, batch.mask)
    return jnp.mean(cd), {"chamfer": jnp.mean(cd)}


def init_params(model: FoldingNet, num_points: int, seed: int = 0):
    """Parameters of ``model`` for clouds of ``num_points`` points."""
    x = jnp.zeros((1, num_points, 3), jnp.float32)
    return model.init(jax.random.PRNGKey(seed), x, jnp.ones((1, num_points), bool))


def train_foldingnet(
    points: np.ndarray,
    mask: np.ndarray | None = None,
    *,
    config: FoldingConfig = FoldingConfig(),
    seed: int = 0,
    progress: bool = False,
):
    """Train the autoencoder on clouds ``points: [C, N, 3]`` (already :func:`normalize_clouds`).

    Batches of ``config.batch_size`` clouds are drawn with replacement by
    ``numpy.random.default_rng((seed, step))`` (so a run is reproducible).

    Args:
      points: ``[C, N, 3]`` float32; mask: ``[C, N]`` bool or None.
      config: sizes and optimisation settings; seed: init and batch seed.

    Returns:
      ``(params, history)``; ``history`` is :func:`repair_jax.train.fit`'s (train rows carry
      ``loss`` = mean Chamfer).
    """
    pts = np.asarray(points, np.float32)
    if pts.ndim != 3 or pts.shape[-1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"points must have shape [C > 0, N, 3], got {pts.shape}")
    m = np.ones(pts.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    if m.shape != pts.shape[:2]:
        raise ValueError(f"mask must have shape {pts.shape[:2]}, got {m.shape}")
    if np.any(m.sum(axis=1) == 0):
        raise ValueError("a training cloud has no valid points")
    model = config.model()
    params = init_params(model, pts.shape[1], seed)
    optimizer = make_optimizer(config.learning_rate)
    state = create_train_state(params, optimizer)
    step = make_train_step(model, chamfer_loss, optimizer)
    b = config.batch_size

    def batch_fn(k: int) -> CloudBatch:
        idx = np.random.default_rng((seed, k)).integers(0, pts.shape[0], b)
        return CloudBatch(jnp.asarray(pts[idx]), jnp.asarray(m[idx]))

    state, history = fit(
        train_step=step,
        state=state,
        batch_fn=batch_fn,
        rng=jax.random.PRNGKey(seed),
        num_steps=config.num_steps,
        log_every=max(1, min(50, config.num_steps)),
        progress=progress,
        desc="foldingnet",
    )
    return state.params, history


@partial(jax.jit, static_argnames=("model",))
def _encode(model: FoldingNet, params, points, mask):
    return model.apply(params, points, mask, method=FoldingNet.encode)


def encode(
    params,
    points,
    mask=None,
    *,
    model: FoldingNet | None = None,
    chunk: int = 256,
) -> np.ndarray:
    """The learned descriptor of clouds ``points: [..., N, 3]`` (``mask: [..., N]`` bool).

    Invariant to the order of the points and to padding (masked points change nothing). Clouds
    are encoded in chunks of exactly ``chunk`` clouds (the last one padded), so every call with
    the same ``(chunk, N)`` reuses one compiled function.
    Pass the clouds normalised (:func:`normalize_clouds`) as in training.

    Returns:
      ``[..., code] float32`` numpy.
    """
    model = FoldingNet() if model is None else model
    pts = np.asarray(points, np.float32)
    if pts.ndim < 2 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape [..., N, 3], got {pts.shape}")
    lead, n = pts.shape[:-2], pts.shape[-2]
    m = np.ones(pts.shape[:-1], bool) if mask is None else np.asarray(mask, bool)
    if m.shape != pts.shape[:-1]:
        raise ValueError(f"mask must have shape {pts.shape[:-1]}, got {m.shape}")
    flat, fm = pts.reshape(-1, n, 3), m.reshape(-1, n)
    rows = flat.shape[0]
    if rows == 0:
        return np.zeros((*lead, model.code), np.float32)
    # always full chunks (the last padded with empty clouds): one compiled shape per (chunk, N)
    out = [
        np.asarray(_encode(model, params, x, xm))[:real]
        for (x, xm), real in parts_lib.chunks([flat, fm], chunk)
    ]
    return np.concatenate(out).reshape(*lead, model.code)
