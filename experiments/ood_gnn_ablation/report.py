"""The reports of the graph-network ablation: ``results.md`` of
:func:`experiments.ood_gnn_ablation.run.run_gnn_ablation` (one table per test set; rows:
variants, columns: descriptors) and ``node_distances.md`` of
:func:`experiments.ood_gnn_ablation.run.node_distance_shift`.
"""

from __future__ import annotations

import json
import os

import numpy as np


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
