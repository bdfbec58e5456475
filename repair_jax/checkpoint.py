"""Repair checkpoints: save, resolve and load, and the one error type for a bad checkpoint.

A repair checkpoint is a folder::

    config.json   format version, model class and settings, budgets, the metrics it reached on
                  its fixed check set, the command that made it, and ``params_sha256``: the
                  sha256 of every file under ``params/`` (by path relative to it)
    params/       the parameters, saved with orbax (StandardCheckpointer)

Loading verifies every recorded checksum first: a missing or changed parameter file is a
:class:`CheckpointError` naming the file (a flipped bit in a parameter file would otherwise load
silently as a wrong weight). Files under ``params/`` that are not recorded are not checked. A
checkpoint written before checksums existed (no ``params_sha256``) still loads, with an
:class:`UnverifiedCheckpointWarning`; re-save it (or add the checksums with
:func:`params_checksums`) to have it verified. An unknown model setting in ``config.json`` is a
:class:`CheckpointError` naming the key.

Checkpoints shipped with the package live in ``repair_jax/checkpoints/<name>/`` and load by name
(:func:`available_checkpoints`); a retired name in :data:`SHIPPED_ALIASES` loads the checkpoint that
replaced it. The resumable training state of :mod:`repair_jax.train` raises
:class:`CheckpointError` too. Inference on a loaded checkpoint is
:class:`repair_jax.repair.Repairer`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from repair_jax.nn.part_graph import GlobalPose, PartGraphPose
from repair_jax.parts import Budgets

FORMAT = "repair-jax-checkpoint-v1"
SHIPPED_DIR = Path(__file__).resolve().parent / "checkpoints"
_MODELS = {"PartGraphPose": PartGraphPose, "GlobalPose": GlobalPose}
#: Retired shipped names and the shipped checkpoint each one now loads. ``chairs_coacd`` (the
#: ``chairs`` recipe with 256 CoACD-segmented training objects) became ``chairs`` itself once its
#: training fit the 45-minute budget (2026-12-25, ``docs/any_frame/coacd_mix/``): the same weights.
SHIPPED_ALIASES = {"chairs_coacd": "chairs"}


class CheckpointError(ValueError):
    """A checkpoint folder is missing, incomplete, corrupt or does not fit the requested model."""


class UnverifiedCheckpointWarning(UserWarning):
    """A checkpoint loaded without checksum verification (it records none)."""


def params_checksums(params_dir) -> dict[str, str]:
    """``{path relative to params_dir (posix): sha256 hex}`` of every file under ``params_dir``."""
    root = Path(params_dir)
    files = sorted(f for f in root.rglob("*") if f.is_file())
    return {f.relative_to(root).as_posix(): _sha256(f) for f in files}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def verify_params(path: Path, config: dict) -> None:
    """Check the files under ``path/params`` against ``config["params_sha256"]``.

    Raises :class:`CheckpointError` naming the first missing or changed file; warns
    (:class:`UnverifiedCheckpointWarning`) when the config records no checksums.
    """
    recorded = config.get("params_sha256")
    if recorded is None:
        warnings.warn(
            f"{path}: config.json records no parameter checksums (written before they "
            "existed); loading it unverified. Re-save it to have its parameters verified.",
            UnverifiedCheckpointWarning,
            stacklevel=3,
        )
        return
    if not isinstance(recorded, dict) or not recorded:
        raise CheckpointError(f"{path / 'config.json'}: params_sha256 must be a non-empty dict")
    params = path / "params"
    for name, expected in sorted(recorded.items()):
        file = params / name
        if not file.is_file():
            raise CheckpointError(f"{file}: parameter file missing (recorded in config.json)")
        if _sha256(file) != expected:
            raise CheckpointError(
                f"{file}: sha256 differs from the one recorded in config.json; the parameter "
                "file is corrupt or was changed"
            )


def available_checkpoints() -> list[str]:
    """Names of the checkpoints shipped with the package."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "config.json").is_file())


def build_model(spec: dict):
    """The Flax module of a checkpoint's ``model`` entry ``{"class": ..., "kwargs": {...}}``."""
    cls = _MODELS.get(spec.get("class"))
    if cls is None:
        raise CheckpointError(
            f"unknown model class {spec.get('class')!r}; known: {sorted(_MODELS)}"
        )
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in spec.get("kwargs", {}).items()}
    known = {f.name for f in dataclasses.fields(cls) if f.init} - {"parent", "name"}
    unknown = sorted(set(kwargs) - known)
    if unknown:
        raise CheckpointError(
            f"unknown model setting(s) {', '.join(map(repr, unknown))} for {spec['class']}; "
            f"known: {sorted(known)}"
        )
    return cls(**kwargs)


def example_inputs(budgets: Budgets, batch: int = 1) -> tuple:
    """Zero model inputs of ``budgets`` (``points [batch, P, N, 3]``, ``point_mask``,
    ``part_mask``, ``centers``, ``adjacency``): for ``model.init`` and shape evaluation."""
    p, n = budgets.max_parts, budgets.points_per_part
    return (
        jnp.zeros((batch, p, n, 3)),
        jnp.ones((batch, p, n), bool),
        jnp.ones((batch, p), bool),
        jnp.zeros((batch, p, 3)),
        jnp.ones((batch, p, p), bool),
    )


