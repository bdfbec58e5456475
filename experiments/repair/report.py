"""The repair experiment's report: the Markdown table, training curves and repair renders."""

from __future__ import annotations

import numpy as np

from repair_jax import repair

_METRIC_COLUMNS = [
    ("cd_before", "CD before", "{:.4f}"),
    ("cd_after", "CD after", "{:.4f}"),
    ("part_accuracy", "part acc.", "{:.1%}"),
    ("shape_success", "shape succ.", "{:.1%}"),
    ("moved_success", "moved part succ.", "{:.1%}"),
    ("untouched_success", "untouched ok", "{:.1%}"),
    ("untouched_displacement", "untouched disp.", "{:.4f}"),
    ("rotation_error_deg", "rot. err (deg)", "{:.1f}"),
    ("translation_error", "trans. err", "{:.4f}"),
    ("detected", "moved part detected", "{:.1%}"),
    ("shape_success_rigid", "shape succ. up to a rigid motion", "{:.1%}"),
]


def _refine_line(cfg: dict) -> str:
    """How the main model's rows were predicted (``refine`` is absent from runs made before
    refinement existed: one pass)."""
    passes = cfg.get("refine", 0)
    if not passes:
        return "Every row: one model pass (no refinement)."
    return (
        f"Rows of `{cfg['models'][0]}`: {passes} refinement passes (`repair_jax.repair.refine`: "
        "the repair applied, the model asked again, its motion composed on the segments the "
        "one-motion prior keeps)."
    )


def _snap_line(cfg: dict) -> str:
    """Whether the any-frame rows snapped (absent from runs made before snapping existed)."""
    if not cfg.get("yaw_hypotheses"):
        return ""
    score = cfg.get("score") or "motion"
    scored = "" if score == "motion" else f" Hypotheses compared by the `{score}` score."
    if (cfg.get("facing_prior") or "none") != "none":
        scored += f" Facing prior `{cfg['facing_prior']}` (`predict_any_frame(facing_prior=...)`)."
    if cfg.get("snap"):
        return (
            "Any-frame rows: the chosen yaw hypothesis against the five yaws of the minimum-area "
            "rectangles of its repair, the best kept (`predict_any_frame(snap=True)`)." + scored
        )
    return "Any-frame rows: the best of the yaw hypotheses (no snapping)." + scored


def _base_words(cfg: dict) -> str:
    """The base stage of a run that had one (``base_steps``, as ``run`` resolved it)."""
    if not cfg.get("base_steps"):
        return ""
    return f"{cfg['base_steps']} steps as the default preset trains, then a fine-tune of "


def _extra_objects_words(cfg: dict) -> str:
    count = cfg.get("coacd_train_objects") or 0
    meshes = cfg.get("train_meshes")
    return (f" and {count} segmented by CoACD" if count else "") + (
        f" and the meshes of `{meshes}`" if meshes else ""
    )


def _training_words(cfg: dict) -> str:
    return (
        f"Training: {_base_words(cfg)}{cfg['steps']} steps x batch {cfg['batch_size']}, "
        f"{cfg['loss']} loss, {cfg['train_objects']} stored objects ({cfg['train_segmentation']}"
        f" segmentation){_extra_objects_words(cfg)} damaged afresh every step; budgets "
        f"{cfg['max_parts']} parts x {cfg['points_per_part']} points. "
    )


