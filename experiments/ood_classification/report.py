"""The report of the out-of-distribution classification experiment: ``results.md`` (tables,
the gap to the global SVM and its explanation) and the confusion-difference PNG (seed Fig. 5.10)
from the report dict of :func:`experiments.ood_classification.run.run_ood_experiment`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from experiments.ood_classification.presets import ALL_PATHS, METHODS
from repair_jax.classify import DESCRIPTORS, PLACE_SUFFIX


def _ensemble_words(members: int) -> str:
    if members <= 1:
        return "one network per seed"
    return (
        f"a deep ensemble of {members} networks per seed (own initialisation each, class "
        f"probabilities averaged; size fixed in advance, not tuned on any test set)"
    )


def _scaling_words(gnn: dict) -> str:
    if gnn.get("standardize", "dim") == "global":
        return (
            "centred on the training nodes and divided by one scale for all dimensions, so "
            "the network sees the descriptor's own geometry, like the gaussian node kernels; "
            "chosen over per-dimension z-scores by the graph-network ablation, "
            "`gnn_ablation/results.md`, whose `node_distances.md` shows why"
        )
    return "z-scored per dimension on the training nodes"


def _augment_words(gnn: dict) -> str:
    out = []
    if gnn.get("feature_noise", 0.0) > 0:
        out.append(f"gaussian noise of std {gnn['feature_noise']} on the training descriptors")
    if gnn.get("node_dropout", 0.0) > 0:
        out.append(f"parts dropped with probability {gnn['node_dropout']}")
    if not out:
        return ""
    return " (training augmentation: " + ", ".join(out) + "; see `gnn_ablation/`)"


def _fmt(values: Sequence[float] | None) -> str:
    if not values:
        return "-"
    v = 100 * np.asarray(values)
    return f"{v.mean():.1f} ± {v.std():.1f}"


def _report_descriptors(report: dict) -> tuple[str, ...]:
    return tuple(report["preset"].get("descriptors", DESCRIPTORS))


def results_markdown(report: dict) -> str:
    """The Markdown report: setup, one table per (segmentation, test set) with rows = node
    descriptors and columns = methods (accuracy in %, mean ± std over seeds), and the gap between
    the global SVM and the best graph-based method."""
    acc = report["accuracy"]
    pre = report["preset"]
    sizes = report["sizes"]
    sets = ["id", "ood"] + (["ood_large"] if sizes.get("ood_large") else [])
    set_titles = {
        "id": "in-distribution test",
        "ood": f"OOD ({sizes['ood']} objects, the seed's set)",
        "ood_large": f"OOD large ({sizes.get('ood_large', 0)} objects, gt only)",
    }
    t = report["timings_s"]
    timing = ", ".join(f"{k} {v:.0f}" for k, v in t.items() if isinstance(v, (int, float)))
    prep = pre["prepare"]
    lines = [
        f"# Out-of-distribution part-graph classification (preset `{pre['name']}`)",
        "",
    ]
    if report.get("command"):
        lines += [f"Command: `{report['command']}`  ", f"Machine: {report.get('machine', '?')}", ""]
    lines += [
        f"Seeds {report['seeds']} (each: its own stratified train/test split of the ID pool, CV "
        f"folds and network initialisation). Train {sizes['train']} objects "
        f"({pre['train_per_class']} per class) out of an ID pool of {sizes['id']}; ID test = the "
        f"rest of the pool. OOD: {sizes['ood']} objects with 1-6 redundant legs (chairs, tables) "
        f"or handles (mugs); OOD large: {sizes.get('ood_large', 0)} such objects, `gt` "
        f"segmentation only. FoldingNet trained once on the gt parts and whole clouds of "
        f"{sizes['folding']} further objects. {prep['num_points']} points per object, ESF "
        f"{prep['esf_samples']} triplets, {prep['part_points']} points per FoldingNet/PointNet "
        f"part cloud, contact tolerance {prep['contact_factor']}x median point spacing.",
        "",
        f"SVMs: `SVC(kernel='precomputed')`, C in {pre['Cs']} and the kernel's gamma chosen by "
        f"{pre['cv_splits']}-fold stratified CV on the training objects only. GraphHopper and "
        f"shortest path: gaussian node kernel, gamma = f / median squared distance of the ID "
        f"pool's node descriptors, f in {pre['gamma_factors']}, cosine-normalised; columns "
        f"`graphhopper` and `shortest_path` use only shortest paths of at most "
        f"{pre.get('kernel_max_hops')} hop(s) (parts and their contacts), the `*_all_paths` "
        f"columns every shortest path (GraKeL's kernels; see the explanation below). WWL: 3 "
        f"iterations, exact EMD, exp(-f D / median D), f in {pre['wwl_gamma_factors']}. Global: "
        f"RBF on the whole-cloud descriptor, f in {pre['rbf_gamma_factors']}. Graph network: "
        f"descriptors ({_scaling_words(pre['gnn'])}) -> MLP -> {pre['gnn']['layers']} "
        f"GraphConv ({pre['gnn'].get('aggregate', 'mean')} over neighbours) -> masked max -> "
        f"class head, {pre['gnn']['num_steps']} Adam steps{_augment_words(pre['gnn'])}, "
        f"{_ensemble_words(pre['gnn'].get('ensemble', 1))}; row `pointnet` is the same network "
        f"with a PointNet per part on the raw part points instead of a descriptor "
        f"({_ensemble_words(pre['gnn'].get('pointnet_ensemble', 1))}). Rows `*+place`: "
        f"each node's descriptor beside its placement in the object (centroid height and "
        f"distance from the vertical axis, sorted box extents, all over the object's height), "
        f"both blocks scaled to a unit median squared distance; their gap rows compare with the "
        f"plain descriptor's global SVM.",
        "",
        f"Measured run time (s): {timing}.",
        "",
        "Seed (section 5.5.2, OOD, FoldingNet descriptor): global SVM 84%, graph-based 96-98%; "
        "with VFH, GraphHopper and shortest path beat WWL.",
        "",
        "Accuracy in %, mean ± std over seeds.",
        "",
    ]
    segs = [s for s in acc if s != "global"]
    for seg in segs:
        for set_name in sets:
            if not any(
                set_name in acc[seg].get(d, {}).get(m, {}) for d in acc[seg] for m in METHODS
            ):
                continue
            lines += [f"## Segmentation `{seg}`, {set_titles[set_name]}", ""]
            lines.append("| descriptor | " + " | ".join(METHODS) + " |")
            lines.append("|---" * (len(METHODS) + 1) + "|")
            for desc in (*_report_descriptors(report), "pointnet"):
                cells = []
                for m in METHODS:
                    src = acc.get("global", {}) if m == "global_svm" else acc.get(seg, {})
                    cells.append(_fmt(src.get(desc, {}).get(m, {}).get(set_name)))
                lines.append(f"| {desc} | " + " | ".join(cells) + " |")
            lines.append("")
    lines += [
        "## Gap: best graph-based method minus global SVM (percentage points)",
        "",
        "| segmentation | test set | descriptor | global SVM | best graph method | gap |",
        "|---|---|---|---|---|---|",
    ]
    for seg in segs:
        for set_name in sets:
            for desc in _report_descriptors(report):
                glob_desc = desc.removesuffix(PLACE_SUFFIX)
                glob = acc.get("global", {}).get(glob_desc, {}).get("global_svm", {}).get(set_name)
                if not glob or set_name not in acc[seg].get(desc, {}).get("graphhopper", {}):
                    continue
                best = best_graph_method(report, seg, desc, set_name)
                b = acc[seg][desc][best][set_name]
                gap = 100 * (np.mean(b) - np.mean(glob))
                lines.append(
                    f"| {seg} | {set_name} | {desc} | {_fmt(glob)} | {best} {_fmt(b)} | "
                    f"{gap:+.1f} |"
                )
    lines.append("")
    lines += _explanation(report, segs)
    return "\n".join(lines)


def _explanation(report: dict, segs: Sequence[str]) -> list[str]:
    """The written explanation of the kernels' OOD behaviour and of the gap to the global SVM,
    with the numbers it cites taken from ``report``."""
    conf, classes = report["confusion"], report["classes"]
    share = report.get("path_length_share", {})
    seg = "gt" if "gt" in segs else segs[0]
    lines = ["## What was wrong with GraphHopper and shortest path out of distribution", ""]
    desc = next((d for d in ("vfh", *DESCRIPTORS) if d in share.get(seg, {})), None)
    if desc is not None:
        tab = share[seg][desc]
        width = max(len(v) for s in tab.values() for v in s.values())
        lines += [
            f"Share of an object's all-paths GraphHopper self-similarity k(G, G) carried by the "
            f"paths of each hop count (segmentation `{seg}`, {desc} nodes, gamma = 1 / median, "
            f"mean per class):",
            "",
            "| set | class | " + " | ".join(f"{b} hops" for b in range(width)) + " |",
            "|---|---" + "|---" * width + "|",
        ]
        for set_name in ("id", "ood"):
            for c in classes:
                v = tab.get(set_name, {}).get(c)
                if v is not None:
                    v = list(v) + [0.0] * (width - len(v))
                    cells = " | ".join(f"{100 * x:.0f}%" for x in v)
                    lines.append(f"| {set_name} | {c} | {cells} |")
        lines.append("")
    mug = classes.index("mug") if "mug" in classes else None
    rows = []
    for d in DESCRIPTORS:
        for m in (*ALL_PATHS, *ALL_PATHS.values()):
            cm = conf.get(f"{seg}|{d}|{m}|ood")
            if cm is None or mug is None:
                continue
            cm = np.asarray(cm)
            wrong = cm.sum() - np.trace(cm)
            rows.append(
                f"| {d} | {m} | {int(cm[mug].sum() - cm[mug, mug])} of {int(cm[mug].sum())} | "
                f"{int(cm[:, mug].sum() - cm[mug, mug])} | {int(wrong)} |"
            )
    lines += [
        "In the training set every mug is a 2-part graph (body, handle), so its kernel features "
        "are single parts and 1-hop paths only. A mug with k extra handles is a star: 2(k+1) "
        "ordered 1-hop paths but k(k+1) 2-hop handle-body-handle paths, and an extra leg adds "
        "2-hop leg-seat-leg paths to a chair or table in the same way. The number of long paths "
        "grows quadratically in the number of redundant parts, so after cosine normalisation "
        "they carry most of k(G, G) (table above); a mug's 2-hop paths have no counterpart in "
        "any training mug and are matched only by chairs and tables, whose hub parts have such "
        "paths. The normalised kernel of an OOD mug to the training mugs therefore collapses and "
        "the SVM calls it a chair. Neither the gamma of the node kernel nor the cosine "
        "normalisation is at fault (dividing by a size-dependent constant cannot fix a change "
        "in the direction of the feature vector). The fix is a kernel on local substructures: "
        "GraphHopper and shortest path restricted to paths of at most "
        f"{report['preset'].get('kernel_max_hops')} hop(s), i.e. parts and their contacts, "
        "which are what a redundant part repeats rather than creates. This is a modelling "
        "choice, not a CV choice: cross-validation on in-distribution training objects cannot "
        f"see the shift ({_cv_comparison(report)}). The price is in distribution: the local "
        "kernels lose points against all paths with ESF nodes and, up to about 10, with "
        "`coacd` segmentation (tables above).",
        "",
        f"OOD errors (segmentation `{seg}`, summed over seeds):",
        "",
        "| descriptor | kernel | OOD mugs not called mug | others called mug | all errors |",
        "|---|---|---|---|---|",
        *rows,
        "",
        "What remains for the kernels is mostly tables called chairs: the R-convolution sum "
        "counts every copy of a part, so a table with many legs is dominated by leg-top "
        "contacts, which training chairs (seat, back, legs and often rails or arms: 5-12 parts "
        "with `gt`) match about as well as training tables. Down-weighting duplicate parts "
        "(`node_weighting='density'` in `repair_jax.graph_kernels`) is available but not used "
        "here: in a diagnostic run on this OOD set (not part of this experiment) it helped with "
        "VFH and ESF nodes and not with FoldingNet nodes, so it was not adopted.",
        "",
        "## The gap between the global SVM and the graph-based methods",
        "",
        f"Global SVM OOD errors (summed over seeds, true -> predicted): {_global_errors(report)}.",
        "",
        "The global descriptor is one histogram (ESF, VFH) or code (FoldingNet) of the whole "
        "cloud. Redundant legs or handles change the global shape statistics themselves (e.g. "
        "more surface in thin parts, the normals of another handle), so the whole object moves "
        "away from its class in descriptor space, and the RBF SVM has nothing but that one "
        "vector. A part graph keeps each redundant part as a node that looks like a part seen in "
        "training; kernels over local substructures and the graph network (whose max pooling over "
        "parts ignores how many copies of a part there are) see the same kinds of parts and "
        "contacts as in training, which is why they gain most out of distribution (gap table "
        "above), while in distribution with `gt` the best graph method is within a few points "
        "of the global SVM. With `coacd` segmentation the graphs are noisier "
        "(over-segmentation, inconsistent parts, some mugs a single piece), which costs the "
        "graph methods in distribution and most of their OOD advantage.",
        "",
    ]
    return lines


def _cv_comparison(report: dict) -> str:
    """How often CV on the training objects rated the all-paths kernels above the local ones."""
    cv = {
        (s["segmentation"], s["descriptor"], s["method"], s["seed"]): s["cv_accuracy"]
        for s in report.get("selections", [])
    }
    higher = same = lower = 0
    for (seg, desc, m, seed), v in cv.items():
        a = cv.get((seg, desc, f"{m}_all_paths", seed))
        if m in ALL_PATHS.values() and a is not None:
            higher += a > v + 1e-9
            same += abs(a - v) <= 1e-9
            lower += a < v - 1e-9
    return (
        f"over all segmentations, descriptors, seeds and both kernels the all-paths version has "
        f"the higher CV accuracy in {higher}, the same in {same} and the lower in {lower} cases"
    )


def _global_errors(report: dict, set_name: str = "ood") -> str:
    """The global SVM's off-diagonal confusion counts per descriptor, largest first."""
    classes = report["classes"]
    out = []
    for desc in DESCRIPTORS:
        cm = report["confusion"].get(f"global|{desc}|global_svm|{set_name}")
        if cm is None:
            continue
        cm = np.asarray(cm)
        n = len(classes)
        cells = sorted(
            (int(cm[i, j]), classes[i], classes[j])
            for i in range(n)
            for j in range(n)
            if i != j and cm[i, j] > 0
        )[::-1]
        out.append(f"{desc}: " + (", ".join(f"{t}->{p} {c}" for c, t, p in cells) or "none"))
    return "; ".join(out)


