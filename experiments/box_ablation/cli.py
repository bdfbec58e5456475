"""The seed's box-manipulation ablation (section 6.3.1, Fig. 6.4/6.6, Table 6.7).

    python -m experiments.box_ablation                      # default preset (CPU)
    python -m experiments.box_ablation --preset smoke --out /tmp/box
    python -m experiments.box_ablation --preset seed        # the seed's row, CPU budgets
    python -m experiments.box_ablation --preset paper       # 50,000 iterations, for a GPU

Writes ``results.json``, ``results.md``, ``curves.png`` (Fig. 6.4) and ``reconstructions.png``
(Fig. 6.6) into ``--out``; each run checkpoints in ``--out/runs/<loss>_<variant>_<config>`` and a
killed ablation resumes where it stopped. The presets are in ``experiments.box_ablation.presets``,
the protocol and training in ``.run``, the report in ``.report``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

from experiments.args import check_output_folder, check_unique, non_negative_int, positive_int
from experiments.box_ablation import report as box_report
from experiments.box_ablation import run as box
from experiments.box_ablation.presets import DEFAULT, PAPER, PRESETS, SMOKE, Preset  # noqa: F401


def parse_args(argv=None) -> argparse.Namespace:
    """The flags, checked (exit code 2 on a bad one) before any work."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), default="default")
    p.add_argument("--loss", choices=("chamfer", "emd", "both"), default=None)
    p.add_argument("--configs", nargs="+", choices=box.CONFIGS, default=list(box.CONFIGS))
    p.add_argument("--variants", nargs="+", choices=sorted(box.VARIANTS), default=None)
    p.add_argument("--iterations", type=positive_int, default=None)
    p.add_argument("--batch-size", type=positive_int, default=None)
    p.add_argument(
        "--rotation",
        choices=("quat", "6d"),
        default=None,
        help="override the rotation head of every row",
    )
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--out", default="results/box_ablation")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    check_unique(p, args.configs, "--configs")
    check_unique(p, args.variants, "--variants")
    check_output_folder(p, args.out)
    return args


def _use_compilation_cache(out: str) -> None:
    # The runs of one loss and row share their train/eval programs (the configuration only
    # changes the data), so a persistent compilation cache skips their recompiles.
    import jax

    jax.config.update("jax_compilation_cache_dir", os.path.abspath(os.path.join(out, "jax_cache")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def _choices(args: argparse.Namespace, preset: Preset):
    """``(losses, variants, settings per loss)`` of the preset with the flags' overrides."""
    if args.loss is None:
        losses = preset.losses
    else:
        losses = ("chamfer", "emd") if args.loss == "both" else (args.loss,)
    variants = [box.VARIANTS[v] for v in (args.variants or preset.variants)]
    if args.rotation:
        variants = [dataclasses.replace(v, rotation=args.rotation) for v in variants]
    overrides = {}
    if args.iterations is not None:
        overrides["iterations"] = args.iterations
    if args.batch_size is not None:
        overrides["batch_size"] = args.batch_size
    settings = {
        name: dataclasses.replace(getattr(preset, name), **overrides) for name in ("chamfer", "emd")
    }
    return losses, variants, settings


def _run_settings(args, preset: Preset, settings: dict, loss: str, config: str):
    """The ``(loss, config)`` run's settings: the preset's per-configuration steps, unless
    ``--iterations`` sets them for every run."""
    if args.iterations is not None:
        return settings[loss]
    return dataclasses.replace(settings[loss], iterations=preset.iterations(loss, config))


def _write(out: str, report: dict, results: list[dict]) -> None:
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(report, f, indent=1)
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(box_report.results_markdown(report))
    box_report.plot_curves(results, os.path.join(out, "curves.png"))
    box_report.plot_reconstructions(results, os.path.join(out, "reconstructions.png"))


def _print_run(r: dict) -> None:
    rows = [("final", r["summary"])]
    if "selected" in r:
        rows.append((f"val-selected step {r['selected']['step']}", r["selected"]["summary"]))
    for name, s in rows:
        print(
            f"    {name}: CD input {s['cd_input']:.4f}  CD recon {s['cd_recon']:.5f}  ratio "
            f"{100 * s['ratio']:.2f}%  rot {s['rot_err_deg_median']:.2f} deg",
            flush=True,
        )
    print(f"    ({r['train_seconds']:.0f} s of training)", flush=True)


def main(argv=None) -> dict:
    from repair_jax.machine import machine_description

    args = parse_args(argv)
    preset = PRESETS[args.preset]
    _use_compilation_cache(args.out)
    losses, variants, settings = _choices(args, preset)
    os.makedirs(args.out, exist_ok=True)
    reference = box.box_reference_cloud(1024, seed=args.seed)
    start = time.perf_counter()
    load_start = os.getloadavg()[0]  # a shared machine slows every run: record how busy it was
    report = {
        "machine": machine_description(),
        "preset": args.preset,
        "argv": argv,
        "settings": {k: dataclasses.asdict(v) for k, v in settings.items() if k in losses},
        "config_iterations": dict(preset.config_iterations) if args.iterations is None else {},
        "variants": [dataclasses.asdict(v) for v in variants],
        "seed": args.seed,
        "seed_table_6_7": box.SEED_TABLE_6_7,
        "protocol_check": box_report.cd_input_conventions(
            reference, preset.protocol_examples, args.seed
        ),
    }
    results = []
    runs = [(lo, v, c) for lo in losses for v in variants for c in args.configs]
    for i, (loss, variant, config) in enumerate(runs):
        print(f"[{i + 1}/{len(runs)}] {loss} / {variant.name} / {config}", flush=True)
        workdir = os.path.join(args.out, "runs", f"{loss}_{variant.name}_{config}")
        r = box.run_box(
            reference,
            config,
            loss,
            variant,
            _run_settings(args, preset, settings, loss, config),
            seed=args.seed,
            workdir=workdir,
            progress=not args.no_progress,
        )
        _print_run(r)
        results.append(r)
        # Written after every run, so an interrupted ablation still leaves its finished rows.
        report["total_seconds"] = time.perf_counter() - start
        report["load_average"] = [round(load_start, 1), round(os.getloadavg()[0], 1)]
        report["complete"] = i + 1 == len(runs)
        report["runs"] = [{k: v for k, v in r.items() if k != "example"} for r in results]
        _write(args.out, report, results)
    print(
        f"wrote {args.out}/results.md, results.json, curves.png, reconstructions.png "
        f"({report['total_seconds']:.0f} s = {report['total_seconds'] / 60:.1f} min, load "
        f"average at start / end {report.get('load_average')}, {report['machine']})"
    )
    return report


if __name__ == "__main__":
    main()