def save_checkpoint(
    path,
    *,
    model_spec: dict,
    params,
    budgets: Budgets,
    metrics: dict | None = None,
    extra: dict | None = None,
) -> Path:
    """Write a repair checkpoint folder (refuses to overwrite an existing one)."""
    path = Path(path).absolute()
    if path.exists():
        raise FileExistsError(f"{path} exists; remove it or choose another path")
    path.mkdir(parents=True)
    # This process alone writes it, also under jax.distributed (orbax's default is a collective
    # save by every process): the parameters are host values, the same in every process.
    me = jax.process_index()
    alone = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    with ocp.StandardCheckpointer(multiprocessing_options=alone) as checkpointer:  # closed after
        checkpointer.save(path / "params", params)
        checkpointer.wait_until_finished()
    config = {
        "format": FORMAT,
        "model": model_spec,
        "budgets": dataclasses.asdict(budgets),
        "metrics": metrics or {},
        **(extra or {}),
    }
    config["params_sha256"] = params_checksums(path / "params")
    (path / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    return path


def resolve_checkpoint(name_or_path: str | os.PathLike) -> Path:
    """A shipped checkpoint's folder by name (or retired name, :data:`SHIPPED_ALIASES`), or the
    given folder."""
    return resolve_folder(
        name_or_path,
        SHIPPED_DIR,
        available_checkpoints,
        ("repair checkpoint", "checkpoint"),
        aliases=SHIPPED_ALIASES,
    )


def resolve_folder(
    name_or_path, shipped_dir: Path, available, what: tuple[str, str], aliases=None
) -> Path:
    """``name_or_path`` if it is a folder with ``config.json``, else ``shipped_dir / name`` (a
    retired name mapped through ``aliases`` first) if that is one; else :class:`CheckpointError`
    naming ``what`` (``(kind, shipped kind)``) and ``available()``, the shipped names."""
    p = Path(name_or_path)
    if (p / "config.json").is_file():
        return p.absolute()
    name = str(name_or_path)
    shipped = shipped_dir / (aliases or {}).get(name, name)
    if (shipped / "config.json").is_file():
        return shipped
    raise CheckpointError(
        f"no {what[0]} at {str(name_or_path)!r} (a folder with config.json) and no shipped "
        f"{what[1]} of that name; shipped: {available()}"
    )


def _read_config(path: Path) -> tuple[dict, Budgets]:
    try:
        config = json.loads((path / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path / 'config.json'}: unreadable ({e})") from None
    if config.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: format {config.get('format')!r}, this code reads {FORMAT!r}"
        )
    try:
        # Checkpoints written before Budgets had merge_excess load with its default (True, as
        # the test protocol always merged).
        budgets = Budgets(**config["budgets"])
    except (KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: bad budgets in config.json ({e})") from None
    return config, budgets


@functools.lru_cache(maxsize=32)
def _abstract_params(model, budgets: Budgets):
    """The shapes and dtypes of ``model``'s parameters for ``budgets`` (what orbax restores
    into). Tracing a model's init takes about a second on 2 cores; modules and budgets are
    frozen dataclasses, so a checkpoint loaded again reuses its trace."""
    return jax.eval_shape(lambda: model.init(jax.random.key(0), *example_inputs(budgets)))


def load_checkpoint(name_or_path) -> tuple[Any, Any, Budgets, dict]:
    """``(model, params, budgets, config)`` of a checkpoint; clear errors for bad ones.

    Raises :class:`CheckpointError` (naming the file, or the key of ``config.json``) for a
    missing, corrupt or changed checkpoint and for model settings that do not build the model.
    """
    path = resolve_checkpoint(name_or_path)
    config, budgets = _read_config(path)
    verify_params(path, config)
    try:
        model = build_model(config.get("model", {}))
        abstract = _abstract_params(model, budgets)
    except CheckpointError as e:
        raise CheckpointError(f"{path / 'config.json'}: {e}") from None
    except Exception as e:  # a setting of the wrong type fails inside flax: name the config
        raise CheckpointError(
            f"{path / 'config.json'}: the model settings do not build a "
            f"{config.get('model', {}).get('class')} ({type(e).__name__}: {e})"
        ) from None
    try:
        with ocp.StandardCheckpointer() as checkpointer:
            params = checkpointer.restore(path / "params", abstract)
    except Exception as e:  # orbax raises many kinds: give one message naming the folder
        first = (str(e).strip().splitlines() or [""])[0][:300]
        raise CheckpointError(
            f"{path / 'params'}: cannot restore parameters for {config['model'].get('class')} "
            f"({type(e).__name__}: {first}); the checkpoint is corrupt or does not match the model"
        ) from None
    leaves = jax.tree_util.tree_leaves(params)
    if not all(np.isfinite(np.asarray(x)).all() for x in leaves):  # numpy: nothing to compile
        raise CheckpointError(f"{path / 'params'}: parameters contain NaN or inf")
    return model, params, budgets, config
