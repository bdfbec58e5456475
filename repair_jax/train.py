"""Training: a train state, one jitted optax step, and a resumable loop with orbax checkpoints.

* :class:`TrainState` holds ``step``, ``params`` and ``opt_state`` (a pytree; donated to the step).
* :func:`make_train_step` builds ``train_step(state, batch, rng) -> (state, metrics)``, jitted,
  with the state donated and ``rng`` folded with ``state.step`` (so the randomness of step ``k``
  depends only on ``(rng, k)``).
* :func:`make_optimizer`: Adam, constant or warmup+cosine, optional gradient clipping.
* :func:`fit` is the plain Python loop: a tqdm bar, orbax checkpoints every ``checkpoint_every``
  steps in ``workdir/checkpoints`` (last ``keep`` kept), automatic resume from the latest one,
  and metrics appended to ``workdir/metrics.jsonl`` (so curves survive resumes; a torn last
  line left by a kill is dropped with a warning). The batch of step ``k`` must come from
  ``batch_fn(k)`` depending only on ``(seed, k)``; then a killed run that is started again ends
  with exactly the result of an uninterrupted run.
* ``fit(..., mesh=parallel.data_mesh())`` trains data-parallel over the mesh's devices, in one
  process or in every process of a ``jax.distributed`` run: the state is replicated, each
  process's ``batch_fn(k)`` returns only its rows of the global batch
  (:func:`repair_jax.parallel.process_rows`) and the gradient all-reduce is jit's. Every
  process saves the orbax checkpoint (orbax writes it once) and resumes from it; only process
  0 writes ``metrics.jsonl`` and ``config.json``.

Only the generic loop lives here; losses and batches belong to their experiments (the box
experiment's pose loss is ``experiments.box_ablation.pose``, the repair loss
``repair_jax.repair``).
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
import orbax.checkpoint as ocp

from repair_jax import parallel
from repair_jax.checkpoint import CheckpointError  # noqa: F401  (raised here)

Batch = Any
LossFn = Callable[..., tuple[jax.Array, dict[str, jax.Array]]]


@flax.struct.dataclass
class TrainState:
    """Everything that changes during training.

    Fields:
      step: ``[]`` int32, the number of steps taken.
      params: the model's parameter pytree (float32 leaves).
      opt_state: the optax optimizer state pytree.
    """

    step: jax.Array
    params: Any
    opt_state: Any


def create_train_state(params: Any, optimizer: optax.GradientTransformation) -> TrainState:
    """A state at step 0 for ``params`` (a pytree) and ``optimizer``."""
    return TrainState(
        step=jnp.zeros((), jnp.int32), params=params, opt_state=optimizer.init(params)
    )


def make_optimizer(
    learning_rate: float,
    *,
    schedule: str = "constant",
    total_steps: int | None = None,
    warmup_steps: int = 0,
    final_fraction: float = 0.01,
    clip_norm: float | None = None,
) -> optax.GradientTransformation:
    """Adam with a constant or warmup+cosine learning rate, optionally with gradient clipping.

    Args:
      learning_rate: peak learning rate.
      schedule: ``"constant"`` or ``"warmup_cosine"`` (linear warmup over ``warmup_steps``
        from 0, cosine decay to ``final_fraction * learning_rate`` at ``total_steps``).
      total_steps: required for ``"warmup_cosine"``; any count of 1 or more. A run too short
        for its warmup (``total_steps <= warmup_steps``) warms up over ``total_steps // 2``
        steps instead (0 for a 1-step run: that one step uses the peak rate), so it still
        decays; longer runs use ``warmup_steps`` unchanged.
      warmup_steps: 0 or more.
      clip_norm: clip the global gradient norm to this value (None: no clipping).
    """
    if schedule == "constant":
        lr = learning_rate
    elif schedule == "warmup_cosine":
        if total_steps is None or total_steps < 1:
            raise ValueError(f"warmup_cosine needs total_steps >= 1, got {total_steps}")
        if warmup_steps < 0:
            raise ValueError(f"warmup_steps must be >= 0, got {warmup_steps}")
        if total_steps <= warmup_steps:
            warmup_steps = total_steps // 2
        lr = optax.warmup_cosine_decay_schedule(
            init_value=0.0,
            peak_value=learning_rate,
            warmup_steps=warmup_steps,
            decay_steps=total_steps,
            end_value=learning_rate * final_fraction,
        )
    else:
        raise ValueError(f"schedule must be 'constant' or 'warmup_cosine', got {schedule!r}")
    adam = optax.adam(lr)
    return optax.chain(optax.clip_by_global_norm(clip_norm), adam) if clip_norm else adam


def make_train_step(
    model, loss_fn: LossFn, optimizer: optax.GradientTransformation, *, donate: bool = True
) -> Callable[[TrainState, Batch, jax.Array], tuple[TrainState, dict[str, jax.Array]]]:
    """One jitted optimisation step.

    Args:
      model: a Flax module (static; passed to ``loss_fn``).
      loss_fn: ``loss_fn(model, params, batch, rng) -> (scalar loss, metrics dict)``.
      optimizer: an optax transformation (the one the state was created with).
      donate: donate the input state's buffers (the caller must not reuse it).

    Returns:
      ``train_step(state, batch, rng) -> (new_state, metrics)``; ``rng`` is folded with
      ``state.step``; metrics hold ``loss``, ``grad_norm`` and ``loss_fn``'s metrics (scalars).
      A batch of the same shapes and dtypes never recompiles.
    """

    def train_step(state: TrainState, batch: Batch, rng: jax.Array):
        rng = jax.random.fold_in(rng, state.step)
        grad_fn = jax.value_and_grad(lambda p: loss_fn(model, p, batch, rng), has_aux=True)
        (loss, metrics), grads = grad_fn(state.params)
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = {"loss": loss, "grad_norm": optax.tree.norm(grads), **metrics}
        new_state = TrainState(step=state.step + 1, params=params, opt_state=opt_state)
        return new_state, metrics

    return jax.jit(train_step, donate_argnums=(0,) if donate else ())


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
CHECKPOINT_DIR = "checkpoints"


def _parse_row(line: str) -> dict | None:
    """A logged row, or None if ``line`` is not one (torn or not a JSON object with a step)."""
    try:
        row = json.loads(line)
        int(row["step"])
    except (ValueError, TypeError, KeyError):
        return None
    return row if isinstance(row, dict) else None


def read_metrics(workdir: str) -> list[dict]:
    """The metrics history of a work directory, one dict per logged step, sorted by step.

    Entries re-logged after a resume replace the earlier ones of the same step and kind. A torn
    last line (a run killed while appending it) is dropped with a warning naming the file; a bad
    line before the last is a ``ValueError`` naming the file and the line.
    """
    path = os.path.join(workdir, METRICS_FILE)
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = [(n, line.strip()) for n, line in enumerate(f, 1) if line.strip()]
    rows: dict[tuple[int, str], dict] = {}
    for i, (number, line) in enumerate(lines):
        row = _parse_row(line)
        if row is None and i == len(lines) - 1:
            warnings.warn(f"{path}: dropped its torn last line (line {number})", RuntimeWarning, 2)
        elif row is None:
            raise ValueError(f"{path}: line {number} is not a metrics row: {line[:80]!r}")
        else:
            rows[(int(row["step"]), row.get("kind", "train"))] = row
    return [rows[k] for k in sorted(rows)]


def _drop_torn_tail(path: str) -> None:
    """Before appending to ``path`` (``metrics.jsonl``): cut a torn last line off (with a
    warning), and end a whole last row that lacks its newline with one, so that the next row
    starts on a line of its own."""
    if not os.path.exists(path):
        return
    with open(path, "rb") as f:
        data = f.read()
    body = data.rstrip(b"\r\n\t ")
    start = body.rfind(b"\n") + 1
    last = body[start:].decode("utf-8", errors="replace").strip()
    if last and _parse_row(last) is None:
        warnings.warn(f"{path}: dropped its torn last line", RuntimeWarning, 3)
        with open(path, "r+b") as f:
            f.truncate(start)
    elif not data.endswith(b"\n") and data:
        with open(path, "ab") as f:
            f.write(b"\n")


def _manager(workdir: str, keep: int) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=True, enable_async_checkpointing=False
    )
    return ocp.CheckpointManager(
        os.path.abspath(os.path.join(workdir, CHECKPOINT_DIR)), options=options
    )


def _restore(manager: ocp.CheckpointManager, step: int, template: TrainState) -> TrainState:
    path = os.path.join(str(manager.directory), str(step))
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
    try:
        restored = manager.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as e:  # orbax raises many kinds; give one clear message
        first = str(e).strip().splitlines()[0][:300] if str(e).strip() else ""
        raise CheckpointError(
            f"cannot restore checkpoint {path!r} (step {step}): {type(e).__name__}: {first}. "
            f"The checkpoint is corrupt or was written by a different model/optimizer; delete "
            f"that folder to resume from an earlier checkpoint, or use a new workdir."
        ) from None
    bad = [
        jax.tree_util.keystr(k)
        for k, v in jax.tree_util.tree_leaves_with_path(restored)
        if jnp.issubdtype(v.dtype, jnp.floating) and not bool(jnp.all(jnp.isfinite(v)))
    ]
    if bad:
        raise CheckpointError(f"checkpoint {path!r} holds non-finite values in {bad[:3]}")
    return restored


def _is_writer() -> bool:
    """Whether this process writes the run's files (process 0 of a ``jax.distributed`` run)."""
    return jax.process_index() == 0


