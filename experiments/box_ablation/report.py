"""The box ablation's report: the protocol check, the figures (seed Fig. 6.4, 6.6) and Markdown.

* :func:`cd_input_conventions`: which Chamfer convention gives the seed's "mean CD input".
* :func:`plot_curves`, :func:`plot_reconstructions`: ``curves.png``, ``reconstructions.png``.
* :func:`results_markdown`: ``results.md`` from the ``results.json`` dict;
  :func:`table_6_7_lines`: its summary in the seed's Table 6.7 layout.
"""

from __future__ import annotations

import numpy as np

from experiments.box_ablation.run import CONFIGS, SEED_TABLE_6_7

# --------------------------------------------------------------------------------------------
# The protocol check: which Chamfer convention gives the seed's "mean CD input"?
# --------------------------------------------------------------------------------------------


def cd_input_conventions(reference: np.ndarray, examples: int = 64, seed: int = 0) -> list[dict]:
    """Mean "CD input" of each manipulated configuration under alternative conventions.

    Conventions: squared or euclidean nearest-neighbour distances; the two directional means
    summed (ours, PyTorch3D) or averaged; and alternative rotation distributions (uniform
    Haar; Euler angles uniform in [0, 2 pi); quaternion components uniform in [0, 1]
    normalised) and translation ranges (U[-0.5, 0.5]; U[-0.25, 0.25]). Host-side (scipy
    KD-tree). Returns rows ``{config, rotation, translation, convention, value}``.
    """
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    ref = np.asarray(reference, np.float64)
    tree_ref = cKDTree(ref)
    rotations = {
        "haar": lambda: Rotation.random(random_state=rng).as_matrix(),
        "euler U[0,2pi)": lambda: Rotation.from_euler(
            "xyz", rng.uniform(0, 2 * np.pi, 3)
        ).as_matrix(),
        "quat U[0,1]^4": lambda: Rotation.from_quat(rng.uniform(0, 1, 4)).as_matrix(),
    }
    translations = {
        "U[-0.5,0.5]": lambda: rng.uniform(-0.5, 0.5, 3),
        "U[-0.25,0.25]": lambda: rng.uniform(-0.25, 0.25, 3),
    }

    def reductions(cloud):
        da, _ = tree_ref.query(cloud)
        db, _ = cKDTree(cloud).query(ref)
        return {
            "squared, sum of directional means (ours)": (da**2).mean() + (db**2).mean(),
            "squared, average of directional means": ((da**2).mean() + (db**2).mean()) / 2,
            "euclidean, sum of directional means": da.mean() + db.mean(),
            "euclidean, average of directional means": (da.mean() + db.mean()) / 2,
        }

    cases = []
    for tn, tf in translations.items():
        cases.append(("translation", "-", tn, lambda tf=tf: ref + tf()))
    for rn, rf in rotations.items():
        cases.append(("rotation", rn, "-", lambda rf=rf: ref @ rf().T))
        for tn, tf in translations.items():
            cases.append(
                ("translation_rotation", rn, tn, lambda rf=rf, tf=tf: (ref + tf()) @ rf().T)
            )
    rows = []
    for config, rn, tn, make in cases:
        acc: dict[str, list[float]] = {}
        for _ in range(examples):
            for k, v in reductions(make()).items():
                acc.setdefault(k, []).append(float(v))
        for k, v in acc.items():
            rows.append(
                {
                    "config": config,
                    "rotation": rn,
                    "translation": tn,
                    "convention": k,
                    "value": float(np.mean(v)),
                }
            )
    return rows


# --------------------------------------------------------------------------------------------
# Figures (seed Fig. 6.4 and 6.6)
# --------------------------------------------------------------------------------------------


CURVE_METRICS = {
    "cd": "CD",
    "emd": "EMD",
    "l2": "l2",
    "ratio": "ratio (validation)",
    "rot_err_deg": "rot err (deg, median)",
}
"""Curve-row keys plotted by :func:`plot_curves` (those the rows have), with axis labels."""


