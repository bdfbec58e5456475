"""Rendering of the segmentation experiment's results as Markdown (``results.md``)."""

from __future__ import annotations


def segmentation_table(results: dict[str, dict[str, dict[str, float]]]) -> str:
    """A Markdown table of ``run.evaluate_segmentation`` results, one row per config and class."""
    lines = [
        "| settings | class | ARI mean | ARI min | parts gt | parts found | abs part error"
        " | s/object |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, per_class in results.items():
        for label, r in per_class.items():
            lines.append(
                f"| {name} | {label} | {r['ari_mean']:.3f} | {r['ari_min']:.3f} | "
                f"{r['parts_gt']:.1f} | {r['parts_pred']:.1f} | {r['abs_part_error']:.1f} | "
                f"{r['seconds_per_object']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def results_markdown(payload: dict, preset_name: str) -> str:
    """``results.md`` for the payload that ``run.run_preset`` writes to ``results.json``."""
    preset = payload["preset"]
    methods = payload["recommended_methods"]
    return (
        "# Segmentation against ground-truth parts\n\n"
        f"Command: `{payload['command']}`  \nMachine: {payload['machine']}; load average at end "
        f"{payload['load_average_at_end']:.2f}  \n"
        f"Preset: {preset_name} ({preset['count']} objects per class, {preset['num_points']} "
        f"points); wall time {payload['wall_seconds']:.0f} s.\n\n"
        f"## Held-out objects (seed {preset['seed']})\n\n"
        '`coacd-tuned` (before): `segment(obj, points, method="coacd")`, union + CoACD with '
        "the per-class settings of `config_for(label)` (crease-plane splitting and merging). "
        '`recommended` (after): `segment(obj, points, method="auto")`, per class '
        + ", ".join(f"{k}: `{v}`" for k, v in methods.items())
        + " (union's surface cut at concave creases, `crease_config_for(label)`).\n\n"
        + segmentation_table(payload["results"])
        + f"\n## Objects the crease thresholds were tuned on (seed {preset['tuning_seed']})\n\n"
        + segmentation_table(payload["results_tuning_objects"])
    )
