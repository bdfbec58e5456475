"""Learning curves of the box ablation's runs: validation ratio and rotation error against steps.

    python -m experiments.box_ablation.curves /tmp/box_seed_curves/chamfer \\
        /tmp/box_seed_curves/emd --out docs/box_ablation_seed

reads the ``runs/*/metrics.jsonl`` of each ablation folder (finished or still training) and
writes ``learning_curves.png``, ``learning_curves.md`` (the table per budget) and
``learning_curves.json`` (the eval rows). Under the faithful row's constant learning rate a
run's first ``B`` steps do not depend on its total steps and the batch of step ``k`` only on
``(seed, k)``, so one long run per (loss, configuration) gives the curve of every shorter
budget; the table gives, per budget ``B``, the validation ratio at ``B`` and at the evaluation
that :mod:`experiments.box_ablation.select` would choose (best of the last ``last`` up to ``B``).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np

from experiments.box_ablation import select
from experiments.box_ablation.run import CONFIGS, SEED_TABLE_6_7
from repair_jax.train import read_metrics

BUDGETS = (250, 500, 1000, 1500, 2000, 3000, 4000, 5000, 6000, 7000, 8000, 9000, 10000)


def read_curves(folders: list[str]) -> dict[str, dict]:
    """``{run name: {"loss", "config", "settings", "evals"}}`` from ablation output folders
    (``loss/variant/config``; a run found in several folders is taken from the last one)."""
    runs = {}
    for folder in folders:
        for path in sorted(glob.glob(os.path.join(folder, "runs", "*", "metrics.jsonl"))):
            workdir = os.path.dirname(path)
            with open(os.path.join(workdir, "config.json")) as f:
                config = json.load(f)
            # read_metrics: rows re-logged after a resume replace the earlier ones.
            evals = [r for r in read_metrics(workdir) if r.get("kind") == "eval"]
            name = f"{config['loss']}/{config['variant']['name']}/{config['config']}"
            runs[name] = {
                "loss": config["loss"],
                "config": config["config"],
                "settings": config["settings"],
                "evals": evals,
            }
    return runs


def _metric(config: str) -> str:
    return "ratio" if SEED_TABLE_6_7[config]["cd_input"] else "cd"


def budget_rows(run: dict, last: int, budgets=BUDGETS) -> list[dict]:
    """Per budget the run has reached: the curve row at ``B`` and the row chosen on validation
    among the last ``last`` evaluations up to ``B`` (``{budget, final, chosen}``)."""
    every = run["settings"]["curve_every"]
    by_step = {r["step"]: r for r in run["evals"]}
    rows = []
    for b in budgets:
        steps = select.window_steps(b, every, last)
        if b not in by_step or any(s not in by_step for s in steps):
            continue
        rows.append(
            {"budget": b, "final": by_step[b], "chosen": select.choose(run["evals"], steps)}
        )
    return rows


def _cell(row: dict, config: str) -> str:
    m = _metric(config)
    value = f"{100 * row[m]:.2f}%" if m == "ratio" else f"{row[m]:.5f}"
    return f"{value} / {row['rot_err_deg']:.1f}"


def curves_markdown(runs: dict[str, dict], last: int, header: tuple[str, ...] = ()) -> str:
    """The table: per run and budget, validation ratio (CD recon for ``none``) / median
    rotation error (deg) at the budget and at the validation-chosen evaluation; ``header``:
    Markdown lines put under the title."""
    lines = [
        "# Learning curves of the faithful row (validation set)",
        "",
        *header,
        "",
        "Steps reached per run: "
        + ", ".join(f"{n} {r['evals'][-1]['step'] if r['evals'] else 0}" for n, r in runs.items())
        + ".",
        "",
        f"Validation set: the curve set of each run (`make_eval_set(seed + 1)`, "
        f"{next(iter(runs.values()))['settings']['curve_examples']} manipulations), disjoint "
        "from the test set. Cells: ratio (CD recon for `none`) / median rotation error (deg); "
        f"*chosen*: the best validation CD among the last {last} evaluations up to the budget "
        "(what `select_last` picks), with its step.",
        "",
        "| run | seed | budget | at the budget | chosen | chosen step |",
        "|---|---|---|---|---|---|",
    ]
    for name, run in runs.items():
        seed = SEED_TABLE_6_7[run["config"]]
        target = (
            f"{100 * seed['cd_recon'] / seed['cd_input']:.1f}%"
            if seed["cd_input"]
            else f"{seed['cd_recon']}"
        )
        for r in budget_rows(run, last):
            lines.append(
                f"| {name} | {target} | {r['budget']} | {_cell(r['final'], run['config'])} | "
                f"{_cell(r['chosen'], run['config'])} | {r['chosen']['step']} |"
            )
    return "\n".join(lines) + "\n"


def plot_learning_curves(runs: dict[str, dict], path: str) -> None:
    """Rows: validation ratio (CD recon for ``none``), median rotation error; columns:
    configurations; one line per loss, the seed's value dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs = [c for c in CONFIGS if any(r["config"] == c for r in runs.values())]
    fig, axes = plt.subplots(2, len(configs), figsize=(3.6 * len(configs), 5.4), squeeze=False)
    for j, config in enumerate(configs):
        m = _metric(config)
        for run in (r for r in runs.values() if r["config"] == config):
            steps = np.array([e["step"] for e in run["evals"]])
            values = np.array([e[m] for e in run["evals"]])
            values = 100 * values if m == "ratio" else np.maximum(values, 1e-12)  # log: no 0
            axes[0, j].plot(steps, values, label=run["loss"])
            axes[1, j].plot(steps, [e["rot_err_deg"] for e in run["evals"]], label=run["loss"])
        seed = SEED_TABLE_6_7[config]
        target = 100 * seed["cd_recon"] / seed["cd_input"] if m == "ratio" else seed["cd_recon"]
        axes[0, j].axhline(target, color="k", ls="--", lw=0.8, label="seed")
        if m == "cd":
            axes[0, j].set_yscale("log")
        else:
            axes[0, j].set_ylim(bottom=0)
        axes[0, j].set_title(config, fontsize=9)
        axes[0, j].set_ylabel("validation ratio (%)" if m == "ratio" else "validation CD recon")
        axes[1, j].set_ylabel("median rotation error (deg)")
        axes[1, j].set_xlabel("step")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("folders", nargs="+", help="box ablation output folders (with runs/)")
    p.add_argument("--out", required=True)
    p.add_argument("--last", type=int, default=5, help="evaluations the selection looks at")
    args = p.parse_args(argv)
    runs = read_curves(args.folders)
    if not runs:
        p.error(f"no runs/*/metrics.jsonl under {args.folders}")
    os.makedirs(args.out, exist_ok=True)
    plot_learning_curves(runs, os.path.join(args.out, "learning_curves.png"))
    from repair_jax.machine import machine_description

    header = (
        "Made by `python -m experiments.box_ablation.curves "
        + " ".join(argv or sys.argv[1:])
        + "`",
        f"on {machine_description()} (load average now {os.getloadavg()[0]:.1f}).",
    )
    with open(os.path.join(args.out, "learning_curves.md"), "w") as f:
        f.write(curves_markdown(runs, args.last, header))
    with open(os.path.join(args.out, "learning_curves.json"), "w") as f:
        json.dump(runs, f, indent=0)
    print(f"wrote {args.out}/learning_curves.png, .md, .json ({len(runs)} runs)")


if __name__ == "__main__":
    main()