def results_markdown(results: dict) -> str:
    """The Markdown table of a run's results."""
    cfg = results["config"]
    lines = [
        f"# Object repair: {cfg['split']}",
        "",
        f"Command: `{results.get('command') or 'python -m experiments.repair'}`  ",
        f"Machine: {results['machine']}  ",
        (
            f"Evaluated checkpoint `{results['checkpoint']}` as `{cfg['models'][0]}` (not trained "
            f"in this run: its config.json says how it was trained); budgets {cfg['max_parts']} "
            f"parts x {cfg['points_per_part']} points. "
            if results.get("checkpoint")
            else _training_words(cfg)
        )
        + f"Total {results['total_seconds'] / 60:.1f} min.",
        "",
        "CD: Chamfer distance of the whole object to the undamaged one (squared NN, mean each "
        "way, summed). A part is placed when its own CD is below 0.01 (DGL part accuracy).",
        "Rows `*_one`: the same model with only its largest predicted rigid motion applied "
        '(`moved_parts="one"`, the prior that one part was damaged); every other segment '
        "is left where it is."
        + (
            " The model's poses taken relative to the common motion of the segments the prior "
            'drops (`one_motion="relative"`, `repair_jax.repair.evaluate.relative_to_rest`).'
            if cfg.get("one_motion") == "relative"
            else ""
        )
        + (
            ' Row `gt_so3` (no known up axis) relative to the rest, as `Repairer(frame="so3")`.'
            if results.get("so3_one_motion") == "relative" and cfg.get("one_motion") != "relative"
            else ""
        )
        + (
            f" Row `gt_so3`: up hypotheses `{results['so3_up_hypotheses']}`."
            if results.get("so3_up_hypotheses")
            else ""
        ),
        _refine_line(cfg),
        *([_snap_line(cfg)] if _snap_line(cfg) else []),
        "",
    ]
    header = "| model | test set | objects | " + " | ".join(c[1] for c in _METRIC_COLUMNS) + " |"
    lines += [header, "|" + " --- |" * (3 + len(_METRIC_COLUMNS))]
    for kind, entry in results["models"].items():
        for name, m in entry.items():
            if not isinstance(m, dict):
                continue
            cells = [fmt.format(m[key]) for key, _, fmt in _METRIC_COLUMNS]
            lines.append(f"| {kind} | {name} | {m['count']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Training time per model (s): "
        + ", ".join(f"{k} {v['train_seconds']:.0f}" for k, v in results["models"].items()),
        "",
    ]
    return "\n".join(lines)


def plot_curves(histories: dict, path) -> None:
    """Training loss and held-out metrics per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for kind, hist in histories.items():
        tr = [r for r in hist if r.get("kind") == "train"]
        ev = [r for r in hist if r.get("kind") == "eval"]
        axes[0].plot([r["step"] for r in tr], [r["loss"] for r in tr], label=kind)
        if ev:
            axes[1].plot([r["step"] for r in ev], [r["cd_after"] for r in ev], "o-", label=kind)
            axes[2].plot(
                [r["step"] for r in ev], [r["moved_success"] for r in ev], "o-", label=kind
            )
    for ax, title in zip(
        axes, ("train loss", "held-out CD after repair", "held-out moved-part success"), strict=True
    ):
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.legend()
    axes[0].set_yscale("log")
    axes[1].set_yscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def render_repairs(predict_fn, batch: repair.RepairBatch, path, count: int = 4) -> None:
    """Before / after / undamaged scatter renders of the first test objects, coloured by part."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from repair_jax import geometry

    count = min(count, batch.points.shape[0])
    sub = repair.RepairBatch(*(f[:count] for f in batch))
    t, q = predict_fn(sub)
    repaired = np.asarray(geometry.apply_pose_about(sub.points, sub.centers, t, q))
    fig = plt.figure(figsize=(9, 3 * count))
    cmap = plt.get_cmap("tab20")
    for i in range(count):
        mask = sub.point_mask[i] & sub.part_mask[i][:, None]
        colours = cmap(np.broadcast_to(np.arange(mask.shape[0])[:, None], mask.shape)[mask] % 20)
        for j, (pts, title) in enumerate(
            ((sub.points[i], "damaged"), (repaired[i], "repaired"), (sub.target[i], "undamaged"))
        ):
            ax = fig.add_subplot(count, 3, 3 * i + j + 1, projection="3d")
            p = pts[mask]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1, c=colours)
            ax.set_title(title, fontsize=9)
            ax.set_axis_off()
            lim = np.abs(sub.target[i][mask]).max()
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_zlim(0, 2 * lim)
    fig.tight_layout()
    fig.savefig(path, dpi=70)
    plt.close(fig)