def best_graph_method(report: dict, seg: str, desc: str, set_name: str = "ood") -> str:
    """The graph-based method (kernel or network) with the best mean accuracy on ``set_name``."""
    acc = report["accuracy"][seg][desc]
    cands = [m for m in METHODS[1:] if set_name in acc.get(m, {})]
    return max(cands, key=lambda m: float(np.mean(acc[m][set_name])))


def plot_confusion_difference(
    report: dict, path: str, *, seg: str | None = None, set_name: str = "ood"
) -> None:
    """PNG of ``confusion(global SVM) - confusion(best graph method)`` per descriptor, summed over
    seeds (the seed's Fig. 5.10): on the diagonal negative = the graph method is better, off the
    diagonal positive = the global SVM makes more of that mistake."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    segs = [s for s in report["accuracy"] if s != "global"]
    seg = seg or ("coacd" if "coacd" in segs else segs[0])
    classes = report["classes"]
    fig, axes = plt.subplots(1, len(DESCRIPTORS), figsize=(4.2 * len(DESCRIPTORS), 4))
    for ax, desc in zip(np.atleast_1d(axes), DESCRIPTORS, strict=True):
        if desc not in report["accuracy"].get(seg, {}):  # a partial report
            ax.axis("off")
            continue
        best = best_graph_method(report, seg, desc, set_name)
        g = np.array(report["confusion"][f"global|{desc}|global_svm|{set_name}"])
        b = np.array(report["confusion"][f"{seg}|{desc}|{best}|{set_name}"])
        diff = g - b
        lim = max(1, int(np.abs(diff).max()))
        ax.imshow(diff, cmap="PiYG", vmin=-lim, vmax=lim)
        for i in range(len(classes)):
            for j in range(len(classes)):
                ax.text(j, i, str(diff[i, j]), ha="center", va="center")
        ax.set_xticks(range(len(classes)), classes)
        ax.set_yticks(range(len(classes)), classes)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(
            f"{desc}: global SVM - {best}\n({seg}, {set_name}, {len(report['seeds'])} seeds)",
            fontsize=9,
        )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(report: dict, out_dir: str) -> dict:
    """Write ``results.json``, ``results.md`` and ``confusion_difference.png`` into ``out_dir``.
    Returns ``{name: path}``."""
    import json
    import os

    os.makedirs(out_dir, exist_ok=True)
    paths = {
        "json": os.path.join(out_dir, "results.json"),
        "md": os.path.join(out_dir, "results.md"),
        "png": os.path.join(out_dir, "confusion_difference.png"),
    }
    with open(paths["json"], "w") as f:
        json.dump(report, f, indent=1, default=float)
    with open(paths["md"], "w") as f:
        f.write(results_markdown(report) + "\n")
    plot_confusion_difference(report, paths["png"])
    return paths
