"""End-to-end smoke test of experiments.box_ablation and checks of the box protocol, losses and
presets against independent references (scipy KD-trees, numpy)."""

import json
import os
from dataclasses import replace as dataclasses_replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.box_ablation import cli as box_ablation
from experiments.box_ablation import pose, presets
from experiments.box_ablation import run as box
from repair_jax.geometry import (
    apply_pose,
    box_symmetries,
    quat_multiply,
    quat_to_matrix,
    symmetric_quat_angle,
)


def _chamfer_kdtree(a, b) -> float:
    """Independent float64 Chamfer (squared NN distances, mean each way, summed): scipy."""
    from scipy.spatial import cKDTree

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float((cKDTree(b).query(a)[0] ** 2).mean() + (cKDTree(a).query(b)[0] ** 2).mean())


# Our Chamfer picks a neighbour within a relative 2**-(23 - 10) = 1.2e-4 of the nearest in
# squared distance (1024 points, packed keys), in float32: rtol 2e-4 against float64 scipy.
CD_RTOL = 2e-4


@pytest.mark.slow
def test_smoke_preset_writes_results_and_figures(tmp_path):
    out = str(tmp_path / "box")
    config = "translation_rotation"
    report = box_ablation.main(
        ["--preset", "smoke", "--configs", config, "--out", out, "--no-progress"]
    )
    for name in ("results.json", "results.md", "curves.png", "reconstructions.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    with open(os.path.join(out, "results.json")) as f:
        data = json.load(f)
    assert data["complete"] and len(data["runs"]) == 1
    assert report["runs"][0]["summary"] == data["runs"][0]["summary"]
    s, smoke = data["runs"][0]["summary"], presets.SMOKE.chamfer
    # CD input of the held-out set, recomputed independently from the same draws.
    ref = box.box_reference_cloud(1024, seed=0)
    t, q, _ = box.make_eval_set(ref, config, smoke.eval_examples, smoke.model_points, seed=0)
    inputs = np.asarray(apply_pose(jnp.asarray(ref), t, q))
    expected = np.mean([_chamfer_kdtree(x, ref) for x in inputs])
    np.testing.assert_allclose(s["cd_input"], expected, rtol=CD_RTOL)
    assert s["ratio"] == s["cd_recon"] / s["cd_input"]
    # The loop logged what the budget says: eval every curve_every steps and at the end, one
    # train row (log_every = min(10, iterations)) at the end.
    run = data["runs"][0]
    every, total = smoke.curve_every, smoke.iterations
    assert [c["step"] for c in run["curves"]] == list(range(every, total + 1, every))
    assert [r["step"] for r in run["train"]] == [total]
    # results.md renders the run's numbers (parsed back from its table row).
    md = open(os.path.join(out, "results.md")).read()
    row = next(
        line for line in md.splitlines() if line.startswith(f"| chamfer | improved | {config}")
    )
    cells = [c.strip() for c in row.strip("|").split("|")]
    np.testing.assert_allclose(float(cells[3]), s["cd_input"], atol=5e-5)
    np.testing.assert_allclose(float(cells[4]), box.SEED_TABLE_6_7[config]["cd_input"])
    np.testing.assert_allclose(float(cells[5]), s["cd_recon"], atol=5e-6)
    np.testing.assert_allclose(float(cells[7].rstrip("%")), 100 * s["ratio"], atol=5e-3)


def test_manipulated_input_matches_pose_and_translate_then_rotate_order():
    ref = box.box_reference_cloud(64, seed=0)
    key = jax.random.PRNGKey(0)
    t, q = box.sample_poses(key, "translation_rotation", (5,))
    t0, _ = box.sample_poses(key, "translation", (5,))  # same key -> same raw translation
    from repair_jax.geometry import rotate_points

    direct = rotate_points(jnp.asarray(ref)[None] + t0[:, None, :], q)
    np.testing.assert_allclose(apply_pose(jnp.asarray(ref), t, q), direct, atol=1e-5)
    assert float(jnp.abs(t0).max()) <= 0.5
    tn, qn = box.sample_poses(key, "none", (3,))
    np.testing.assert_array_equal(tn, 0.0)
    np.testing.assert_array_equal(qn, jnp.tile(jnp.array([1.0, 0, 0, 0]), (3, 1)))


def test_metrics_are_zero_for_the_true_pose_and_symmetric_poses():
    ref = box.box_reference_cloud(256, seed=0)
    t, q, _ = box.make_eval_set(ref, "translation_rotation", 4, 256, seed=0)
    t, q = np.asarray(t), np.asarray(q)
    per = box.evaluate_poses(ref, t, q, t, q, emd_examples=2)
    inputs = np.asarray(apply_pose(jnp.asarray(ref), t, q))
    expected = [_chamfer_kdtree(x, ref) for x in inputs]
    np.testing.assert_allclose(per["cd_input"], expected, rtol=CD_RTOL)
    np.testing.assert_allclose(per["cd_recon"], 0.0, atol=1e-8)
    np.testing.assert_allclose(per["rot_err_deg"], 0.0, atol=0.1)
    # A box symmetry (half-turn about the long axis) is not counted as a rotation error.
    q_sym = np.asarray(quat_multiply(jnp.asarray(q), box_symmetries()[3]))
    per_sym = box.evaluate_poses(ref, t, q, t, q_sym, emd_examples=0)
    np.testing.assert_allclose(per_sym["rot_err_deg"], 0.0, atol=0.1)
    assert np.all(per_sym["cd_recon"] < 0.01)  # the sampled box is only nearly symmetric


def test_bad_config_raises():
    with pytest.raises(ValueError, match="config must be one of"):
        box.sample_poses(jax.random.PRNGKey(0), "shear", (2,))


class _FixedHypotheses:
    """A stand-in pose model: the same ``K`` hypotheses for every input (``apply`` like Flax)."""

    def __init__(self, t, q):
        self.t, self.q = jnp.asarray(t), jnp.asarray(q)
        self.hypotheses = 1 if self.q.ndim == 1 else len(q)

    def apply(self, params, points, mask, ref_centroid=None):
        lead = points.shape[:-2]
        t = jnp.broadcast_to(self.t, (*lead, *self.t.shape)) + params
        return t, jnp.broadcast_to(self.q, (*lead, *self.q.shape))


_H = 0.5**0.5
_QS = [[_H, 0.0, 0.0, _H], [1.0, 0.0, 0.0, 0.0], [_H, _H, 0.0, 0.0]]  # Rz90, identity, Rx90


def test_predict_eval_picks_the_hypothesis_that_fits_the_input():
    ref = box.box_reference_cloud(128, seed=0)
    t, q, idx = box.make_eval_set(ref, "translation", 3, 64, seed=0)
    # Hypothesis 1 is the true pose of example 0 only; the others are far off.
    hyp_t = jnp.stack([t[0] + 0.3, t[0], t[0] - 0.3])
    model = _FixedHypotheses(hyp_t, jnp.asarray(_QS))
    tp, qp = box.predict_eval(model, 0.0, ref, t[:1], q[:1], idx[:1])
    np.testing.assert_allclose(tp[0], t[0], atol=1e-6)
    np.testing.assert_allclose(np.abs(qp[0]), [1.0, 0, 0, 0], atol=1e-6)


def test_multi_hypothesis_loss_is_min_plus_weighted_mean():
    ref = box.box_reference_cloud(64, seed=0)
    batch = box.make_batch_fn(ref, "none", 2, 32, seed=0)(0)
    model = _FixedHypotheses(jnp.zeros((3, 3)), jnp.asarray(_QS))
    loss_fn = pose.multi_hypothesis_loss("chamfer", mean_weight=0.1)
    loss_at = jax.jit(lambda p: loss_fn(model, p, batch, None))  # as in training
    loss, metrics = loss_at(0.0)
    from repair_jax.losses import chamfer_distance_batched

    @jax.jit  # one compilation for the three hypotheses
    def one(qk):
        return chamfer_distance_batched(apply_pose(batch.reference, jnp.zeros(3), qk), batch.points)

    d = [one(jnp.asarray(qk)) for qk in _QS]
    d = jnp.stack(d, -1)  # [B, K]; hypothesis 1 (identity) is exact
    np.testing.assert_allclose(d[:, 1], 0.0, atol=1e-7)
    expected = jnp.mean(jnp.min(d, -1) + 0.1 * jnp.mean(d, -1))
    np.testing.assert_allclose(loss, expected, rtol=1e-5)
    assert float(metrics["l2"]) < 1e-6
    # The gradient reaches the winning hypothesis (here via the shared translation offset).
    g = jax.jit(jax.grad(lambda p: loss_at(p)[0]))(0.01)
    assert np.isfinite(g) and g > 0
    with pytest.raises(ValueError, match="mean_weight"):
        pose.multi_hypothesis_loss("chamfer", mean_weight=-1.0)


def test_cube_rotations_are_the_24_distinct_axis_permutations_with_signs():
    rots = box.cube_rotations()
    assert rots.shape == (24, 4)
    np.testing.assert_allclose(rots[0], [1.0, 0, 0, 0], atol=1e-7)
    m = np.asarray(quat_to_matrix(jnp.asarray(rots)))
    np.testing.assert_allclose(np.abs(m), np.round(np.abs(m)), atol=1e-6)  # signed permutations
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-6)
    flat = np.round(m.reshape(24, 9)).astype(int)
    assert len({tuple(r) for r in flat}) == 24


