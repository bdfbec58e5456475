"""The real-mesh evaluation's report: summaries (:func:`summarise`), ``results.md``
(:func:`results_markdown`) and the before/after figure of each object (:func:`plot_object`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

FRAMES = ("loaded", "moved")


def _nanmean(values) -> float | None:
    """Mean of the finite values (None when there are none)."""
    v = np.asarray([x for x in values if x is not None], np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


def _segmentation_summary(rows: list[dict], method: str) -> dict:
    """One backend over the loaded objects: failures, ARI over the objects with known parts
    (mean over those that ran, and with failures counted as 0), segment counts, seconds."""
    scored = [r["segmentation"][method] for r in rows if method in r.get("segmentation", {})]
    known = [
        r["segmentation"][method]
        for r in rows
        if r.get("known_parts") and method in r.get("segmentation", {})
    ]
    aris = [s["ari"] for s in known if s["error"] is None]
    return {
        "meshes": len(scored),
        "failed": sum(s["error"] is not None for s in scored),
        "known_parts": len(known),
        "ari_mean": _nanmean(aris),
        "ari_mean_failures_as_0": _nanmean([s["ari"] or 0.0 for s in known]),
        "ari_min": min(aris) if aris else None,
        "seconds_per_mesh": _nanmean([s["seconds"] for s in scored]),
    }


def _frame_summary(reps: list[dict], frame: str) -> dict:
    """Pooled examples of ``reps`` in one frame: moved part placed, identity placed, untouched
    kept (fractions; None without examples)."""
    pooled = [rep[frame] for rep in reps if frame in rep]
    get = lambda key: [x for p in pooled for x in p[key]]  # noqa: E731
    return {
        "objects": len(pooled),
        "examples": len(get("moved_success")),
        "placed": _nanmean(get("moved_success")),
        "identity_placed": _nanmean(get("identity_moved_success")),
        "untouched_kept": _nanmean(get("untouched_success")),
        "cd_before": _nanmean(get("cd_before")),
        "cd_after": _nanmean(get("cd_after")),
    }


def repair_group(row: dict) -> str:
    """The summary row an object's repairs pool into: its class, or for a one-piece object
    repaired on automatic segments ``"<class>, <backend> segments"`` (reported apart)."""
    parts = row.get("repair_parts")
    return row["class"] if not parts else f"{row['class']}, {parts} segments"


def summarise(results: dict) -> dict:
    """``{"loading", "segmentation": {method: ...}, "repair": {class: {frame: ...}},
    "repair_objects": {name: {frame: ...}}}`` from the per-object rows."""
    rows = results["objects"]
    loaded = [r for r in rows if r["error"] is None]
    methods = results["config"]["methods"]
    repaired = [r for r in rows if r.get("repair")]
    classes = sorted({repair_group(r) for r in repaired})
    return {
        "loading": {"objects": len(rows), "failed": len(rows) - len(loaded)},
        "segmentation": {m: _segmentation_summary(loaded, m) for m in methods},
        "repair": {
            c: {
                f: _frame_summary([r["repair"] for r in repaired if repair_group(r) == c], f)
                for f in FRAMES
            }
            for c in classes
        },
        "repair_objects": {
            r["name"]: {f: _frame_summary([r["repair"]], f) for f in FRAMES} for r in repaired
        },
    }


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f}%"


def _cell(text: str, limit: int = 160) -> str:
    text = " ".join(str(text).split()).replace("|", "/")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def loading_table(rows: list[dict]) -> str:
    lines = [
        "| object | class | up | parts given | ground truth | parts | open parts | front | "
        "what the loader did |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["error"]:
            lines.append(
                f"| {r['name']} | {r['class']} | {r['up_axis']} | {r['parts_given']} | - | - | - "
                f"| {r['front'] or '-'} | **FAILED** {_cell(r['error'])} |"
            )
            continue
        truth = r["loader_parts"] if r["known_parts"] else "unknown (one piece)"
        lines.append(
            f"| {r['name']} | {r['class']} | {r['up_axis']} | {r['parts_given']} | {truth} | "
            f"{r['parts']} | {r['open_parts']} | {r['front'] or '-'} | "
            f"{_cell('; '.join(r['report']), 240)} |"
        )
    return "\n".join(lines) + "\n"


def _seg_cell(s: dict) -> str:
    if s["error"]:
        return f"**FAILED** {_cell(s['error'], 100)}"
    ari = "" if s["ari"] is None else f"{s['ari']:.3f} "
    return f"{ari}(K={s['segments']}, {s['seconds']:.1f} s)"


def segmentation_tables(rows: list[dict], summary: dict, methods) -> str:
    lines = [
        "| backend | meshes | failed | with known parts | ARI mean (ran) | ARI mean (failed = 0) "
        "| ARI min | s/mesh |",
        "|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda x, spec: "-" if x is None else format(x, spec)  # noqa: E731
    for m in methods:
        s = summary[m]
        lines.append(
            f"| {m} | {s['meshes']} | {s['failed']} | {s['known_parts']} | "
            f"{fmt(s['ari_mean'], '.3f')} | {fmt(s['ari_mean_failures_as_0'], '.3f')} | "
            f"{fmt(s['ari_min'], '.3f')} | {fmt(s['seconds_per_mesh'], '.1f')} |"
        )
    lines += ["", "| object | parts | " + " | ".join(methods) + " |"]
    lines.append("|---|---|" + "---|" * len(methods))
    for r in rows:
        if r["error"]:
            continue
        parts = r["parts"] if r["known_parts"] else "unknown"
        cells = [_seg_cell(r["segmentation"][m]) for m in methods]
        lines.append(f"| {r['name']} | {parts} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _frame_cells(s: dict) -> str:
    return (
        f"{_pct(s['placed'])} | {_pct(s['identity_placed'])} | {_pct(s['untouched_kept'])} | "
        f"{s['examples']}"
    )


def misses(rep: dict, frame: str) -> dict:
    """The examples of one object in one frame whose moved part was not placed, by cause:
    ``{"other_part": n, "imprecise": n, "nothing_moved": n, "pairs": {"damaged -> moved": n}}``
    (the repair moved another segment than the damaged one, moved the damaged one short of its
    place, or moved nothing); empty where the run recorded no attribution."""
    scores = rep.get(frame) or {}
    if "moved_segment" not in scores:
        return {}
    names = rep.get("segment_names")
    name = lambda k: names[k] if names and k is not None else str(k)  # noqa: E731
    out = {"other_part": 0, "imprecise": 0, "nothing_moved": 0, "pairs": {}}
    for ok, dam, mov in zip(
        scores["moved_success"], scores["damaged_segment"], scores["moved_segment"], strict=True
    ):
        if ok == 1.0:
            continue
        if mov is None:
            out["nothing_moved"] += 1
        elif mov == dam:
            out["imprecise"] += 1
        else:
            out["other_part"] += 1
            pair = f"{name(dam)} -> {name(mov)}"
            out["pairs"][pair] = out["pairs"].get(pair, 0) + 1
    return out


def _misses_cell(m: dict) -> str:
    """``misses`` in words: ``"3 imprecise, 2 other part (leg_0 -> back 2)"``."""
    if not m:
        return "-"
    words = [f"{m[k]} {k.replace('_', ' ')}" for k in ("imprecise", "nothing_moved") if m[k]]
    if m["other_part"]:
        top = sorted(m["pairs"].items(), key=lambda kv: -kv[1])[:2]
        words.append(f"{m['other_part']} other part ({', '.join(f'{p} {n}' for p, n in top)})")
    return ", ".join(words) or "none"


def repair_tables(rows: list[dict], summary: dict) -> str:
    head = "| moved placed | identity placed | untouched kept | examples "
    lines = ["| class | frame | objects " + head + "|", "|---|---|---" + "|---" * 4 + "|"]
    for label, frames in summary["repair"].items():
        for frame, s in frames.items():
            lines.append(f"| {label} | {frame} | {s['objects']} | {_frame_cells(s)} |")
    lines += ["", "| object | class | frame " + head + "| misses | errors |"]
    lines.append("|---|---|---" + "|---" * 6 + "|")
    for r in rows:
        rep = r.get("repair")
        if not rep:
            continue
        errors = rep.get("error") or "; ".join(f"seed {k}: {v}" for k, v in rep["errors"].items())
        for frame in FRAMES:
            s = summary["repair_objects"][r["name"]][frame]
            lines.append(
                f"| {r['name']} | {repair_group(r)} | {frame} | {_frame_cells(s)} | "
                f"{_cell(_misses_cell(misses(rep, frame)), 120)} | "
                f"{_cell(errors, 120) if errors else '-'} |"
            )
    return "\n".join(lines) + "\n"


def _checkpoint_words(cfg: dict) -> str:
    """The repairers in words: the shipped checkpoints, and any class given another one."""
    given = cfg.get("checkpoints") or ()
    if not given:
        return "shipped checkpoint"
    named = ", ".join(f"{label}: `{checkpoint}`" for label, checkpoint in given)
    return f"shipped checkpoint, except ({named})"


def results_markdown(results: dict) -> str:
    """``results.md`` of :func:`experiments.real_meshes.run.run`'s results."""
    cfg, summary, rows = results["config"], results["summary"], results["objects"]
    threshold = results["part_cd_threshold"]
    return (
        "# Real meshes: loading, segmentation and repair\n\n"
        f"Command: `{results['command']}`  \nMachine: {results['machine']}  \n"
        f"Data: `{results['data']}` ({len(rows)} objects, {summary['loading']['failed']} failed "
        f"to load); wall time {results['wall_seconds']:.0f} s.\n\n"
        "## Loading\n\nCleaned, turned z-up and normalised (`load_mesh_parts(..., "
        "normalize=True)`). Ground truth: the loader's parts (connected pieces of the welded mesh "
        "unless the manifest gives one file per part); one piece means unknown parts (no ARI; "
        "repaired on its automatic segments when there are two or more, reported apart). Open "
        "parts: parts that are not watertight after cleaning.\n\n"
        + loading_table(rows)
        + f"\n## Segmentation\n\n{cfg['num_points']} points (`sample_surface_points`, seed "
        f"{cfg['seed']}); `segment(obj, points, method=...)`; ARI against the ground-truth parts "
        "where known, K = segments found.\n\n"
        + segmentation_tables(rows, summary["segmentation"], cfg["methods"])
        + "\n## Repair\n\nThe test protocol (`make_repair_example`, gt parts, one part damaged, "
        "an object of one piece: its segments (`segment_parts`, "
        f"{cfg.get('segmented_parts')}) as the parts; "
        f"the checkpoint's budgets and damage), {cfg['seeds']} seed(s) per object, repaired by the "
        f'class\'s {_checkpoint_words(cfg)} with `moved_parts="one"`. Frame `loaded`: '
        "as loaded and normalised (z-up; facing is whatever the file has). Frame `moved`: a "
        f"random yaw about z, scale log-uniform in {cfg['scale_range']} and offset up to "
        f"{cfg['max_offset']} applied to the model's input, poses mapped back before scoring. "
        "Placed: part Chamfer under "
        f"{threshold}; identity: no repair. Misses: the examples not placed, by cause (the "
        "repair moved the damaged part short of its place: imprecise; another part: other part, "
        "damaged -> moved).\n\n" + repair_tables(rows, summary)
    )


