"""The seed's box experiment (section 6.3.1, Fig. 6.4-6.7, Table 6.7): protocol, metrics, training.

A fixed reference cloud is sampled from a box mesh (extents ``[0.2, 0.4, 1.0]``, centred at the
origin). Each example draws a manipulation, the model sees the manipulated cloud, predicts a
pose, and the pose applied to the reference is scored against the input.

Configurations (the ground-truth pose ``(t, q)`` is such that ``input = R(q) ref + t``):

* ``none``: identity, ``(0, 0, 0, 1, 0, 0, 0)``.
* ``translation``: ``t0 ~ U[-0.5, 0.5]^3``, pose ``(t0, identity)``.
* ``rotation``: ``q`` uniform on SO(3), pose ``(0, q)``.
* ``translation_rotation``: translate by ``t0`` first, then rotate about the origin:
  ``input = R (ref + t0)``, i.e. pose ``(R t0, q)`` (the seed's order).

The batch of step ``k`` depends only on ``(seed, k)`` (``jax.random.fold_in``). One run
(:func:`run_box`) trains a :class:`Variant` on one configuration with one loss under a
:class:`RunSettings` budget; the losses are in ``pose``, the presets in ``presets``, the report
and the protocol check in ``report``.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.box_ablation import select
from experiments.box_ablation.pose import (  # noqa: F401 (cube_rotations: part of this API)
    PoseBatch,
    cube_rotations,
    multi_hypothesis_loss,
    pose_loss,
    predict_eval,
)
from repair_jax import losses
from repair_jax.geometry import (
    apply_pose,
    box_symmetries,
    quat_to_matrix,
    random_quaternion,
    symmetric_quat_angle,
)
from repair_jax.nn.pointnet import PointNetPose
from repair_jax.train import create_train_state, fit, make_optimizer, make_train_step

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
      select_last: also evaluate the params of the best (lowest mean CD) of the last this many
        curve-set evaluations (:mod:`experiments.box_ablation.select`; 0: final params only).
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
    select_last: int = 0


def _curve_eval_fn(
    model, reference, config, settings: RunSettings, seed: int, test_rotations: int = 1
):
    t, q, idx = make_eval_set(
        reference, config, settings.curve_examples, settings.model_points, seed + 1
    )
    t_np, q_np, idx_np = np.asarray(t), np.asarray(q), np.asarray(idx)
    n_emd = min(settings.curve_examples, 8)
    cd_input = float(np.mean(_cloud_metrics(reference, t_np, q_np, t_np, q_np)[0]["cd_input"]))

    def eval_fn(state):
        tp, qp = predict_eval(
            model, state.params, reference, t, q, idx, test_rotations=test_rotations
        )
        m, inp, rec = _cloud_metrics(reference, t_np, q_np, tp, qp)
        inp, rec = np.asarray(inp), np.asarray(rec)
        # EMD curve on the model's subsets (exact assignment of model_points points: cheap).
        emd = [losses.exact_emd(rec[i][idx_np[i]], inp[i][idx_np[i]]) for i in range(n_emd)]
        row = {
            "cd": float(np.mean(m["cd_recon"])),
            "emd": float(np.mean(emd)),
            "l2": float(np.mean(m["l2"])),
            "rot_err_deg": float(np.median(m["rot_err_deg"])),
        }
        if cd_input > 0:  # the validation ratio (undefined for "none")
            row["ratio"] = row["cd"] / cd_input
        return row

    return eval_fn


def _model(variant: Variant, settings: RunSettings) -> PointNetPose:
    return PointNetPose(
        rotation=variant.rotation,
        translation_mode=variant.translation_mode,
        feature_dim=settings.feature_dim,
        hypotheses=variant.hypotheses,
    )


def _loss_fn(reference: np.ndarray, loss: str, variant: Variant, settings: RunSettings):
    """The training loss of a row: :func:`pose_loss` for the seed's single absolute pose, else
    :func:`multi_hypothesis_loss` given the full reference's centroid (a constant, as at
    evaluation). EMD: Sinkhorn with ``settings.sinkhorn_iters`` iterations."""
    sinkhorn = losses.SinkhornSettings(num_iters=settings.sinkhorn_iters) if loss == "emd" else None
    if variant.hypotheses > 1 or variant.translation_mode == "centroid":
        centroid = np.mean(reference, axis=0)
        return multi_hypothesis_loss(loss, variant.mean_weight, centroid, sinkhorn=sinkhorn)
    return pose_loss(loss, sinkhorn)


def _run_config(config: str, loss: str, variant: Variant, settings: RunSettings, seed: int):
    """The ``config.json`` of a run's workdir: a resume with other settings raises."""
    return {
        "config": config,
        "loss": loss,
        # test_rotations only changes the evaluation, not the checkpoints.
        "variant": {k: v for k, v in dataclasses.asdict(variant).items() if k != "test_rotations"},
        "settings": dataclasses.asdict(settings),
        "seed": seed,
    }


