"""Tests of repair_jax.train: loss falls, resume equals uninterrupted, corrupt checkpoints,
no recompilation, config mismatch, loss names."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.box_ablation.pose import pose_loss
from experiments.box_ablation.run import box_reference_cloud, make_batch_fn
from repair_jax.losses import SinkhornSettings, distance_fn
from repair_jax.nn.pointnet import PointNetPose
from repair_jax.train import (
    CheckpointError,
    create_train_state,
    fit,
    make_optimizer,
    make_train_step,
    read_metrics,
)

STEPS = 6


@pytest.fixture(scope="module")
def setup():
    reference = box_reference_cloud(256, seed=0)
    model = PointNetPose(
        rotation="6d", translation_mode="absolute", feature_dim=32, backbone=(16, 16), hidden=(32,)
    )
    batch_fn = make_batch_fn(reference, "translation", batch_size=8, model_points=64, seed=0)
    first = batch_fn(0)
    params = jax.jit(model.init)(jax.random.PRNGKey(0), first.points, first.mask)  # one program
    optimizer = make_optimizer(3e-3, schedule="warmup_cosine", total_steps=STEPS, warmup_steps=1)
    train_step = make_train_step(model, pose_loss("chamfer"), optimizer)
    return model, params, optimizer, train_step, batch_fn


def _fresh(setup):
    _, params, optimizer, _, _ = setup
    return create_train_state(jax.tree.map(jnp.copy, params), optimizer)


def _fit(setup, workdir, num_steps, **kw):
    _, _, _, train_step, batch_fn = setup
    return fit(
        train_step=train_step,
        state=_fresh(setup),
        batch_fn=batch_fn,
        rng=jax.random.PRNGKey(1),
        num_steps=num_steps,
        workdir=workdir,
        checkpoint_every=2,
        log_every=1,
        progress=False,
        **kw,
    )


@pytest.mark.slow
def test_loss_falls_on_a_smoke_run():
    reference = box_reference_cloud(256, seed=0)
    model = PointNetPose(rotation="6d", feature_dim=32, backbone=(16, 16), hidden=(32,))
    batch_fn = make_batch_fn(reference, "translation", 16, 64, seed=0)
    first = batch_fn(0)
    params = jax.jit(model.init)(jax.random.PRNGKey(0), first.points, first.mask)  # one program
    optimizer = make_optimizer(1e-2)
    step = make_train_step(model, pose_loss("chamfer"), optimizer)
    state, hist = fit(
        train_step=step,
        state=create_train_state(params, optimizer),
        batch_fn=batch_fn,
        rng=jax.random.PRNGKey(0),
        num_steps=40,
        log_every=10,
        progress=False,
    )
    losses = [h["loss"] for h in hist]
    assert int(state.step) == 40
    assert losses[-1] < 0.5 * losses[0], losses


@pytest.mark.slow  # kill-and-resume: three fits with orbax checkpoints
def test_resume_after_kill_equals_uninterrupted_run(setup, tmp_path):
    straight, _ = _fit(setup, str(tmp_path / "a"), STEPS)
    # "Kill" after 4 steps (checkpoint at step 3), then run again to the end.
    killed, _ = _fit(setup, str(tmp_path / "b"), STEPS, stop_after=4)
    assert int(killed.step) == 4
    resumed, hist = _fit(setup, str(tmp_path / "b"), STEPS)
    assert int(resumed.step) == STEPS
    for a, b in zip(jax.tree.leaves(straight.params), jax.tree.leaves(resumed.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # The history survives the resume: every step logged once (re-logged step 4 deduplicated).
    steps = [h["step"] for h in hist if h["kind"] == "train"]
    assert steps == list(range(1, STEPS + 1))
    a_hist = read_metrics(str(tmp_path / "a"))
    np.testing.assert_allclose([h["loss"] for h in hist], [h["loss"] for h in a_hist], rtol=1e-6)


@pytest.mark.slow  # the guard of the kill-and-resume test above: two fits with orbax checkpoints
def test_resume_differs_from_fresh_start(setup, tmp_path):
    # Guard against a resume test that passes because nothing was restored: a fresh state
    # trained from step 2 (rather than restored) would give different params.
    s_full, _ = _fit(setup, str(tmp_path / "a"), 4)  # checkpoint at 3, final 4
    _, _, _, train_step, batch_fn = setup
    state = _fresh(setup)
    for k in range(2):
        state, _ = train_step(state, batch_fn(k + 2), jax.random.PRNGKey(1))
    diff = max(
        float(jnp.max(jnp.abs(a - b)))
        for a, b in zip(jax.tree.leaves(s_full.params), jax.tree.leaves(state.params), strict=True)
    )
    assert diff > 1e-6


def test_corrupt_checkpoint_gives_clear_error(setup, tmp_path):
    workdir = str(tmp_path / "w")
    _fit(setup, workdir, 3)
    ckpt = os.path.join(workdir, "checkpoints", "3")
    assert os.path.isdir(ckpt)
    for root, _, files in os.walk(ckpt):
        for name in files:
            with open(os.path.join(root, name), "wb") as f:
                f.write(b"garbage")
    with pytest.raises(CheckpointError, match="checkpoints/3"):
        _fit(setup, workdir, 4)


def test_config_mismatch_on_resume_raises_and_keeps_files(setup, tmp_path):
    workdir = str(tmp_path / "w")
    _fit(setup, workdir, 2, config={"lr": 1})
    with open(os.path.join(workdir, "notes.txt"), "w") as f:
        f.write("mine")
    with pytest.raises(ValueError, match="different configuration"):
        _fit(setup, workdir, 4, config={"lr": 2})
    with open(os.path.join(workdir, "notes.txt")) as f:
        assert f.read() == "mine"
    with open(os.path.join(workdir, "config.json")) as f:
        assert json.load(f) == {"lr": 1}


def test_no_recompilation_across_steps(setup):
    _, _, _, _, batch_fn = setup
    model, params, optimizer, _, _ = setup
    step = make_train_step(model, pose_loss("chamfer"), optimizer)
    state = create_train_state(jax.tree.map(jnp.copy, params), optimizer)
    state, _ = step(state, batch_fn(0), jax.random.PRNGKey(0))
    before = step._cache_size()
    for k in range(1, 4):
        state, metrics = step(state, batch_fn(k), jax.random.PRNGKey(0))
    assert step._cache_size() == before == 1
    assert set(metrics) >= {"loss", "grad_norm", "l2"}


def test_emd_loss_trains_one_step_and_bad_names_raise(setup):
    model, params, optimizer, _, batch_fn = setup
    step = make_train_step(model, pose_loss("emd", SinkhornSettings(num_iters=10)), optimizer)
    state, metrics = step(
        create_train_state(jax.tree.map(jnp.copy, params), optimizer),
        batch_fn(0),
        jax.random.PRNGKey(0),
    )
    assert np.isfinite(float(metrics["loss"])) and float(metrics["loss"]) > 0
    with pytest.raises(ValueError, match="'chamfer', 'chamfer_l1' or 'emd'"):
        distance_fn("l1")
    with pytest.raises(ValueError, match="schedule"):
        make_optimizer(1e-3, schedule="step")


def test_training_seconds_sums_resumed_calls():
    from repair_jax.train import training_seconds

    one = [{"step": 10, "time_s": 3.0}, {"step": 20, "time_s": 5.0}, {"step": 20, "kind": "eval"}]
    again = [{"step": 30, "time_s": 2.0}, {"step": 40, "time_s": 4.5}]
    assert training_seconds(one) == 5.0
    assert training_seconds(one + again) == 9.5
    assert training_seconds([]) == 0.0


def test_fit_logs_evaluates_and_checkpoints_on_schedule(setup, tmp_path):
    # 5 steps, every 2: train rows and evals at 2, 4 and the end (5); checkpoints at 2, 4 and 5,
    # the last `keep=2` kept. eval_fn sees the state of the step it is logged at.
    workdir = str(tmp_path / "w")
    _, _, _, train_step, batch_fn = setup
    state, hist = fit(
        train_step=train_step,
        state=_fresh(setup),
        batch_fn=batch_fn,
        rng=jax.random.PRNGKey(1),
        num_steps=5,
        workdir=workdir,
        checkpoint_every=2,
        log_every=2,
        eval_fn=lambda s: {"step_seen": int(s.step)},
        eval_every=2,
        progress=False,
    )
    assert int(state.step) == 5
    assert [h["step"] for h in hist if h["kind"] == "train"] == [2, 4, 5]
    assert [(h["step"], h["step_seen"]) for h in hist if h["kind"] == "eval"] == [
        (2, 2),
        (4, 4),
        (5, 5),
    ]
    assert sorted(os.listdir(os.path.join(workdir, "checkpoints"))) == ["4", "5"]
    # Without a workdir the same history is kept in memory.
    _, mem = fit(
        train_step=train_step,
        state=_fresh(setup),
        batch_fn=batch_fn,
        rng=jax.random.PRNGKey(1),
        num_steps=5,
        log_every=2,
        progress=False,
    )
    np.testing.assert_allclose(
        [h["loss"] for h in mem], [h["loss"] for h in hist if h["kind"] == "train"], rtol=1e-6
    )


def _updates(optimizer, steps: int) -> list[np.ndarray]:
    """The first ``steps`` Adam updates of a 2-parameter tree under a fixed gradient."""
    params = {"w": jnp.ones(2)}
    state, out = optimizer.init(params), []
    for _ in range(steps):
        updates, state = optimizer.update({"w": jnp.array([0.5, -2.0])}, state, params)
        out.append(np.asarray(updates["w"]))
    return out


def test_warmup_cosine_is_unchanged_when_the_run_outlasts_its_warmup():
    # total_steps > warmup_steps: exactly optax's schedule with the given warmup, bit for bit.
    import optax

    for total, warmup in ((6, 1), (300, 15), (3, 2)):
        ours = make_optimizer(
            2e-3, schedule="warmup_cosine", total_steps=total, warmup_steps=warmup
        )
        lr = optax.warmup_cosine_decay_schedule(0.0, 2e-3, warmup, total, 2e-3 * 0.01)
        for a, b in zip(_updates(ours, 4), _updates(optax.adam(lr), 4), strict=True):
            np.testing.assert_array_equal(a, b)


def test_warmup_cosine_takes_any_step_count_of_one_or_more():
    # total_steps <= warmup_steps: the warmup shrinks to total_steps // 2 (documented rule).
    import optax

    for total, warmup in ((1, 1), (1, 100), (2, 2), (5, 40)):
        ours = make_optimizer(
            1e-3, schedule="warmup_cosine", total_steps=total, warmup_steps=warmup
        )
        lr = optax.warmup_cosine_decay_schedule(0.0, 1e-3, total // 2, total, 1e-3 * 0.01)
        got, want = _updates(ours, total), _updates(optax.adam(lr), total)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
        assert np.all(np.isfinite(got)) and np.any(np.asarray(got) != 0)  # it does train
    for total in (0, -5, None):
        with pytest.raises(ValueError, match="total_steps >= 1"):
            make_optimizer(1e-3, schedule="warmup_cosine", total_steps=total, warmup_steps=1)
    with pytest.raises(ValueError, match="warmup_steps must be >= 0"):
        make_optimizer(1e-3, schedule="warmup_cosine", total_steps=5, warmup_steps=-1)
