"""Which training of the part-graph network generalises out of distribution: the ablation
behind the graph network of :mod:`experiments.ood_classification`.

The same objects, splits, seeds and descriptors as the experiment
(:func:`experiments.ood_classification.run.prepare_run` and its pool of one segmentation); only
the graph network is trained, once per variant (a set of
:class:`repair_jax.classify.GraphNetConfig` fields over the preset's network with
:data:`~experiments.ood_gnn_ablation.presets.REFERENCE`). :func:`node_distance_shift` measures
how far test parts lie from the training parts at the network's input. Rendering is in
:mod:`experiments.ood_gnn_ablation.report`; ``python -m experiments.ood_gnn_ablation`` is the
command line.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from experiments.ood_classification.methods import (
    SegmentationPool,
    make_pool,
    node_features,
    seed_network_predictions,
    split_indices,
    standardize_nodes,
)
from experiments.ood_classification.presets import CLASSES, OODPreset
from experiments.ood_classification.run import prepare_run
from experiments.ood_gnn_ablation.presets import REFERENCE, VARIANTS
from repair_jax.classify import UNCLASSIFIED, GraphNetConfig


def variant_accuracy(
    pool: SegmentationPool, feats: list, config: GraphNetConfig, splits: dict
) -> dict:
    """``{set: [accuracy per seed]}`` of the descriptor network ``config`` on the pool (objects
    whose part graph is unusable count wrong)."""
    out: dict = {}
    for seed, split in splits.items():
        evals, _, preds = seed_network_predictions(
            pool, feats, split, config, seed=seed, num_classes=len(CLASSES)
        )
        for set_name, idx in evals.items():
            pred = np.full(len(idx), -1)
            pred[pool.ok[idx]] = preds[set_name]
            out.setdefault(set_name, []).append(float(np.mean(pred == pool.y[idx])))
    return out


def run_gnn_ablation(
    preset: OODPreset,
    variants: dict[str, dict] | None = None,
    *,
    segmentation: str = "gt",
    descriptors: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    cache_dir: str | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Accuracy of every graph-network variant (fields over the preset's network with
    :data:`REFERENCE`) on the ID test, OOD and large OOD sets.

    Returns:
      ``{"accuracy": {variant: {descriptor: {set: [accuracy per seed]}}}, "variants": {name:
      fields}, "base_config", "seeds", "segmentation", "sizes", "timings_s"}``; objects whose
      part graph is unusable (:func:`repair_jax.classify.graph_is_classifiable`) count wrong.
    """
    variants = dict(VARIANTS if variants is None else variants)
    base = dataclasses.replace(preset.gnn, **REFERENCE)
    for fields in variants.values():
        dataclasses.replace(base, **fields)  # unknown fields fail before any work
    if segmentation not in preset.segmentations:
        raise ValueError(f"segmentation {segmentation!r} not in {preset.segmentations}")
    seeds = tuple(preset.seeds if seeds is None else seeds)
    descriptors = tuple(preset.descriptors if descriptors is None else descriptors)
    t0 = time.perf_counter()
    run = prepare_run(preset, classes=CLASSES, cache_dir=cache_dir, log=log)
    recs = run["recs"]
    pool = make_pool(recs, segmentation, [k for k in ("id", "ood", "ood_large") if recs[k]])
    id_labels = [r.label for r in recs["id"]]
    splits = {s: split_indices(id_labels, preset.train_per_class, s) for s in seeds}
    acc: dict = {}
    timings = dict(run["timings"])
    for desc in descriptors:
        feats = node_features(pool.records, desc, segmentation, run["codes"], pool.where["id"])
        for variant, fields in variants.items():
            tv = time.perf_counter()
            config = dataclasses.replace(base, **fields)
            acc.setdefault(variant, {})[desc] = variant_accuracy(pool, feats, config, splits)
            means = {k: f"{100 * np.mean(v):.1f}" for k, v in acc[variant][desc].items()}
            log(f"  [{desc}] {variant}: {means} ({time.perf_counter() - tv:.0f} s)")
    timings["total_s"] = time.perf_counter() - t0
    return {
        "accuracy": acc,
        "variants": variants,
        "base_config": dataclasses.asdict(base),
        "preset": preset.name,
        "seeds": list(seeds),
        "segmentation": segmentation,
        "sizes": {k: len(pool.where[k]) for k in pool.names},
        "unclassified_label": UNCLASSIFIED,
        "timings_s": timings,
    }


def _nearest_distances(train: np.ndarray, test: np.ndarray) -> np.ndarray:
    """Euclidean distance of every row of ``test: [T, D]`` to its nearest row of
    ``train: [R, D]``: ``[T]``."""
    x2 = np.sum(train * train, 1)
    d2 = np.sum(test * test, 1)[:, None] + x2[None] - 2.0 * test @ train.T
    return np.sqrt(np.maximum(d2.min(1), 0.0))


def node_distance_shift(
    preset: OODPreset,
    *,
    segmentation: str = "gt",
    descriptors: Sequence[str] | None = None,
    seed: int = 0,
    modes: Sequence[str] = ("dim", "global"),
    cache_dir: str | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """How far test parts lie from the nearest training part at the network's input, per
    standardisation mode: the euclidean distance of every node of the ID test and OOD objects
    (seed ``seed``'s split) to its nearest training node, after
    :func:`experiments.ood_classification.run.standardize_nodes`.

    Returns:
      ``{"distances": {desc: {mode: {set: {"median", "p95"}}}}, "seed", "segmentation"}``.
    """
    descriptors = tuple(preset.descriptors if descriptors is None else descriptors)
    run = prepare_run(preset, cache_dir=cache_dir, log=log)
    recs = run["recs"]
    pool = recs["id"] + recs["ood"]
    where_id = np.arange(len(recs["id"]))
    tr, te = split_indices([r.label for r in recs["id"]], preset.train_per_class, seed)
    out: dict = {}
    for desc in descriptors:
        feats = node_features(pool, desc, segmentation, run["codes"], where_id)
        sets = {"id": [feats[i] for i in te], "ood": feats[len(recs["id"]) :]}
        for mode in modes:
            scaled = standardize_nodes([feats[i] for i in tr], *sets.values(), mode=mode)
            x = np.concatenate(scaled[0])
            for name, nodes in zip(sets, scaled[1:], strict=True):
                d = _nearest_distances(x, np.concatenate(nodes))
                out.setdefault(desc, {}).setdefault(mode, {})[name] = {
                    "median": float(np.median(d)),
                    "p95": float(np.percentile(d, 95)),
                }
    return {"distances": out, "seed": seed, "segmentation": segmentation}