def test_test_time_rotations_recover_a_cube_rotation_the_model_cannot_see():
    # A model that always answers "identity" is right only for the view A x = reference.
    ref = box.box_reference_cloud(128, seed=0)
    q_true = box.cube_rotations()[7:8]
    t_true = np.zeros((1, 3), np.float32)
    idx = np.arange(64)[None]
    model = _FixedHypotheses(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]))
    t1, q1 = box.predict_eval(model, 0.0, ref, t_true, q_true, idx, test_rotations=1)
    t24, q24 = box.predict_eval(model, 0.0, ref, t_true, q_true, idx, test_rotations=24)
    sym = box_symmetries()
    assert float(symmetric_quat_angle(jnp.asarray(q1), jnp.asarray(q_true), sym)[0]) > 1.0
    assert float(symmetric_quat_angle(jnp.asarray(q24), jnp.asarray(q_true), sym)[0]) < 1e-3
    with pytest.raises(ValueError, match="test_rotations"):
        box.predict_eval(model, 0.0, ref, t_true, q_true, idx, test_rotations=25)


def test_pose_loss_is_the_mean_over_valid_examples():
    # Example 1 is padding (valid False): the loss and l2 are those of example 0 alone.
    ref = box.box_reference_cloud(64, seed=0)
    batch = box.make_batch_fn(ref, "translation", 2, 32, seed=0)(0)
    batch = batch.replace(valid=jnp.array([True, False]))
    shift = jnp.array([0.05, -0.02, 0.01])
    model = _FixedHypotheses(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]))  # identity pose + params
    loss, metrics = pose.pose_loss("chamfer")(model, shift, batch, None)
    recon = np.asarray(batch.reference[0]) + np.asarray(shift)
    points = np.asarray(batch.points[0])
    np.testing.assert_allclose(float(loss), _chamfer_kdtree(recon, points), rtol=1e-4)
    l2 = np.linalg.norm(recon.mean(0) - points.mean(0))
    np.testing.assert_allclose(float(metrics["l2"]), l2, rtol=1e-5)
    # The EMD variant takes the Sinkhorn settings object; exact EMD is its reference.
    from repair_jax.losses import SinkhornSettings, exact_emd

    emd, _ = pose.pose_loss("emd", SinkhornSettings(num_iters=400))(model, shift, batch, None)
    np.testing.assert_allclose(float(emd), exact_emd(recon, points), rtol=0.01)


def test_presets_are_the_documented_budgets():
    # Each preset is built by a function (its docstring: command, time, result); PRESETS holds
    # what they build.
    for name in ("smoke", "default", "paper"):
        assert presets.PRESETS[name] == getattr(presets, name)()
    assert presets.PAPER.chamfer.iterations == 50_000 == presets.PAPER.emd.iterations
    # The CLI picks the preset and applies the flags' overrides to both losses.
    args = box_ablation.parse_args(["--preset", "smoke", "--iterations", "3", "--loss", "both"])
    losses, variants, settings = box_ablation._choices(args, presets.SMOKE)
    assert losses == ("chamfer", "emd") and [v.name for v in variants] == ["improved"]
    assert settings["chamfer"] == dataclasses_replace(presets.SMOKE.chamfer, iterations=3)
    assert settings["emd"] == dataclasses_replace(presets.SMOKE.emd, iterations=3)
