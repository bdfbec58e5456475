"""Which training of the part-graph network generalises out of distribution: the ablation
behind the graph network of :mod:`repair_jax.ood_experiment`.

The same objects, splits, seeds and descriptors as the experiment; only the graph network is
trained, once per variant (a set of :class:`repair_jax.classify.GraphNetConfig` fields over the
preset's), on one segmentation. ``python -m experiments.ood_gnn_ablation`` is the command line.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from experiments.ood_classification.run import (
    OODPreset,
    fit_predict_graph_network,
    node_features,
    pool_sets,
    prepare_run,
    split_indices,
)
from repair_jax.classify import UNCLASSIFIED, graph_is_classifiable

# The reference of the ablation: the preset's graph network with these fields (per-dimension
# z-scores, mean aggregation, no augmentation: the experiment's network before the ablation).
REFERENCE = {"standardize": "dim", "aggregate": "mean", "node_dropout": 0.0, "feature_noise": 0.0}
# Variants of the ablation: name -> GraphNetConfig fields replaced in the reference.
VARIANTS = {
    "baseline": {},
    "max aggregation": {"aggregate": "max"},
    "DropNode 0.2": {"node_dropout": 0.2},
    "noise 0.3": {"feature_noise": 0.3},
    "noise 1.0": {"feature_noise": 1.0},
    "global scale": {"standardize": "global"},
    "global scale + noise 0.3": {"standardize": "global", "feature_noise": 0.3},
    "global scale + noise 1.0": {"standardize": "global", "feature_noise": 1.0},
}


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
    classes = ("chair", "table", "mug")
    t0 = time.perf_counter()
    run = prepare_run(preset, classes=classes, cache_dir=cache_dir, log=log)
    recs = run["recs"]
    names = [k for k in ("id", "ood", "ood_large") if recs[k]]
    if segmentation != "gt":
        names = [k for k in names if k != "ood_large"]
    pool, where = pool_sets({k: recs[k] for k in names})
    labels = np.array([r.label for r in pool])
    y = np.array([classes.index(c) for c in labels])
    ok = np.array([graph_is_classifiable(r.segmentations[segmentation]) for r in pool])
    adj = [r.segmentations[segmentation].adjacency for r in pool]
    max_parts = max(r.segmentations[segmentation].num_parts for r in pool)
    id_labels = [r.label for r in recs["id"]]
    splits = {s: split_indices(id_labels, preset.train_per_class, s) for s in seeds}
    acc: dict = {}
    timings = dict(run["timings"])
    for desc in descriptors:
        feats = node_features(pool, desc, segmentation, run["codes"], where["id"])
        for variant, fields in variants.items():
            tv = time.perf_counter()
            config = dataclasses.replace(base, **fields)
            for seed in seeds:
                tr_id, te_id = splits[seed]
                tr = where["id"][tr_id]
                evals = {"id": where["id"][te_id], **{k: where[k] for k in names if k != "id"}}
                evals_ok = {k: idx[ok[idx]] for k, idx in evals.items()}
                preds = fit_predict_graph_network(
                    feats,
                    adj,
                    y,
                    tr[ok[tr]],
                    evals_ok,
                    max_parts=max_parts,
                    config=config,
                    seed=seed,
                    num_classes=len(classes),
                )
                for set_name, idx in evals.items():
                    pred = np.full(len(idx), -1)
                    pred[ok[idx]] = preds[set_name]
                    acc.setdefault(variant, {}).setdefault(desc, {}).setdefault(
                        set_name, []
                    ).append(float(np.mean(pred == y[idx])))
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
        "sizes": {k: len(where[k]) for k in names},
        "unclassified_label": UNCLASSIFIED,
        "timings_s": timings,
    }


def _header(title: str, report: dict) -> list[str]:
    lines = [f"# {title}", ""]
    if report.get("command"):
        lines.append(f"Command: `{report['command']}`  ")
    if report.get("machine"):
        lines.append(f"Machine: {report['machine']}")
    return lines


def mean_accuracy(report: dict, variant: str, set_name: str) -> float:
    """Accuracy of ``variant`` on ``set_name`` in %, mean over descriptors and seeds."""
    per_desc = report["accuracy"][variant]
    return float(100 * np.mean([np.mean(per_desc[d][set_name]) for d in per_desc]))


def ablation_markdown(report: dict) -> str:
    """Tables (one per test set; rows: variants; columns: descriptors) of mean ± std over seeds."""
    acc = report["accuracy"]
    variants = list(report["variants"])
    descs = list(next(iter(acc.values())))
    base = report["base_config"]
    lines = _header(
        f"Graph-network ablation (preset `{report['preset']}`, segmentation "
        f"`{report['segmentation']}`)",
        report,
    )
    lines += [
        "",
        f"Seeds {report['seeds']}; test sets {report['sizes']} objects. Every variant is the "
        f"experiment's graph network (hidden {base['hidden']}, {base['layers']} GraphConv, "
        f"{base['num_steps']} Adam steps, deep ensemble of {base['ensemble']}) with the "
        f"reference settings (standardize {base['standardize']!r}, aggregate "
        f"{base['aggregate']!r}, no augmentation) and these fields changed: "
        + "; ".join(f"{k}: {v or 'none'}" for k, v in report["variants"].items())
        + ". Run time "
        f"{report['timings_s']['total_s']:.0f} s. Accuracy in %, mean ± std over seeds.",
    ]
    if "ood" in report["sizes"]:
        best = max(variants, key=lambda v: mean_accuracy(report, v, "ood"))
        lines += [
            "",
            f"Highest mean OOD accuracy over the descriptors (the seed's OOD set): **{best}** "
            f"({mean_accuracy(report, best, 'ood'):.1f}%, reference "
            f"{mean_accuracy(report, variants[0], 'ood'):.1f}%). Choosing by this set makes its "
            "OOD figures optimistic for the chosen variant"
            + (
                "; the larger OOD set (other objects, same kinds of shift) is the check."
                if "ood_large" in report["sizes"]
                else "."
            ),
        ]
    for set_name in next(iter(next(iter(acc.values())).values())):
        lines += ["", f"## {set_name}", "", "| variant | " + " | ".join(descs) + " | mean |"]
        lines.append("|---" * (len(descs) + 2) + "|")
        for v in variants:
            cells = []
            for d in descs:
                x = 100 * np.asarray(acc[v][d][set_name])
                cells.append(f"{x.mean():.1f} ± {x.std():.1f}")
            cells.append(f"{mean_accuracy(report, v, set_name):.1f}")
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_ablation(report: dict, out_dir: str) -> dict:
    """Write a report of :func:`run_gnn_ablation` (``results.json``, ``results.md``) or of
    :func:`node_distance_shift` (``node_distances.json``, ``.md``) into ``out_dir``; returns
    ``{name: path}``."""
    import json
    import os

    ablation = "accuracy" in report
    stem = "results" if ablation else "node_distances"
    os.makedirs(out_dir, exist_ok=True)
    paths = {
        "json": os.path.join(out_dir, f"{stem}.json"),
        "md": os.path.join(out_dir, f"{stem}.md"),
    }
    with open(paths["json"], "w") as f:
        json.dump(report, f, indent=1)
    with open(paths["md"], "w") as f:
        f.write((ablation_markdown if ablation else distance_markdown)(report) + "\n")
    return paths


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
    :func:`repair_jax.ood_experiment.standardize_nodes`.

    Returns:
      ``{"distances": {desc: {mode: {set: {"median", "p95"}}}}, "seed", "segmentation"}``.
    """
    from experiments.ood_classification.run import standardize_nodes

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
            x2 = np.sum(x * x, 1)
            for name, nodes in zip(sets, scaled[1:], strict=True):
                y = np.concatenate(nodes)
                d2 = np.sum(y * y, 1)[:, None] + x2[None] - 2.0 * y @ x.T
                d = np.sqrt(np.maximum(d2.min(1), 0.0))
                out.setdefault(desc, {}).setdefault(mode, {})[name] = {
                    "median": float(np.median(d)),
                    "p95": float(np.percentile(d, 95)),
                }
    return {"distances": out, "seed": seed, "segmentation": segmentation}


def distance_markdown(report: dict) -> str:
    """A table of :func:`node_distance_shift`: OOD over ID-test nearest-training-node distances."""
    lines = _header(
        f"Distance of test parts to the nearest training part (segmentation "
        f"`{report['segmentation']}`, seed {report['seed']}'s split)",
        report,
    )
    lines += [
        "",
        "Euclidean distance of every part (node) of the ID test objects and of the OOD objects "
        "to its nearest training part, in the graph network's input space: per-dimension "
        "z-scores (`dim`) or one global scale (`global`). Ratio: OOD over ID test, 95th "
        "percentile. A ratio near 1 means the OOD parts look like the parts of unseen "
        "in-distribution objects.",
        "",
        "| descriptor | scaling | ID test median / p95 | OOD median / p95 | p95 ratio OOD / ID |",
        "|---|---|---|---|---|",
    ]
    for desc, modes in report["distances"].items():
        for mode, sets in modes.items():
            a, b = sets["id"], sets["ood"]
            lines.append(
                f"| {desc} | {mode} | {a['median']:.2f} / {a['p95']:.2f} | "
                f"{b['median']:.2f} / {b['p95']:.2f} | {b['p95'] / a['p95']:.2f} |"
            )
    return "\n".join(lines)
