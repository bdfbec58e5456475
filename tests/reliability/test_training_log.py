"""Fault injection: a training ``metrics.jsonl`` torn by a kill (issue 12, Deliver 4).

The run is a 3-parameter quadratic trained with the real :func:`repair_jax.train.fit` (orbax
checkpoints, resume, metrics log), so each test takes well under a second after compiling.
"""

import json
import os
import re
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from repair_jax.train import (
    METRICS_FILE,
    create_train_state,
    fit,
    make_optimizer,
    make_train_step,
    read_metrics,
)

STEPS = 4
TORN = '{"step": 3, "kind": "train", "loss": 0.12'  # a row cut off mid-write by SIGKILL


def _loss(model, params, batch, rng):
    del model, rng
    loss = jnp.sum((params["w"] - batch) ** 2)
    return loss, {}


@pytest.fixture(scope="module")
def setup():
    optimizer = make_optimizer(0.1, schedule="warmup_cosine", total_steps=STEPS, warmup_steps=1)
    return optimizer, make_train_step(None, _loss, optimizer)


def _fit(setup, workdir, **kw):
    optimizer, train_step = setup
    state = create_train_state({"w": jnp.zeros(3)}, optimizer)
    return fit(
        train_step=train_step,
        state=state,
        batch_fn=lambda k: jnp.full(3, float(k + 1)),
        rng=jax.random.PRNGKey(0),
        num_steps=STEPS,
        workdir=workdir,
        checkpoint_every=2,
        log_every=1,
        progress=False,
        **kw,
    )


def _append(workdir, text: str) -> str:
    path = os.path.join(workdir, METRICS_FILE)
    with open(path, "a") as f:
        f.write(text)
    return path


def test_torn_last_line_is_dropped_and_the_resume_works(setup, tmp_path):
    """training `metrics.jsonl` with a torn last line: dropped with a warning naming the file;
    the resume works, appends on a fresh line and ends with the uninterrupted run's result."""
    straight, straight_hist = _fit(setup, str(tmp_path / "a"))
    workdir = str(tmp_path / "b")
    _fit(setup, workdir, stop_after=2)  # checkpoint at step 2, rows of steps 1 and 2
    path = _append(workdir, TORN)  # killed while logging step 3
    with pytest.warns(RuntimeWarning, match=re.escape(f"{path}: dropped its torn last line")):
        assert [r["step"] for r in read_metrics(workdir)] == [1, 2]
    with pytest.warns(RuntimeWarning, match=re.escape(f"{path}: dropped its torn last line")):
        resumed, hist = _fit(setup, workdir)
    np.testing.assert_array_equal(np.asarray(resumed.params["w"]), straight.params["w"])
    assert [(r["step"], r["loss"]) for r in hist] == [(r["step"], r["loss"]) for r in straight_hist]
    with open(path) as f:
        lines = f.read().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [1, 2, 3, 4]  # every line whole
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the resume left a clean file: no warning any more
        assert [r["step"] for r in read_metrics(workdir)] == [1, 2, 3, 4]


def test_whole_last_row_without_newline_is_kept_and_not_glued(setup, tmp_path):
    """training `metrics.jsonl` with a torn last line: a row cut just before its newline is
    whole and kept; the resume starts its rows on a fresh line instead of gluing them on."""
    workdir = str(tmp_path / "w")
    _fit(setup, workdir, stop_after=2)
    path = os.path.join(workdir, METRICS_FILE)
    with open(path) as f:
        text = f.read()
    with open(path, "w") as f:
        f.write(text.rstrip("\n"))  # killed between the row of step 2 and its newline
    _, hist = _fit(setup, workdir)
    assert [r["step"] for r in hist] == [1, 2, 3, 4]
    with open(path) as f:
        assert [json.loads(line)["step"] for line in f] == [1, 2, 3, 4]


def test_bad_line_in_the_middle_is_an_error_naming_file_and_line(setup, tmp_path):
    """training `metrics.jsonl` with a torn last line: a bad line before the last is not a
    kill's tear; it stays an error naming the file and the line."""
    workdir = str(tmp_path / "w")
    _fit(setup, workdir, stop_after=2)
    path = _append(workdir, TORN + "\n" + '{"step": 9, "kind": "train", "loss": 1.0}\n')
    with pytest.raises(ValueError, match=re.escape(f"{path}: line 3 is not a metrics row")):
        read_metrics(workdir)