def _train(reference, config, loss, variant, settings, *, seed, workdir, progress, selector=None):
    """Train (or resume) one run. -> ``(model, state, history, train_seconds)``.

    ``selector``: a :class:`select.ValidationSelector` offered every curve evaluation."""
    model = _model(variant, settings)
    batch_fn = make_batch_fn(reference, config, settings.batch_size, settings.model_points, seed)
    first = batch_fn(0)
    params = model.init(jax.random.PRNGKey(seed), first.points, first.mask)
    optimizer = make_optimizer(
        settings.learning_rate,
        schedule=variant.schedule,
        total_steps=settings.iterations,
        warmup_steps=max(settings.iterations // 20, 1),
    )
    train_step = make_train_step(model, _loss_fn(reference, loss, variant, settings), optimizer)
    eval_fn = _curve_eval_fn(model, reference, config, settings, seed, variant.test_rotations)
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
        eval_fn=eval_fn if selector is None else selector.wrap(eval_fn),
        eval_every=settings.curve_every,
        config=_run_config(config, loss, variant, settings, seed),
        progress=progress,
        desc=f"{loss}/{variant.name}/{config}",
    )
    return model, state, history, time.perf_counter() - start


def _evaluate(model, params, reference, config, variant: Variant, settings: RunSettings, seed):
    """Held-out metrics of a trained model. -> ``(summary, example)`` with ``example`` the input
    and reconstruction ``[N, 3]`` lists of the first held-out manipulation (Fig. 6.6)."""
    t, q, idx = make_eval_set(
        reference, config, settings.eval_examples, settings.model_points, seed
    )
    tp, qp = predict_eval(
        model, params, reference, t, q, idx, test_rotations=variant.test_rotations
    )
    per = evaluate_poses(
        reference, np.asarray(t), np.asarray(q), tp, qp, settings.emd_eval_examples
    )
    inp = np.asarray(apply_pose(jnp.asarray(reference), t[0], q[0]))
    rec = np.asarray(apply_pose(jnp.asarray(reference), tp[0], qp[0]))
    return summarize(per), {"input": inp.tolist(), "reconstruction": rec.tolist()}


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

    Args:
      reference: ``[N, 3]`` float32, the box cloud (:func:`box_reference_cloud`).
      config: one of :data:`CONFIGS`.  loss: ``"chamfer"`` or ``"emd"``.

    Returns:
      dict with ``summary`` (:func:`summarize`, final params), ``curves`` (eval rows on the
      validation set: step, cd, emd, l2, rot_err_deg (median), ratio), ``train`` (train rows:
      step, loss, l2), ``train_seconds``, and ``example``: input and reconstruction ``[N, 3]``
      lists of the first held-out example (for Fig. 6.6). With ``settings.select_last``, also
      ``selected``: ``{"step", "validation" (its curve row), "summary"}``, the test metrics of
      the params of the best of the last ``select_last`` validation evaluations
      (:mod:`experiments.box_ablation.select`).
    """
    selector = None
    if settings.select_last:
        steps = select.window_steps(settings.iterations, settings.curve_every, settings.select_last)
        selector = select.ValidationSelector(steps, workdir=workdir)
    model, state, history, train_seconds = _train(
        reference,
        config,
        loss,
        variant,
        settings,
        seed=seed,
        workdir=workdir,
        progress=progress,
        selector=selector,
    )
    summary, example = _evaluate(model, state.params, reference, config, variant, settings, seed)
    curves = [r for r in history if r.get("kind") == "eval"]
    out = {
        "config": config,
        "loss": loss,
        "variant": variant.name,
        "summary": summary,
        "curves": curves,
        "train": [
            {"step": r["step"], "loss": r["loss"], "l2": r["l2"]}
            for r in history
            if r.get("kind") == "train"
        ],
        "train_seconds": train_seconds,
        "example": example,
    }
    if selector is not None:
        params = selector.params_for(curves)
        chosen, _ = _evaluate(model, params, reference, config, variant, settings, seed)
        out["selected"] = {
            "step": selector.row["step"],
            "validation": selector.row,
            "summary": chosen,
        }
    return out
