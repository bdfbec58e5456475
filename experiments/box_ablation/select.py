"""Choosing a run's params on the validation set: the best of its last few curve evaluations.

The curve set of a run (``make_eval_set(..., seed + 1)``, keys ``seed + 1 + 10**6``) is a
validation set, disjoint from the held-out test set (keys ``seed + 10**6``). Under the seed's
constant learning rate the validation CD swings from one evaluation to the next, so besides the
final params a run can also report the params of the evaluation with the lowest validation CD
among its last ``last`` evaluations. The choice is made on validation rows only; the test set
then scores both.

* :func:`eval_steps`, :func:`window_steps`: where :func:`repair_jax.train.fit` evaluates.
* :func:`choose`: the chosen row of an eval history (pure; what the report states).
* :class:`ValidationSelector`: keeps a host copy of the params of that row while training.
"""

from __future__ import annotations

import json
import os

import flax.serialization
import jax
import numpy as np

SELECTION_KEY = "cd"
"""The validation metric minimised: mean CD recon on the curve set (the same order as the
validation ratio, whose CD input is a constant of the set, and defined for ``none`` too)."""


def eval_steps(num_steps: int, eval_every: int) -> list[int]:
    """The steps at which ``fit(num_steps=..., eval_every=...)`` evaluates: every
    ``eval_every`` steps below ``num_steps``, and at ``num_steps``."""
    if num_steps < 1 or eval_every < 1:
        raise ValueError(f"num_steps and eval_every must be >= 1, got {num_steps}, {eval_every}")
    return [*range(eval_every, num_steps, eval_every), num_steps]


def window_steps(num_steps: int, eval_every: int, last: int) -> tuple[int, ...]:
    """The steps of the last ``last`` evaluations of a run (fewer if it has fewer)."""
    if last < 1:
        raise ValueError(f"last must be >= 1, got {last}")
    return tuple(eval_steps(num_steps, eval_every)[-last:])


def choose(evals: list[dict], steps, key: str = SELECTION_KEY) -> dict:
    """The row of ``evals`` (``{"step", key, ...}`` validation rows) with the smallest ``key``
    among those at ``steps``; the earliest on ties. Raises ``ValueError`` if none is there."""
    window = [r for r in evals if r["step"] in set(steps)]
    if not window:
        raise ValueError(f"no evaluation at steps {tuple(steps)}")
    return min(window, key=lambda r: r[key])


class ValidationSelector:
    """Keeps the params of the best validation evaluation at ``steps`` (as :func:`choose`).

    :meth:`wrap` an ``eval_fn(state) -> row`` for :func:`repair_jax.train.fit`: each row at a
    window step that improves on the best so far stores a host copy of ``state.params`` (the
    train step donates the state, so a reference would not survive). With a ``workdir`` the
    copy is also written there (``selected.msgpack`` + ``selected.json``), so a resumed run
    keeps a choice made before it was killed.
    """

    def __init__(self, steps, *, key: str = SELECTION_KEY, workdir: str | None = None):
        self.steps = tuple(steps)
        self.key = key
        self.workdir = workdir
        self.row: dict | None = None
        self.params = None
        if workdir is not None and os.path.exists(self._path("json")):
            with open(self._path("json")) as f:
                self.row = json.load(f)
            with open(self._path("msgpack"), "rb") as f:
                self.params = flax.serialization.msgpack_restore(f.read())

    def _path(self, ext: str) -> str:
        return os.path.join(self.workdir, f"selected.{ext}")

    def offer(self, step: int, row: dict, params) -> None:
        """Record ``params`` if ``step`` is in the window and ``row[key]`` beats the best."""
        if step not in self.steps or (self.row is not None and row[self.key] >= self.row[self.key]):
            return
        self.row = {"step": step, **row}
        host = jax.tree.map(np.array, jax.device_get(params))  # a copy, not a view
        self.params = flax.serialization.to_state_dict(host)
        if self.workdir is not None:
            os.makedirs(self.workdir, exist_ok=True)
            with open(self._path("msgpack"), "wb") as f:
                f.write(flax.serialization.msgpack_serialize(self.params))
            with open(self._path("json"), "w") as f:
                json.dump(self.row, f)

    def wrap(self, eval_fn):
        """``eval_fn`` that also offers each evaluated state's params."""

        def selecting_eval_fn(state):
            row = eval_fn(state)
            self.offer(int(state.step), row, state.params)
            return row

        return selecting_eval_fn

    def params_for(self, evals: list[dict]):
        """The kept params, checked to be those of :func:`choose` on the run's ``evals``."""
        chosen = choose(evals, self.steps, self.key)
        if self.row is None or self.row["step"] != chosen["step"]:
            raise RuntimeError(
                f"kept params of step {self.row and self.row['step']}, but the history chooses "
                f"step {chosen['step']} (selected.* removed from a resumed run?)"
            )
        return self.params
