"""Shipped checkpoints: their fixed check sets, check metrics, and shipping a new one.

A shipped checkpoint records in ``config.json`` the metrics it reaches on the check set of its
class, and ``tests/repair/test_shipped_checkpoints.py`` re-measures them, so a checkpoint cannot
silently stop matching the code.

The check set is *frozen*: the undamaged clouds of its objects are stored in
``check_sets/<label>-<num_points>.npz`` beside this module, and the protocol (damage, ``gt``
parts, padding) runs on them. Generating the objects again is not machine-independent: the chair
back and arms are boolean unions, whose triangulation is the boolean engine's choice (manifold3d
3.5 and 4.0 triangulate the same surface differently), and surface sampling picks faces by index,
so another engine version samples other points on the same surface. The stored clouds were
sampled with manifold3d 3.5.5, the version the recorded metrics were measured with.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from repair_jax import parts as parts_lib
from repair_jax.checkpoint import SHIPPED_DIR, params_checksums, resolve_checkpoint
from repair_jax.data import sampling, shapes
from repair_jax.data.datasets import write_npz_deterministic
from repair_jax.repair.evaluate import _nanmean, batch_metrics
from repair_jax.repair.inference import Repairer
from repair_jax.repair.prepare import RepairBatch, stack
from repair_jax.repair.sampler import example_from_cloud

#: The check objects of every class: ``shapes.generate(label, seed)`` for these seeds, damaged by
#: the default protocol with ``gt`` segmentation (example seed = object seed).
CHECK_SEEDS = (9001, 9002, 9003, 9004)
CHECK_SET_DIR = Path(__file__).resolve().parent / "check_sets"


def check_set_path(label: str, num_points: int) -> Path:
    """The frozen clouds of ``label``'s check objects at ``num_points`` points."""
    return CHECK_SET_DIR / f"{label}-{int(num_points)}.npz"


def freeze_check_set(label: str, num_points: int) -> Path:
    """Sample and store the check clouds of ``label`` (``cloud [4, M, 3] float32``,
    ``gt_ids [4, M] int32``, ``seeds [4]``) unless stored already; returns the file."""
    path = check_set_path(label, num_points)
    if path.exists():
        return path
    samples = [
        sampling.sample_surface_points(shapes.generate(label, s), num_points, s)
        for s in CHECK_SEEDS
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    write_npz_deterministic(
        path,
        {
            "seeds": np.asarray(CHECK_SEEDS, np.int64),
            "cloud": np.stack([c for c, _ in samples]).astype(np.float32),
            "gt_ids": np.stack([i for _, i in samples]).astype(np.int32),
        },
    )
    return path


def check_set(label: str, budgets: parts_lib.Budgets) -> RepairBatch:
    """The check objects of a class as a stacked :class:`~repair_jax.repair.RepairBatch`
    (``[4, P, N, ...]``), from the frozen clouds."""
    path = check_set_path(label, budgets.num_points)
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no frozen check set for {label!r} at {budgets.num_points} points "
            "(freeze_check_set makes one)"
        )
    with np.load(path) as data:
        seeds, clouds, ids = data["seeds"], data["cloud"], data["gt_ids"]
    return stack(
        [
            example_from_cloud(c, i, int(s), budgets=budgets)
            for s, c, i in zip(seeds, clouds, ids, strict=True)
        ]
    )


def check_metrics_per_object(repairer: Repairer, label: str) -> dict[str, np.ndarray]:
    """``{metric: [4]}`` of ``repairer`` on the check set of ``label``."""
    batch = check_set(label, repairer.budgets)
    t, q = repairer.predict_poses(batch)
    return batch_metrics(batch, t, q)


def check_metrics(repairer: Repairer, label: str) -> dict[str, float]:
    """Mean repair metrics of ``repairer`` on the check set of ``label``."""
    return {k: _nanmean(v) for k, v in check_metrics_per_object(repairer, label).items()}


def ship_checkpoint(source, name: str, label: str, *, note: str = "") -> Path:
    """Copy a trained checkpoint into the package as ``name``, recording its check metrics (and
    the checksums of its parameter files if the source records none)."""
    dest = SHIPPED_DIR / name
    if dest.exists():
        raise FileExistsError(f"{dest} exists; remove it first to replace the shipped checkpoint")
    shutil.copytree(resolve_checkpoint(source), dest)
    repairer = Repairer.from_pretrained(dest)
    freeze_check_set(label, repairer.budgets.num_points)
    config = json.loads((dest / "config.json").read_text())
    config.setdefault("params_sha256", params_checksums(dest / "params"))
    config["check"] = {
        "label": label,
        "seeds": list(CHECK_SEEDS),
        "metrics": check_metrics(repairer, label),
    }
    if note:
        config["note"] = note
    (dest / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    return dest