def plot_curves(results: list[dict], path: str) -> None:
    """Curves on the validation (curve) set per configuration; one PNG, rows = metric (CD, EMD,
    l2, and the validation ratio and median rotation error where the rows have them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(r["loss"], r["variant"]) for r in results})
    rows = [m for m in CURVE_METRICS if any(m in c for r in results for c in r["curves"])]
    fig, axes = plt.subplots(
        len(rows), len(keys), figsize=(3.2 * len(keys), 2.2 * len(rows)), squeeze=False, dpi=80
    )
    for j, (loss, variant) in enumerate(keys):
        for r in results:
            if (r["loss"], r["variant"]) != (loss, variant) or not r["curves"]:
                continue
            for i, metric in enumerate(rows):
                points = [(c["step"], max(c[metric], 1e-8)) for c in r["curves"] if metric in c]
                if points:  # log axis: zeros clipped
                    axes[i, j].plot(*np.asarray(points).T, label=r["config"], lw=1.2)
        for i, metric in enumerate(rows):
            ax = axes[i, j]
            ax.set_yscale("linear" if metric == "rot_err_deg" else "log")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(CURVE_METRICS[metric], fontsize=8)
            if i == 0:
                ax.set_title(f"{loss} loss, {variant}", fontsize=9)
            if i == len(rows) - 1:
                ax.set_xlabel("step")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_reconstructions(results: list[dict], path: str, max_points: int = 400) -> None:
    """Input (blue) versus reconstruction (red) 3D scatter of one held-out example per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({(r["loss"], r["variant"]) for r in results})
    configs = [c for c in CONFIGS if any(r["config"] == c for r in results)]
    fig = plt.figure(figsize=(2.6 * len(configs), 2.6 * len(keys)), dpi=60)
    for i, key in enumerate(keys):
        for j, config in enumerate(configs):
            match = [
                r for r in results if (r["loss"], r["variant"]) == key and r["config"] == config
            ]
            if not match:
                continue
            ax = fig.add_subplot(len(keys), len(configs), i * len(configs) + j + 1, projection="3d")
            inp = np.asarray(match[0]["example"]["input"])[:max_points]
            rec = np.asarray(match[0]["example"]["reconstruction"])[:max_points]
            ax.scatter(*inp.T, s=1, c="tab:blue", label="input")
            ax.scatter(*rec.T, s=1, c="tab:red", label="reconstruction")
            ax.set_title(f"{config}\n{key[0]}/{key[1]}", fontsize=7)
            ax.tick_params(labelsize=5)
            lo, hi = np.minimum(inp.min(0), rec.min(0)), np.maximum(inp.max(0), rec.max(0))
            c, r = (lo + hi) / 2, (hi - lo).max() / 2 + 1e-3
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def _run_rows(r: dict) -> list[str]:
    """A run's rows of the results table: its final params and, if the run chose them, the
    params of its best validation evaluation (``selected``)."""
    rows = [_run_row(r)]
    if "selected" in r:
        label = f"{r['variant']}, val-selected (step {r['selected']['step']})"
        rows.append(_run_row({**r, "variant": label, "summary": r["selected"]["summary"]}))
    return rows


def _seed_ratio(config: str) -> float:
    seed = SEED_TABLE_6_7[config]
    return seed["cd_recon"] / seed["cd_input"] if seed["cd_input"] else float("nan")


