"""The seed's box experiment (section 6.3.1, Fig. 6.4-6.7, Table 6.7): data protocol and metrics.

A fixed reference cloud is sampled from a box mesh (extents ``[0.2, 0.4, 1.0]``, centred at the
origin). Each example draws a manipulation, the model sees the manipulated cloud, predicts a
pose, and the pose applied to the reference is scored against the input.

Configurations (the ground-truth pose ``(t, q)`` is such that ``input = R(q) ref + t``):

* ``none``: identity, ``(0, 0, 0, 1, 0, 0, 0)``.
* ``translation``: ``t0 ~ U[-0.5, 0.5]^3``, pose ``(t0, identity)``.
* ``rotation``: ``q`` uniform on SO(3), pose ``(0, q)``.
* ``translation_rotation``: translate by ``t0`` first, then rotate about the origin:
  ``input = R (ref + t0)``, i.e. pose ``(R t0, q)`` (the seed's order).

The batch of step ``k`` depends only on ``(seed, k)`` (``jax.random.fold_in``).
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import losses
from repair_jax.geometry import (
    apply_pose,
    box_symmetries,
    quat_conjugate,
    quat_multiply,
    quat_to_matrix,
    random_quaternion,
    rotate_points,
    symmetric_quat_angle,
)
from repair_jax.train import PoseBatch

BOX_EXTENTS = (0.2, 0.4, 1.0)
CONFIGS = ("none", "translation", "rotation", "translation_rotation")
TRANSLATION_RANGE = 0.5

# Seed Table 6.7 (mean Chamfer distances, 50,000 iterations per configuration).
SEED_TABLE_6_7 = {
    "none": {"cd_input": 0.000, "cd_recon": 0.0024},
    "translation": {"cd_input": 0.0832, "cd_recon": 0.0018},
    "rotation": {"cd_input": 0.0370, "cd_recon": 0.0031},
    "translation_rotation": {"cd_input": 0.1624, "cd_recon": 0.0101},
}


def box_reference_cloud(num_points: int = 1024, extents=BOX_EXTENTS, seed: int = 0) -> np.ndarray:
    """``[num_points, 3]`` float32 points sampled uniformly (by area) on a box's surface.

    Uses ``trimesh.sample.sample_surface`` with ``seed``, so the cloud is fixed by the seed.
    """
    import trimesh

    mesh = trimesh.creation.box(extents=extents)
    points, _ = trimesh.sample.sample_surface(mesh, num_points, seed=seed)
    return np.asarray(points, np.float32)


def sample_poses(key: jax.Array, config: str, shape: tuple[int, ...]):
    """Ground-truth poses ``(t [*shape, 3], q [*shape, 4])`` of a configuration (see module)."""
    if config not in CONFIGS:
        raise ValueError(f"config must be one of {CONFIGS}, got {config!r}")
    k_t, k_q = jax.random.split(key)
    t = jnp.zeros((*shape, 3))
    q = jnp.zeros((*shape, 4)).at[..., 0].set(1.0)
    if config in ("translation", "translation_rotation"):
        t = jax.random.uniform(
            k_t, (*shape, 3), minval=-TRANSLATION_RANGE, maxval=TRANSLATION_RANGE
        )
    if config in ("rotation", "translation_rotation"):
        q = random_quaternion(k_q, shape)
        t = jnp.einsum("...ij,...j->...i", quat_to_matrix(q), t)  # translate, then rotate
    return t, q


def make_batch_fn(
    reference: np.ndarray, config: str, batch_size: int, model_points: int, seed: int
):
    """``batch_fn(k) -> PoseBatch`` for training (depends only on ``(seed, k)``).

    Each example draws a pose and a random subset of ``model_points`` of the reference points
    (the same subset on both sides, so a perfect pose has zero loss). Shapes are fixed:
    ``points, reference: [batch_size, model_points, 3]``.
    """
    ref = jnp.asarray(reference, jnp.float32)
    n = ref.shape[0]
    if not 0 < model_points <= n:
        raise ValueError(f"model_points must be in [1, {n}], got {model_points}")
    base = jax.random.PRNGKey(seed)

    @jax.jit
    def make(k):
        key = jax.random.fold_in(base, k)
        k_pose, k_sub = jax.random.split(key)
        t, q = sample_poses(k_pose, config, (batch_size,))
        idx = jax.vmap(lambda kk: jax.random.permutation(kk, n)[:model_points])(
            jax.random.split(k_sub, batch_size)
        )
        sub = ref[idx]  # [B, n_model, 3]
        points = apply_pose(sub, t, q)
        mask = jnp.ones(points.shape[:-1], bool)
        return PoseBatch(points, mask, sub, mask, jnp.ones((batch_size,), bool))

    return lambda k: make(jnp.asarray(k, jnp.int32))


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _eval_set(key, config, count, n_model, n):
    k_pose, k_sub = jax.random.split(key)
    t, q = sample_poses(k_pose, config, (count,))
    idx = jax.vmap(lambda kk: jax.random.permutation(kk, n)[:n_model])(
        jax.random.split(k_sub, count)
    )
    return t, q, idx


def make_eval_set(reference: np.ndarray, config: str, count: int, model_points: int, seed: int):
    """A fixed held-out set: ``(t [count, 3], q [count, 4], idx [count, model_points])``.

    ``idx`` selects the points the model sees; the metrics use the full clouds. Drawn from a
    key disjoint from the training keys (``seed + 10**6``).
    """
    key = jax.random.PRNGKey(seed + 10**6)
    return _eval_set(key, config, count, model_points, reference.shape[0])


def hypothesis_distances(dist, t, q, points, mask, reference, reference_mask) -> jax.Array:
    """Distance of each pose hypothesis' reconstruction to the input.

    Args:
      dist: batched cloud distance ``fn(x, y, x_mask, y_mask) -> [...]``.
      t, q: ``[..., K, 3]``, ``[..., K, 4]`` hypotheses.
      points, mask: ``[..., N, 3]``, ``[..., N]`` the input.
      reference, reference_mask: ``[..., M, 3]``, ``[..., M]`` the cloud the poses move.

    Returns:
      ``[..., K]``: ``dist(apply_pose(reference, t_k, q_k), points)``.
    """
    recon = apply_pose(reference[..., None, :, :], t, q)  # [..., K, M, 3]
    lead = recon.shape[:-2]
    pts = jnp.broadcast_to(points[..., None, :, :], (*lead, *points.shape[-2:]))
    pm = jnp.broadcast_to(mask[..., None, :], (*lead, mask.shape[-1]))
    rm = jnp.broadcast_to(reference_mask[..., None, :], (*lead, reference_mask.shape[-1]))
    return dist(recon, pts, rm, pm)


def select_hypothesis(t, q, d) -> tuple[jax.Array, jax.Array]:
    """The hypothesis with the smallest ``d`` per example: ``[..., K, 3], [..., K, 4], [..., K]``
    -> ``(t [..., 3], q [..., 4])``."""
    k = jnp.argmin(d, axis=-1)[..., None, None]
    return (
        jnp.take_along_axis(t, k, axis=-2)[..., 0, :],
        jnp.take_along_axis(q, k, axis=-2)[..., 0, :],
    )


def multi_hypothesis_loss(name: str, mean_weight: float = 0.05, reference_centroid=None, **kwargs):
    """Winner-takes-all reconstruction loss for a pose model with ``K >= 1`` hypotheses.

    Per example ``min_k D_k + mean_weight * mean_k D_k`` (no mean term for ``K = 1``) with
    ``D_k`` the distance (named as in :func:`repair_jax.losses.distance_fn`) between the
    reference posed by hypothesis ``k`` and the input; the small mean term keeps the losing
    hypotheses trained. ``reference_centroid`` (``[3]``): the centroid given to the model
    (``translation_mode="centroid"``); None: the batch reference's. Metrics: ``l2`` of the
    winning hypothesis (centroid distance, as :func:`repair_jax.train.pose_loss`).
    Returns ``loss_fn(model, params, batch, rng) -> (loss, metrics)`` for ``make_train_step``.
    """
    from repair_jax.nn.pointnet import masked_centroid

    if mean_weight < 0:
        raise ValueError(f"mean_weight must be >= 0, got {mean_weight}")
    dist = losses.distance_fn(name, losses.SinkhornSettings(**kwargs) if kwargs else None)

    def loss_fn(model, params, batch: PoseBatch, rng):
        del rng
        c = reference_centroid
        if c is None:
            c = masked_centroid(batch.reference, batch.reference_mask)
        t, q = model.apply(params, batch.points, batch.mask, jnp.asarray(c, jnp.float32))
        if t.ndim == batch.points.ndim - 1:  # one hypothesis: [B, 3] -> [B, 1, 3]
            t, q = t[..., None, :], q[..., None, :]
        d = hypothesis_distances(
            dist, t, q, batch.points, batch.mask, batch.reference, batch.reference_mask
        )
        w = mean_weight if d.shape[-1] > 1 else 0.0
        per = jnp.min(d, axis=-1) + w * jnp.mean(d, axis=-1)
        valid = batch.valid.astype(per.dtype)
        count = jnp.maximum(jnp.sum(valid), 1.0)
        tw, qw = select_hypothesis(t, q, jax.lax.stop_gradient(d))
        recon = apply_pose(batch.reference, tw, qw)
        c_recon = masked_centroid(recon, batch.reference_mask)
        c_in = masked_centroid(batch.points, batch.mask)
        l2 = jnp.sqrt(jnp.sum((c_recon - c_in) ** 2, axis=-1) + 1e-20)
        return jnp.sum(per * valid) / count, {"l2": jnp.sum(l2 * valid) / count}

    return loss_fn


def cube_rotations() -> np.ndarray:
    """The 24 rotations of the cube group, ``[24, 4]`` quaternions, identity first.

    Each of the 6 axis assignments (:data:`repair_jax.models.HYPOTHESIS_ROTATIONS`) composed
    with each of the box's 4 symmetries (:func:`repair_jax.geometry.box_symmetries`), ordered
    so that the first 6 are the axis assignments themselves.
    """
    from repair_jax.nn.pointnet import HYPOTHESIS_ROTATIONS

    a = jnp.asarray(HYPOTHESIS_ROTATIONS)[None, :, :]
    return np.asarray(quat_multiply(a, box_symmetries()[:, None, :])).reshape(-1, 4)


@functools.partial(jax.jit, static_argnums=(0,))
def _predict_chunk(model, params, ref, t, q, idx, aug_q):
    # params are an argument (not a closure constant): one compile per model and chunk shape.
    sub = ref[idx]
    pts = apply_pose(sub, t, q)  # [B, N, 3], the input the model sees
    b = pts.shape[0]
    pts_a = rotate_points(pts[:, None], aug_q[None])  # [B, A, N, 3]
    # The full reference's centroid (a constant of the experiment), never the subset's.
    tp, qp = model.apply(params, pts_a, jnp.ones(pts_a.shape[:-1], bool), jnp.mean(ref, 0))
    if getattr(model, "hypotheses", 1) == 1:
        tp, qp = tp[..., None, :], qp[..., None, :]  # [B, A, K, 3/4]
    # Undo the input rotation: A x = R' ref + t'  =>  x = A^-1 R' ref + A^-1 t'.
    inv = quat_conjugate(aug_q)[None, :, None, :]
    qp = quat_multiply(inv, qp).reshape(b, -1, 4)
    tp = rotate_points(tp[..., None, :], inv)[..., 0, :].reshape(b, -1, 3)
    if tp.shape[1] == 1:
        return tp[:, 0], qp[:, 0]
    full = jnp.broadcast_to(ref, (b, *ref.shape))
    d = hypothesis_distances(
        losses.chamfer_distance_batched,
        tp,
        qp,
        pts,
        jnp.ones(pts.shape[:-1], bool),
        full,
        jnp.ones(full.shape[:-1], bool),
    )
    return select_hypothesis(tp, qp, d)


def predict_eval(model, params, reference, t, q, idx, chunk: int = 64, test_rotations: int = 1):
    """Predicted poses for an eval set (model fed the ``idx`` subsets). -> ``(t, q)`` numpy.

    The model's reference centroid is that of the full ``reference`` (the subset's would leak
    which reference points the input was drawn from). With several candidate poses, per
    example the candidate whose posed *full* reference cloud has the smallest Chamfer distance
    to the input is returned: a function of the input (and the fixed reference) only, never of
    the true pose. Candidates: the ``K = model.hypotheses`` outputs for each of the first
    ``test_rotations`` input rotations of :func:`cube_rotations` (test-time augmentation: the
    model sees ``A x`` and its poses are mapped back by ``A^-1``).
    """
    if not 1 <= test_rotations <= 24:
        raise ValueError(f"test_rotations must be in [1, 24], got {test_rotations}")
    ref = jnp.asarray(reference, jnp.float32)
    aug = jnp.asarray(cube_rotations()[:test_rotations])
    outs = [
        _predict_chunk(
            model, params, ref, t[i : i + chunk], q[i : i + chunk], idx[i : i + chunk], aug
        )
        for i in range(0, len(t), chunk)
    ]
    return (
        np.concatenate([np.asarray(o[0]) for o in outs]),
        np.concatenate([np.asarray(o[1]) for o in outs]),
    )


@jax.jit
def _cloud_metrics(reference, t_true, q_true, t_pred, q_pred):
    ref = jnp.asarray(reference, jnp.float32)
    inp = apply_pose(ref, t_true, q_true)  # [E, N, 3]
    rec = apply_pose(ref, t_pred, q_pred)
    base = jnp.broadcast_to(ref, inp.shape)
    cd_input = losses.chamfer_distance_batched(inp, base)
    cd_recon = losses.chamfer_distance_batched(rec, inp)
    l2 = jnp.linalg.norm(rec.mean(-2) - inp.mean(-2), axis=-1)
    rot = jnp.degrees(symmetric_quat_angle(q_pred, q_true, box_symmetries()))
    trans = jnp.linalg.norm(t_pred - t_true, axis=-1)
    return (
        {
            "cd_input": cd_input,
            "cd_recon": cd_recon,
            "l2": l2,
            "rot_err_deg": rot,
            "trans_err": trans,
        },
        inp,
        rec,
    )


def evaluate_poses(reference, t_true, q_true, t_pred, q_pred, emd_examples: int = 64) -> dict:
    """Per-example metrics of predicted poses on the full clouds.

    Args:
      reference: ``[N, 3]``.
      t_true, q_true, t_pred, q_pred: ``[E, 3]``, ``[E, 4]``.
      emd_examples: exact EMD (scipy assignment, full clouds) on the first this many examples.

    Returns:
      dict of numpy arrays: ``cd_input``, ``cd_recon`` (Chamfer, squared, mean per direction,
      summed), ``l2`` (distance between the clouds' means), ``rot_err_deg`` (geodesic, modulo
      the box's symmetries), ``trans_err``, ``[E]`` each; ``emd`` ``[min(E, emd_examples)]``.
    """
    m, inp, rec = _cloud_metrics(reference, t_true, q_true, t_pred, q_pred)
    out = {k: np.asarray(v) for k, v in m.items()}
    inp, rec = np.asarray(inp), np.asarray(rec)
    out["emd"] = np.array(
        [losses.exact_emd(rec[i], inp[i]) for i in range(min(emd_examples, len(inp)))]
    )
    return out


def summarize(per_example: dict) -> dict:
    """Means (and the median rotation error) of :func:`evaluate_poses` output, as floats."""
    s = {
        "cd_input": float(np.mean(per_example["cd_input"])),
        "cd_recon": float(np.mean(per_example["cd_recon"])),
        "emd": float(np.mean(per_example["emd"])),
        "l2": float(np.mean(per_example["l2"])),
        "rot_err_deg_median": float(np.median(per_example["rot_err_deg"])),
        "trans_err": float(np.mean(per_example["trans_err"])),
    }
    s["ratio"] = s["cd_recon"] / s["cd_input"] if s["cd_input"] > 0 else float("nan")
    return s


# --------------------------------------------------------------------------------------------
# One training run of the ablation
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Variant:
    """A model/optimiser choice of the ablation.

    Attributes:
      name: row label (``"faithful"``: the seed's plain architecture; ``"improved"``).
      rotation: ``"quat"`` or ``"6d"`` head.
      translation_mode: ``"absolute"`` or ``"centroid"``.
      schedule: ``"constant"`` or ``"warmup_cosine"`` learning rate.
      hypotheses: pose hypotheses ``K`` (1: one pose). ``K > 1``: trained with
        :func:`multi_hypothesis_loss`, the best-fitting one picked at inference
        (:func:`predict_eval`).
      mean_weight: weight of the mean over hypotheses in :func:`multi_hypothesis_loss`.
      test_rotations: test-time augmentation: the model also sees the input turned by the
        first this many :func:`cube_rotations` and the best-fitting candidate is kept
        (:func:`predict_eval`; 1: none).
    """

    name: str
    rotation: str
    translation_mode: str
    schedule: str
    hypotheses: int = 1
    mean_weight: float = 0.05
    test_rotations: int = 1


# The seed's plain architecture: quaternion head, absolute translation, constant learning rate.
FAITHFUL = Variant("faithful", "quat", "absolute", "constant")
# Our row: 6D rotations, translation relative to the input's centroid, warmup+cosine learning
# rate, 6 pose hypotheses (initialised at the 6 axis assignments of the box, trained
# winner-takes-all) and 24 test-time input rotations (the cube group); of the 6 x 24 candidate
# poses the one whose posed reference best fits the input (Chamfer) is kept. Measured on the
# rotation configuration (Chamfer loss, 300 steps, batch 32 x 128 points, seed 0; ratio / median
# rotation error): 1 hypothesis ("improved_single", 250 steps, an earlier version that gave the
# model the reference subset's centroid) 15.5% / 39 deg; 6 hypotheses
# 4.9% / 12.7 deg; + 6 test-time rotations 3.2% / 7.2 deg; + 24: 2.5% / 5.0 deg.
IMPROVED = Variant("improved", "6d", "centroid", "warmup_cosine", hypotheses=6, test_rotations=24)
IMPROVED_SINGLE = Variant("improved_single", "6d", "centroid", "warmup_cosine")
VARIANTS = {v.name: v for v in (FAITHFUL, IMPROVED, IMPROVED_SINGLE)}


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """Budget and hyper-parameters of one run (one configuration, one loss, one variant).

    Attributes:
      iterations: optimiser steps.
      batch_size: examples per step.
      model_points: points of each cloud the model sees and the loss compares (a random subset
        of the reference per example; metrics always use the full reference cloud).
      learning_rate: Adam (peak) learning rate.
      feature_dim: PointNet feature size (the seed: 1024).
      sinkhorn_iters: Sinkhorn iteration budget of the EMD loss.
      eval_examples: held-out manipulations for the final metrics.
      emd_eval_examples: of those, how many get the exact EMD (scipy, full clouds).
      curve_every: evaluate the curve set every this many steps (the Fig. 6.4 curves).
      curve_examples: size of the curve set.
      checkpoint_every: orbax checkpoint interval.
    """

    iterations: int
    batch_size: int
    model_points: int
    learning_rate: float = 1e-3
    feature_dim: int = 1024
    sinkhorn_iters: int = 30
    eval_examples: int = 256
    emd_eval_examples: int = 64
    curve_every: int = 50
    curve_examples: int = 16
    checkpoint_every: int = 500


def _curve_eval_fn(
    model, reference, config, settings: RunSettings, seed: int, test_rotations: int = 1
):
    t, q, idx = make_eval_set(
        reference, config, settings.curve_examples, settings.model_points, seed + 1
    )
    t_np, q_np, idx_np = np.asarray(t), np.asarray(q), np.asarray(idx)
    n_emd = min(settings.curve_examples, 8)

    def eval_fn(state):
        tp, qp = predict_eval(
            model, state.params, reference, t, q, idx, test_rotations=test_rotations
        )
        m, inp, rec = _cloud_metrics(reference, t_np, q_np, tp, qp)
        inp, rec = np.asarray(inp), np.asarray(rec)
        # EMD curve on the model's subsets (exact assignment of model_points points: cheap).
        emd = [losses.exact_emd(rec[i][idx_np[i]], inp[i][idx_np[i]]) for i in range(n_emd)]
        return {
            "cd": float(np.mean(m["cd_recon"])),
            "emd": float(np.mean(emd)),
            "l2": float(np.mean(m["l2"])),
        }

    return eval_fn


def run_box(
    reference: np.ndarray,
    config: str,
    loss: str,
    variant: Variant,
    settings: RunSettings,
    *,
    seed: int = 0,
    workdir: str | None = None,
    progress: bool = True,
) -> dict:
    """Train one model of the ablation and evaluate it on the held-out set.

    Resumes from ``workdir`` (orbax) if it holds a checkpoint of the same run.

    Returns:
      dict with ``summary`` (:func:`summarize`), ``curves`` (eval rows: step, cd, emd, l2),
      ``train`` (train rows: step, loss, l2), ``train_seconds``, and ``example``: input and
      reconstruction ``[N, 3]`` lists of the first held-out example (for Fig. 6.6).
    """
    from repair_jax.nn.pointnet import PointNetPose
    from repair_jax.train import create_train_state, fit, make_optimizer, make_train_step, pose_loss

    model = PointNetPose(
        rotation=variant.rotation,
        translation_mode=variant.translation_mode,
        feature_dim=settings.feature_dim,
        hypotheses=variant.hypotheses,
    )
    batch_fn = make_batch_fn(reference, config, settings.batch_size, settings.model_points, seed)
    first = batch_fn(0)
    params = model.init(jax.random.PRNGKey(seed), first.points, first.mask)
    optimizer = make_optimizer(
        settings.learning_rate,
        schedule=variant.schedule,
        total_steps=settings.iterations,
        warmup_steps=max(settings.iterations // 20, 1),
    )
    loss_kw = {"num_iters": settings.sinkhorn_iters} if loss == "emd" else {}
    if variant.hypotheses > 1 or variant.translation_mode == "centroid":
        # The model gets the full reference's centroid (a constant), as at evaluation.
        loss_fn = multi_hypothesis_loss(
            loss, variant.mean_weight, np.mean(reference, axis=0), **loss_kw
        )
    else:
        loss_fn = pose_loss(loss, **loss_kw)
    train_step = make_train_step(model, loss_fn, optimizer)
    run_config = {
        "config": config,
        "loss": loss,
        # test_rotations only changes the evaluation, not the checkpoints.
        "variant": {k: v for k, v in dataclasses.asdict(variant).items() if k != "test_rotations"},
        "settings": dataclasses.asdict(settings),
        "seed": seed,
    }
    start = time.perf_counter()
    state, history = fit(
        train_step=train_step,
        state=create_train_state(params, optimizer),
        batch_fn=batch_fn,
        rng=jax.random.PRNGKey(seed + 1),
        num_steps=settings.iterations,
        workdir=workdir,
        checkpoint_every=settings.checkpoint_every,
        log_every=min(10, settings.iterations) or 1,
        eval_fn=_curve_eval_fn(model, reference, config, settings, seed, variant.test_rotations),
        eval_every=settings.curve_every,
        config=run_config,
        progress=progress,
        desc=f"{loss}/{variant.name}/{config}",
    )
    train_seconds = time.perf_counter() - start
    t, q, idx = make_eval_set(
        reference, config, settings.eval_examples, settings.model_points, seed
    )
    tp, qp = predict_eval(
        model, state.params, reference, t, q, idx, test_rotations=variant.test_rotations
    )
    per = evaluate_poses(
        reference, np.asarray(t), np.asarray(q), tp, qp, settings.emd_eval_examples
    )
    inp = np.asarray(apply_pose(jnp.asarray(reference), t[0], q[0]))
    rec = np.asarray(apply_pose(jnp.asarray(reference), tp[0], qp[0]))
    return {
        "config": config,
        "loss": loss,
        "variant": variant.name,
        "summary": summarize(per),
        "curves": [r for r in history if r.get("kind") == "eval"],
        "train": [
            {"step": r["step"], "loss": r["loss"], "l2": r["l2"]}
            for r in history
            if r.get("kind") == "train"
        ],
        "train_seconds": train_seconds,
        "example": {"input": inp.tolist(), "reconstruction": rec.tolist()},
    }


# --------------------------------------------------------------------------------------------
# The protocol check: which Chamfer convention gives the seed's "mean CD input"?
# --------------------------------------------------------------------------------------------


def cd_input_conventions(reference: np.ndarray, examples: int = 64, seed: int = 0) -> list[dict]:
    """Mean "CD input" of each manipulated configuration under alternative conventions.

    Conventions: squared or euclidean nearest-neighbour distances; the two directional means
    summed (ours, PyTorch3D) or averaged; and alternative rotation distributions (uniform
    Haar; Euler angles uniform in [0, 2 pi); quaternion components uniform in [0, 1]
    normalised) and translation ranges (U[-0.5, 0.5]; U[-0.25, 0.25]). Host-side (scipy
    KD-tree). Returns rows ``{config, rotation, translation, convention, value}``.
    """
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    ref = np.asarray(reference, np.float64)
    tree_ref = cKDTree(ref)
    rotations = {
        "haar": lambda: Rotation.random(random_state=rng).as_matrix(),
        "euler U[0,2pi)": lambda: Rotation.from_euler(
            "xyz", rng.uniform(0, 2 * np.pi, 3)
        ).as_matrix(),
        "quat U[0,1]^4": lambda: Rotation.from_quat(rng.uniform(0, 1, 4)).as_matrix(),
    }
    translations = {
        "U[-0.5,0.5]": lambda: rng.uniform(-0.5, 0.5, 3),
        "U[-0.25,0.25]": lambda: rng.uniform(-0.25, 0.25, 3),
    }

    def reductions(cloud):
        da, _ = tree_ref.query(cloud)
        db, _ = cKDTree(cloud).query(ref)
        return {
            "squared, sum of directional means (ours)": (da**2).mean() + (db**2).mean(),
            "squared, average of directional means": ((da**2).mean() + (db**2).mean()) / 2,
            "euclidean, sum of directional means": da.mean() + db.mean(),
            "euclidean, average of directional means": (da.mean() + db.mean()) / 2,
        }

    cases = []
    for tn, tf in translations.items():
        cases.append(("translation", "-", tn, lambda tf=tf: ref + tf()))
    for rn, rf in rotations.items():
        cases.append(("rotation", rn, "-", lambda rf=rf: ref @ rf().T))
        for tn, tf in translations.items():
            cases.append(
                ("translation_rotation", rn, tn, lambda rf=rf, tf=tf: (ref + tf()) @ rf().T)
            )
    rows = []
    for config, rn, tn, make in cases:
        acc: dict[str, list[float]] = {}
        for _ in range(examples):
            for k, v in reductions(make()).items():
                acc.setdefault(k, []).append(float(v))
        for k, v in acc.items():
            rows.append(
                {
                    "config": config,
                    "rotation": rn,
                    "translation": tn,
                    "convention": k,
                    "value": float(np.mean(v)),
                }
            )
    return rows


# --------------------------------------------------------------------------------------------
# Figures (seed Fig. 6.4 and 6.6)
# --------------------------------------------------------------------------------------------


def plot_curves(results: list[dict], path: str) -> None:
    """Training curves of CD, EMD and l2 (curve set) per configuration; one PNG, rows = metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(r["loss"], r["variant"]) for r in results})
    fig, axes = plt.subplots(3, len(keys), figsize=(3.2 * len(keys), 6.6), squeeze=False, dpi=80)
    for j, (loss, variant) in enumerate(keys):
        for r in results:
            if (r["loss"], r["variant"]) != (loss, variant) or not r["curves"]:
                continue
            steps = [c["step"] for c in r["curves"]]
            for i, metric in enumerate(("cd", "emd", "l2")):
                values = [max(c[metric], 1e-8) for c in r["curves"]]  # log axis: clip zeros
                axes[i, j].plot(steps, values, label=r["config"], lw=1.2)
        for i, metric in enumerate(("CD", "EMD", "l2")):
            ax = axes[i, j]
            ax.set_yscale("log")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(metric)
            if i == 0:
                ax.set_title(f"{loss} loss, {variant}", fontsize=9)
            if i == 2:
                ax.set_xlabel("step")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_reconstructions(results: list[dict], path: str, max_points: int = 400) -> None:
    """Input (blue) versus reconstruction (red) 3D scatter of one held-out example per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(r["loss"], r["variant"]) for r in results})
    configs = [c for c in CONFIGS if any(r["config"] == c for r in results)]
    fig = plt.figure(figsize=(2.6 * len(configs), 2.6 * len(keys)), dpi=60)
    for i, key in enumerate(keys):
        for j, config in enumerate(configs):
            match = [
                r for r in results if (r["loss"], r["variant"]) == key and r["config"] == config
            ]
            if not match:
                continue
            ax = fig.add_subplot(len(keys), len(configs), i * len(configs) + j + 1, projection="3d")
            inp = np.asarray(match[0]["example"]["input"])[:max_points]
            rec = np.asarray(match[0]["example"]["reconstruction"])[:max_points]
            ax.scatter(*inp.T, s=1, c="tab:blue", label="input")
            ax.scatter(*rec.T, s=1, c="tab:red", label="reconstruction")
            ax.set_title(f"{config}\n{key[0]}/{key[1]}", fontsize=7)
            ax.tick_params(labelsize=5)
            lo, hi = np.minimum(inp.min(0), rec.min(0)), np.maximum(inp.max(0), rec.max(0))
            c, r = (lo + hi) / 2, (hi - lo).max() / 2 + 1e-3
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def results_markdown(report: dict) -> str:
    """The Markdown report of an ablation run (see ``experiments/box_ablation.py``)."""
    lines = [
        "# Box-manipulation ablation (seed section 6.3.1, Table 6.7)",
        "",
        f"Machine: {report['machine']}",
        f"Preset `{report['preset']}`, seed {report['seed']}, total time "
        f"{report['total_seconds'] / 60:.1f} min"
        + ("." if report.get("complete", True) else " (INCOMPLETE: interrupted; rerun resumes).")
        + (
            f" Load average (1 min) at start / end: {report['load_average']}."
            if "load_average" in report
            else ""
        )
        + (f" {report['note']}" if report.get("note") else ""),
        "",
        "Chamfer distance (CD): squared nearest-neighbour distances, mean in each direction, the "
        "two directions summed (PyTorch3D convention), on the full 1024-point clouds. EMD: exact "
        "assignment (scipy), mean euclidean matched distance (seed eq. 6.1), on the first "
        "examples of the held-out set. l2: distance between the clouds' means. Rotation error: "
        "median geodesic angle modulo the box's symmetries. Ratio = CD recon / CD input.",
        "",
        "| loss | row | config | CD input (ours) | CD input (seed) | CD recon (ours) | "
        "CD recon (seed) | ratio (ours) | ratio (seed) | EMD | l2 | rot err (deg, median) | "
        "trans err | train s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in report["runs"]:
        s = r["summary"]
        seed = SEED_TABLE_6_7[r["config"]]
        seed_ratio = seed["cd_recon"] / seed["cd_input"] if seed["cd_input"] else float("nan")
        ratio = f"{100 * s['ratio']:.2f}%" if np.isfinite(s["ratio"]) else "-"
        sr = f"{100 * seed_ratio:.1f}%" if np.isfinite(seed_ratio) else "-"
        lines.append(
            f"| {r['loss']} | {r['variant']} | {r['config']} | {s['cd_input']:.4f} | "
            f"{seed['cd_input']:.4f} | {s['cd_recon']:.5f} | {seed['cd_recon']:.4f} | {ratio} | "
            f"{sr} | {s['emd']:.4f} | {s['l2']:.4f} | {s['rot_err_deg_median']:.2f} | "
            f"{s['trans_err']:.4f} | {r['train_seconds']:.0f} |"
        )
    lines += [
        "",
        "Rows: **faithful** is the seed's plain architecture (PointNet, quaternion head, absolute "
        "translation, Adam at a constant learning rate, one pose). **improved** is our choice: "
        "6D rotation head, translation predicted relative to the input's centroid (minus the "
        "rotated centroid of the full reference), warmup+cosine learning rate, 6 pose "
        "hypotheses initialised at the 6 axis assignments of the box and trained "
        "winner-takes-all (min over hypotheses + 0.05 x mean), and at inference 24 test-time "
        "input rotations (the cube group, mapped back); of the 6 x 24 candidate poses the one "
        "whose posed full reference cloud has the smallest Chamfer distance to the input is "
        "kept. That selection uses only the input and the fixed reference, never the true pose. "
        "Step by step on the rotation configuration (Chamfer loss, 300 steps, batch 32 x 128, "
        "seed 0; ratio / median rotation error): one hypothesis 15.5% / 39 deg (250 steps, "
        "with an earlier version that gave the model the centroid of the reference subset); "
        "6 hypotheses 4.9% / 12.7 deg; + 6 test-time rotations 3.2% / 7.2 deg; + 24: 2.5% / "
        "5.0 deg.",
    ]
    lines += ["", "Settings per loss:", ""]
    for k, v in report["settings"].items():
        lines.append(f"- {k}: `{v}`")
    lines.append("- rows: " + "; ".join(f"`{v}`" for v in report["variants"]))
    lines += [
        "",
        "## Protocol check: mean CD input under alternative conventions",
        "",
        "Seed: translation 0.0832, rotation 0.0370, translation+rotation 0.1624. Ours (uniform "
        "rotations, U[-0.5, 0.5] translations, squared CD summed over both directions) is in the "
        "first rows; each row below changes one convention. Value / seed in brackets.",
        "",
        "| config | rotation | translation | convention | mean CD input | / seed |",
        "|---|---|---|---|---|---|",
    ]
    seeds = {k: v["cd_input"] for k, v in SEED_TABLE_6_7.items()}
    for p in report["protocol_check"]:
        lines.append(
            f"| {p['config']} | {p['rotation']} | {p['translation']} | {p['convention']} | "
            f"{p['value']:.4f} | {p['value'] / seeds[p['config']]:.2f} |"
        )
    lines += ["", *protocol_explanation(report["protocol_check"])]
    lines += ["", "![curves](curves.png)", "", "![reconstructions](reconstructions.png)", ""]
    return "\n".join(lines)


def protocol_explanation(rows: list[dict]) -> list[str]:
    """Markdown lines interpreting :func:`cd_input_conventions` against the seed's CD input."""
    seeds = {k: v["cd_input"] for k, v in SEED_TABLE_6_7.items()}
    out = ["**Which convention explains the gap?**", ""]
    for config in ("translation", "rotation", "translation_rotation"):
        cand = [r for r in rows if r["config"] == config]
        best = min(cand, key=lambda r: abs(np.log(r["value"] / seeds[config])))
        out.append(
            f"- {config}: closest is {best['convention']} (rotation {best['rotation']}, "
            f"translation {best['translation']}): {best['value']:.4f} vs seed {seeds[config]:.4f}."
        )

    def ours(config, conv="squared, sum of directional means (ours)"):
        for r in rows:
            ok_rot = r["rotation"] in ("haar", "-")
            ok_tr = r["translation"] in ("U[-0.5,0.5]", "-")
            if r["config"] == config and r["convention"] == conv and ok_rot and ok_tr:
                return r["value"]
        return float("nan")

    t, r, b = ours("translation"), ours("rotation"), ours("translation_rotation")
    st, sr, sb = seeds["translation"], seeds["rotation"], seeds["translation_rotation"]
    out += [
        "",
        f"Ratios between configurations do not depend on a constant factor (sum vs average of "
        f"the two directions, or any other rescaling): seed rotation/translation "
        f"{sr / st:.2f} and both/translation {sb / st:.2f}; ours {r / t:.2f} and {b / t:.2f}. "
        f"So no reduction convention alone reconciles all three values; the per-config "
        f"closest matches above need different conventions or rotation/translation "
        f"distributions for different rows. Our protocol follows the issue text (uniform SO(3) "
        f"rotations, U[-0.5, 0.5] translations, squared CD with the two directional means "
        f"summed; this check uses its own random draws, so it differs from the table by sampling "
        f"noise). The seed does not "
        f"state its convention, so the comparable figure is the ratio CD recon / CD input, "
        f"each measured in one convention.",
    ]
    return out
