"""The segmentation experiment: backends scored against the ground-truth parts of procedural
objects (:func:`evaluate_segmentation`), and one preset's run (:func:`run_preset`)."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from repair_jax import segment
from repair_jax.data import sampling, shapes
from repair_jax.machine import machine_description
from repair_jax.segment import CoacdConfig, CreaseConfig

#: The settings measured in the issue (union + light CoACD, no crease split, no merge): "before".
BASELINE_CONFIG = CoacdConfig(
    split_creases=False, max_concave_fraction=None, min_convexity=None, nearest_boundary=False
)

#: What ``evaluate_segmentation`` compares by default: the per-class CoACD settings (before the
#: crease backend) against the recommended backend per class (after).
DEFAULT_COMPARISON: dict[str, Any] = {"coacd-tuned": None, "recommended": "auto"}


def _method_and_config(spec: Any) -> tuple[str, Any]:
    """``(method, config)`` for one entry of ``evaluate_segmentation``'s ``configs``."""
    if spec is None:
        return "coacd", None
    if isinstance(spec, CoacdConfig):
        return "coacd", spec
    if isinstance(spec, CreaseConfig):
        return "crease", spec
    if isinstance(spec, str) and spec in ("coacd", "crease", "auto"):
        return spec, None
    raise ValueError(
        "evaluate_segmentation: a config must be None, a CoacdConfig, a CreaseConfig or one of "
        f"'coacd', 'crease', 'auto'; got {spec!r}"
    )


def evaluate_segmentation(
    labels: Sequence[str],
    count: int,
    seed: int,
    *,
    num_points: int = 2048,
    configs: dict[str, Any] | None = None,
) -> dict[str, dict[str, dict[str, float]]]:
    """Segmentations of procedural objects scored against their ground-truth parts.

    Object ``i`` of class ``label`` is ``shapes.generate_many(label, count, seed)[i]``, sampled
    with ``num_points`` points (seed ``i``). ``configs`` maps a name to what is run: a
    ``CoacdConfig`` or ``CreaseConfig`` (that backend with those settings), ``None`` (CoACD with
    the per-class settings of ``segment.config_for``) or a method name ``"coacd"``,
    ``"crease"``, ``"auto"`` (per-class settings). Default: :data:`DEFAULT_COMPARISON`.

    Returns ``{config name: {label: {"ari_mean", "ari_min", "parts_gt", "parts_pred",
    "abs_part_error", "seconds_per_object"}}}`` (part counts are means over objects).
    """
    configs = DEFAULT_COMPARISON if configs is None else configs
    runs = {name: _method_and_config(spec) for name, spec in configs.items()}
    out: dict[str, dict[str, dict[str, float]]] = {name: {} for name in configs}
    for label in labels:
        objects = shapes.generate_many(label, count, seed)
        clouds = [sampling.sample_surface_points(o, num_points, i) for i, o in enumerate(objects)]
        for name, (method, cfg) in runs.items():
            out[name][label] = _score(objects, clouds, method, cfg)
    return out


def _score(objects, clouds, method: str, cfg: Any) -> dict[str, float]:
    """One backend's scores over ``objects`` and their sampled ``(points [N, 3], gt ids [N])``."""
    aris, k_gt, k_pred, secs = [], [], [], []
    for obj, (pts, gt) in zip(objects, clouds, strict=True):
        start = time.perf_counter()
        ids = segment.segment(obj, pts, method=method, config=cfg)
        secs.append(time.perf_counter() - start)
        aris.append(segment.adjusted_rand_index(gt, ids))
        k_gt.append(int(gt.max()) + 1)
        k_pred.append(int(ids.max()) + 1)
    return {
        "ari_mean": float(np.mean(aris)),
        "ari_min": float(np.min(aris)),
        "parts_gt": float(np.mean(k_gt)),
        "parts_pred": float(np.mean(k_pred)),
        "abs_part_error": float(np.mean(np.abs(np.subtract(k_pred, k_gt)))),
        "seconds_per_object": float(np.mean(secs)),
    }


def _load_average() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def machine_line() -> str:
    """The machine (``repair_jax.machine``) and its load average at the start of the run."""
    load = _load_average()
    shared = " (shared: other jobs were running, timings inflated)" if load > os.cpu_count() else ""
    return f"{machine_description()}; load average at start {load:.2f} (1 min){shared}"


def run_preset(preset, command: str) -> dict:
    """Score the default comparison on held-out objects (``preset.seed``) and the recommended
    backend on the tuning objects (``preset.tuning_seed``): the ``results.json`` payload."""
    machine = machine_line()
    start = time.perf_counter()
    heldout = evaluate_segmentation(
        shapes.CLASSES,
        preset.count,
        preset.seed,
        num_points=preset.num_points,
        configs=DEFAULT_COMPARISON,
    )
    tuning = evaluate_segmentation(
        shapes.CLASSES,
        preset.count,
        preset.tuning_seed,
        num_points=preset.num_points,
        configs={"recommended": "auto"},
    )
    wall = time.perf_counter() - start
    return {
        "command": command,
        "machine": machine,
        "load_average_at_end": _load_average(),
        "preset": dataclasses.asdict(preset),
        "recommended_methods": {
            label: segment.recommended_method(label) for label in shapes.CLASSES
        },
        "crease_configs": {
            label: dataclasses.asdict(segment.crease_config_for(label)) for label in shapes.CLASSES
        },
        "wall_seconds": wall,
        "results": heldout,
        "results_tuning_objects": tuning,
    }