def table_6_7_lines(report: dict) -> list[str]:
    """Table 6.7's layout: per loss and row, CD recon of ``none`` and the ratio of each
    manipulated configuration, the seed's value in the header (runs missing: ``-``)."""
    configs = CONFIGS[1:]
    head = ["loss", "row", f"none: CD recon (seed {SEED_TABLE_6_7['none']['cd_recon']})"]
    head += [f"{c} (seed {100 * _seed_ratio(c):.1f}%)" for c in configs]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    found: dict[tuple[str, str], dict[str, dict]] = {}
    for r in report["runs"]:
        found.setdefault((r["loss"], r["variant"]), {})[r["config"]] = r["summary"]
        if "selected" in r:
            key = (r["loss"], f"{r['variant']}, val-selected")
            found.setdefault(key, {})[r["config"]] = r["selected"]["summary"]
    for (loss, row), by_config in found.items():
        none = by_config.get("none")
        cells = [loss, row, f"{none['cd_recon']:.5f}" if none else "-"]
        cells += [f"{100 * by_config[c]['ratio']:.2f}%" if c in by_config else "-" for c in configs]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _run_row(r: dict) -> str:
    """One run's row of the results table, beside the seed's Table 6.7 values."""
    s = r["summary"]
    seed = SEED_TABLE_6_7[r["config"]]
    seed_ratio = seed["cd_recon"] / seed["cd_input"] if seed["cd_input"] else float("nan")
    ratio = f"{100 * s['ratio']:.2f}%" if np.isfinite(s["ratio"]) else "-"
    sr = f"{100 * seed_ratio:.1f}%" if np.isfinite(seed_ratio) else "-"
    return (
        f"| {r['loss']} | {r['variant']} | {r['config']} | {s['cd_input']:.4f} | "
        f"{seed['cd_input']:.4f} | {s['cd_recon']:.5f} | {seed['cd_recon']:.4f} | {ratio} | "
        f"{sr} | {s['emd']:.4f} | {s['l2']:.4f} | {s['rot_err_deg_median']:.2f} | "
        f"{s['trans_err']:.4f} | {r['train_seconds']:.0f} |"
    )


def _protocol_check_lines(rows: list[dict]) -> list[str]:
    """The protocol-check section: the table of :func:`cd_input_conventions` and its reading."""
    lines = [
        "## Protocol check: mean CD input under alternative conventions",
        "",
        "Seed: translation 0.0832, rotation 0.0370, translation+rotation 0.1624. Ours (uniform "
        "rotations, U[-0.5, 0.5] translations, squared CD summed over both directions) is in the "
        "first rows; each row below changes one convention. Value / seed in brackets.",
        "",
        "| config | rotation | translation | convention | mean CD input | / seed |",
        "|---|---|---|---|---|---|",
    ]
    seeds = {k: v["cd_input"] for k, v in SEED_TABLE_6_7.items()}
    for p in rows:
        lines.append(
            f"| {p['config']} | {p['rotation']} | {p['translation']} | {p['convention']} | "
            f"{p['value']:.4f} | {p['value'] / seeds[p['config']]:.2f} |"
        )
    return [*lines, "", *protocol_explanation(rows)]


SELECTION_NOTE = (
    "**val-selected** rows: the same run scored with the params of its evaluation with the "
    "lowest mean CD on the validation (curve) set among its last `select_last` evaluations "
    "(`experiments/box_ablation/select.py`). The validation set is drawn from other keys "
    "(`seed + 1`) than the test set (`seed`) that every row of this table is scored on; the "
    "choice never looks at the test set. The step is in the row label."
)