def _sync(name: str) -> None:
    """Wait for every process of a multi-process run (nothing to wait for in one process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(f"repair_jax.train.{name}")


def _check_config(workdir: str, config: dict | None) -> None:
    """Write ``config.json`` on a fresh run; on resume insist it matches. Several processes:
    each checks the file as it was before the run (so all raise together), then process 0
    writes it."""
    if config is None:
        return
    path = os.path.join(workdir, CONFIG_FILE)
    text = json.dumps(config, sort_keys=True, default=str)
    exists = os.path.exists(path)
    if exists:
        with open(path) as f:
            old = f.read()
        if json.loads(old) != json.loads(text):
            raise ValueError(
                f"{path} was written by a run with a different configuration; resume with the "
                f"same settings or use a new workdir.\n old: {old.strip()}\n new: {text}"
            )
    _sync("config_checked")
    if not exists and _is_writer():
        with open(path, "w") as f:
            f.write(text + "\n")


def training_seconds(history: list[dict]) -> float:
    """Wall time of the training loop over every (resumed) call of :func:`fit` that wrote
    ``history``: each call logs ``time_s`` from its own start, so the last value before each
    restart is summed."""
    total, last = 0.0, 0.0
    for row in history:
        if "time_s" not in row:
            continue
        if row["time_s"] < last:
            total += last
        last = row["time_s"]
    return total + last


class _Run:
    """The side effects of one :func:`fit` call: history rows (in memory and appended to
    ``workdir/metrics.jsonl``), orbax checkpoints and the progress bar."""

    def __init__(self, workdir: str | None, manager, bar):
        self.workdir, self.manager, self.bar = workdir, manager, bar
        self.history: list[dict] = []

    def log(self, row: dict) -> None:
        self.history.append(row)
        if self.workdir is not None and _is_writer():
            with open(os.path.join(self.workdir, METRICS_FILE), "a") as f:
                f.write(json.dumps(row) + "\n")

    def save(self, step: int, state: TrainState) -> None:
        if self.manager is not None:
            self.manager.save(step, args=ocp.args.StandardSave(state))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.manager is not None:
            self.manager.wait_until_finished()
            self.manager.close()


def _open_workdir(
    workdir: str | None, config: dict | None, keep: int, state: TrainState
) -> tuple[ocp.CheckpointManager | None, TrainState]:
    """Create ``workdir``, check its config and restore the latest checkpoint if there is one."""
    if workdir is None:
        return None, state
    os.makedirs(workdir, exist_ok=True)
    _check_config(workdir, config)
    if _is_writer():
        _drop_torn_tail(os.path.join(workdir, METRICS_FILE))
    manager = _manager(workdir, keep)
    latest = manager.latest_step()
    if latest is not None:
        state = _restore(manager, latest, state)
    return manager, state


def _progress_bar(progress: bool, total: int, initial: int, desc: str):
    if not progress or not _is_writer():
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, dynamic_ncols=True, leave=False)


def _train_row(pending: list[dict], step: int, t0: float) -> dict:
    """The logged row of a block of steps: the mean of each metric, and the elapsed time."""
    values = jax.device_get(pending)
    row = {"step": step, "kind": "train"}
    row.update({m: float(np.mean([v[m] for v in values])) for m in values[0]})
    row["time_s"] = time.perf_counter() - t0
    if not math.isfinite(row["loss"]):
        raise FloatingPointError(f"loss is {row['loss']} at step {step}")
    return row


def _train_steps(
    run: _Run,
    train_step: Callable,
    state: TrainState,
    batch_fn: Callable[[int], Batch],
    rng: jax.Array,
    steps: range,
    *,
    num_steps: int,
    log_every: int,
    checkpoint_every: int,
    eval_fn: Callable[[TrainState], dict[str, float]] | None,
    eval_every: int | None,
) -> TrainState:
    """Steps ``steps`` of the run: log every ``log_every``, evaluate every ``eval_every`` (and
    at ``num_steps``), checkpoint every ``checkpoint_every`` and at ``num_steps``."""

    def run_eval(step: int, state: TrainState) -> None:
        run.log({"step": step, "kind": "eval", **{k: float(v) for k, v in eval_fn(state).items()}})

    end = steps.stop
    pending: list[dict] = []
    t0 = time.perf_counter()
    for k in steps:
        state, metrics = train_step(state, batch_fn(k), rng)
        pending.append(metrics)
        step = k + 1
        if step % log_every == 0 or step == end:
            row = _train_row(pending, step, t0)
            run.log(row)
            pending = []
            if run.bar is not None:
                run.bar.set_postfix(loss=f"{row['loss']:.4g}")
        if eval_fn is not None and eval_every and step % eval_every == 0 and step != end:
            run_eval(step, state)
        if step % checkpoint_every == 0 or step == num_steps:
            run.save(step, state)
        if run.bar is not None:
            run.bar.update(1)
    if eval_fn is not None and end == num_steps and end > steps.start:
        run_eval(end, state)
    return state


def fit(
    *,
    train_step: Callable,
    state: TrainState,
    batch_fn: Callable[[int], Batch],
    rng: jax.Array,
    num_steps: int,
    workdir: str | None = None,
    checkpoint_every: int = 500,
    keep: int = 2,
    log_every: int = 10,
    eval_fn: Callable[[TrainState], dict[str, float]] | None = None,
    eval_every: int | None = None,
    config: dict | None = None,
    progress: bool = True,
    desc: str = "train",
    stop_after: int | None = None,
    mesh: jax.sharding.Mesh | None = None,
) -> tuple[TrainState, list[dict]]:
    """Train to ``num_steps`` steps, resuming from ``workdir`` if it holds a checkpoint.

    Args:
      train_step: from :func:`make_train_step` (donates ``state``).
      state: the initial state (step 0); also the template for restoring.
      batch_fn: ``batch_fn(k)`` -> the batch of step ``k``; must depend only on ``(seed, k)``
        and have the same shapes for every ``k`` (fixed budgets: no recompilation).
      rng: base key; step ``k`` uses ``fold_in(rng, k)`` (inside ``train_step``).
      num_steps: total steps of the run (not additional steps).
      workdir: folder for ``checkpoints/``, ``metrics.jsonl`` and ``config.json``; created if
        missing; other files in it are never touched. None: no checkpoints, history in memory.
      checkpoint_every: save every this many steps and at the end (keep the last ``keep``).
      log_every: append the mean of the train metrics over each block of this many steps.
      eval_fn: ``eval_fn(state) -> {name: float}``, logged (kind ``"eval"``) every
        ``eval_every`` steps and at the end.
      config: a JSON-able dict saved as ``config.json``; resuming with a different one raises.
      stop_after: stop after this many steps of *this call* (to simulate a kill in tests).
      mesh: a ``data`` mesh (:func:`repair_jax.parallel.data_mesh`, over the devices of every
        process) to train data-parallel on: ``state`` and ``rng`` are replicated on it and each
        ``batch_fn(k)`` is split over it (:func:`repair_jax.parallel.shard_batch`). In a
        multi-process run every process calls ``fit`` with the same arguments and
        ``batch_fn(k)`` returns only this process's rows of global batch ``k``
        (:func:`repair_jax.parallel.process_rows`); ``workdir`` must be one folder that
        every process sees (orbax writes each checkpoint once, process 0 the metrics and
        config); ``eval_fn`` runs in every process on the replicated state. None (default):
        the arrays stay where they are (one process only).

    Returns:
      ``(state, history)`` with the history read back from ``metrics.jsonl`` (all resumes).

    Raises:
      CheckpointError: the latest checkpoint cannot be read.
      ValueError: inconsistent settings (see ``config``), or several processes and no mesh.
    """
    if num_steps < 0:
        raise ValueError(f"num_steps must be >= 0, got {num_steps}")
    if mesh is None and jax.process_count() > 1:
        raise ValueError(
            f"fit in process {jax.process_index()} of {jax.process_count()} without a mesh: "
            f"pass mesh=repair_jax.parallel.data_mesh() so the processes train one model"
        )
    if mesh is not None:
        state, rng = parallel.replicate((state, rng), mesh)
        local_batch_fn = batch_fn
        batch_fn = lambda k: parallel.shard_batch(local_batch_fn(k), mesh)  # noqa: E731
    manager, state = _open_workdir(workdir, config, keep, state)
    start = int(state.step)
    end = num_steps if stop_after is None else min(num_steps, start + stop_after)
    run = _Run(workdir, manager, _progress_bar(progress, num_steps, start, desc))
    try:
        state = _train_steps(
            run,
            train_step,
            state,
            batch_fn,
            rng,
            range(start, end),
            num_steps=num_steps,
            log_every=log_every,
            checkpoint_every=checkpoint_every,
            eval_fn=eval_fn,
            eval_every=eval_every,
        )
    finally:
        run.close()
    if workdir is None:
        return state, run.history
    _sync("metrics_written")  # the other processes read process 0's metrics.jsonl
    return state, read_metrics(workdir)