# --------------------------------------------------------------------------------------------
# Figure
# --------------------------------------------------------------------------------------------


def _scatter(ax, points: np.ndarray, colours: np.ndarray, title: str) -> None:
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("tab20")
    ids = np.asarray(colours)
    shade = (2 * ids + (ids // 10) % 2) % 20  # tab20's dark shades first: neighbours differ
    ax.scatter(*points.T, c=cmap(shade), s=2.0, linewidths=0)
    lo, hi = points.min(0), points.max(0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-6)
    for axis, m in zip("xyz", mid, strict=True):
        getattr(ax, f"set_{axis}lim")(m - half, m + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.2)
    ax.view_init(elev=20, azim=-60)
    ax.set_title(title, fontsize=7, y=0.95)
    ax.set_axis_off()


def _panels(figure: dict) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """``[(points [M, 3], colour ids [M], title)] * 2`` of one object."""
    rep = figure.get("repair")
    if rep is not None:
        mask = rep["mask"]
        ids = np.broadcast_to(np.arange(mask.shape[0])[:, None], mask.shape)[mask]
        placed = "moved part placed" if rep["placed"] == 1.0 else "moved part not placed"
        return [
            (rep["points"][mask], ids, "damaged (seed 0, as loaded)"),
            (rep["repaired"][mask], ids, f"repaired: {placed}"),
        ]
    if "cloud" not in figure:
        return []
    ok = [(m, ids) for m, ids in figure["labels"].items() if ids is not None]
    right = (figure["cloud"], ok[0][1], f"{ok[0][0]} segments") if ok else None
    left = (figure["cloud"], figure["gt_ids"], "loaded (one piece: no repair)")
    return [left, right] if right else [left]


def plot_object(figure: dict, path) -> str | None:
    """A 600 x 300 px PNG of one object (damaged vs repaired, coloured by part; or, without
    known parts, the loaded cloud and a segmentation); the file name, or None if nothing loaded."""
    panels = _panels(figure)
    if not panels:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6, 3), dpi=100)
    for k, (pts, ids, title) in enumerate(panels):
        _scatter(fig.add_subplot(1, 2, k + 1, projection="3d"), pts, ids, title)
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.9, wspace=0)
    fig.suptitle(f"{figure['name']} ({figure['label']})", fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path).name