def results_markdown(report: dict) -> str:
    """The Markdown report of an ablation (the ``results.json`` dict written by ``cli``)."""
    lines = [
        "# Box-manipulation ablation (seed section 6.3.1, Table 6.7)",
        "",
        f"Machine: {report['machine']}",
        f"Preset `{report['preset']}`, seed {report['seed']}, total time "
        f"{report['total_seconds'] / 60:.1f} min"
        + ("." if report.get("complete", True) else " (INCOMPLETE: interrupted; rerun resumes).")
        + (
            f" Load average (1 min) at start / end: {report['load_average']}."
            if "load_average" in report
            else ""
        )
        + (f" {report['note']}" if report.get("note") else ""),
        "",
        "Chamfer distance (CD): squared nearest-neighbour distances, mean in each direction, the "
        "two directions summed (PyTorch3D convention), on the full 1024-point clouds. EMD: exact "
        "assignment (scipy), mean euclidean matched distance (seed eq. 6.1), on the first "
        "examples of the held-out set. l2: distance between the clouds' means. Rotation error: "
        "median geodesic angle modulo the box's symmetries. Ratio = CD recon / CD input.",
        "",
        "| loss | row | config | CD input (ours) | CD input (seed) | CD recon (ours) | "
        "CD recon (seed) | ratio (ours) | ratio (seed) | EMD | l2 | rot err (deg, median) | "
        "trans err | train s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [row for r in report["runs"] for row in _run_rows(r)]
    lines += ["", "In Table 6.7's layout:", "", *table_6_7_lines(report)]
    if any("selected" in r for r in report["runs"]):
        lines += ["", SELECTION_NOTE]
    lines += [
        "",
        "Rows: **faithful** is the seed's plain architecture (PointNet, quaternion head, absolute "
        "translation, Adam at a constant learning rate, one pose). **improved** is our choice: "
        "6D rotation head, translation predicted relative to the input's centroid (minus the "
        "rotated centroid of the full reference), warmup+cosine learning rate, 6 pose "
        "hypotheses initialised at the 6 axis assignments of the box and trained "
        "winner-takes-all (min over hypotheses + 0.05 x mean), and at inference 24 test-time "
        "input rotations (the cube group, mapped back); of the 6 x 24 candidate poses the one "
        "whose posed full reference cloud has the smallest Chamfer distance to the input is "
        "kept. That selection uses only the input and the fixed reference, never the true pose. "
        "Step by step on the rotation configuration (Chamfer loss, 300 steps, batch 32 x 128, "
        "seed 0; ratio / median rotation error): one hypothesis 15.5% / 39 deg (250 steps, "
        "with an earlier version that gave the model the centroid of the reference subset); "
        "6 hypotheses 4.9% / 12.7 deg; + 6 test-time rotations 3.2% / 7.2 deg; + 24: 2.5% / "
        "5.0 deg.",
    ]
    lines += ["", "Settings per loss:", ""]
    for k, v in report["settings"].items():
        lines.append(f"- {k}: `{v}`")
    if report.get("config_iterations"):
        lines.append(
            f"- iterations per configuration (both losses): `{report['config_iterations']}`"
        )
    lines.append("- rows: " + "; ".join(f"`{v}`" for v in report["variants"]))
    lines += ["", *_protocol_check_lines(report["protocol_check"])]
    lines += ["", "![curves](curves.png)", "", "![reconstructions](reconstructions.png)", ""]
    return "\n".join(lines)


def protocol_explanation(rows: list[dict]) -> list[str]:
    """Markdown lines interpreting :func:`cd_input_conventions` against the seed's CD input."""
    seeds = {k: v["cd_input"] for k, v in SEED_TABLE_6_7.items()}
    out = ["**Which convention explains the gap?**", ""]
    for config in ("translation", "rotation", "translation_rotation"):
        cand = [r for r in rows if r["config"] == config]
        best = min(cand, key=lambda r: abs(np.log(r["value"] / seeds[config])))
        out.append(
            f"- {config}: closest is {best['convention']} (rotation {best['rotation']}, "
            f"translation {best['translation']}): {best['value']:.4f} vs seed {seeds[config]:.4f}."
        )

    def ours(config, conv="squared, sum of directional means (ours)"):
        for r in rows:
            ok_rot = r["rotation"] in ("haar", "-")
            ok_tr = r["translation"] in ("U[-0.5,0.5]", "-")
            if r["config"] == config and r["convention"] == conv and ok_rot and ok_tr:
                return r["value"]
        return float("nan")

    t, r, b = ours("translation"), ours("rotation"), ours("translation_rotation")
    st, sr, sb = seeds["translation"], seeds["rotation"], seeds["translation_rotation"]
    out += [
        "",
        f"Ratios between configurations do not depend on a constant factor (sum vs average of "
        f"the two directions, or any other rescaling): seed rotation/translation "
        f"{sr / st:.2f} and both/translation {sb / st:.2f}; ours {r / t:.2f} and {b / t:.2f}. "
        f"So no reduction convention alone reconciles all three values; the per-config "
        f"closest matches above need different conventions or rotation/translation "
        f"distributions for different rows. Our protocol follows the issue text (uniform SO(3) "
        f"rotations, U[-0.5, 0.5] translations, squared CD with the two directional means "
        f"summed; this check uses its own random draws, so it differs from the table by sampling "
        f"noise). The seed does not "
        f"state its convention, so the comparable figure is the ratio CD recon / CD input, "
        f"each measured in one convention.",
    ]
    return out
