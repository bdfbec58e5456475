"""Fault injection: bad command-line arguments (issue 12, Deliver 2).

Each command's ``main(argv)`` runs in-process with its work functions replaced by one that
fails the test if called, so a bad argument must stop the command (exit code 2, one line on
stderr, as argparse does) before any data preparation, model or output.
"""

import importlib

import jax.numpy as jnp
import numpy as np
import optax
import pytest

from repair_jax import train

# command -> (the functions that do its work, arguments making the rest of the command valid)
CLIS = {
    "box_ablation": (
        [
            "experiments.box_ablation.run.run_box",
            "experiments.box_ablation.run.box_reference_cloud",
            "experiments.box_ablation.report.cd_input_conventions",
        ],
        ["--preset", "smoke"],
    ),
    "repair": (["experiments.repair.cli.run"], ["--preset", "smoke"]),
    "segmentation": (["experiments.segmentation.run.run_preset"], ["--preset", "smoke"]),
    "ood_classification": (
        [
            "experiments.ood_classification.run.run_ood_experiment",
            "experiments.ood_classification.report.write_report",
        ],
        ["--preset", "smoke"],
    ),
    "ood_gnn_ablation": (
        [
            "experiments.ood_gnn_ablation.run.run_gnn_ablation",
            "experiments.ood_gnn_ablation.run.node_distance_shift",
            "experiments.ood_gnn_ablation.report.write_ablation",
        ],
        ["--preset", "smoke"],
    ),
}
# flag -> the commands that have it
FLAGS = {
    "--batch-size": ("box_ablation", "repair"),
    "--iterations": ("box_ablation",),
    "--steps": ("repair",),
    "--workers": ("ood_classification", "ood_gnn_ablation"),
}


def _no_work(*args, **kwargs):
    raise AssertionError("the command started its work before checking its arguments")


def _refused(monkeypatch, capsys, name: str, argv: list[str]) -> str:
    """Run command ``name`` with ``argv``; assert exit code 2 before any work; -> stderr's
    error line."""
    work, _ = CLIS[name]
    for target in work:
        module, attr = target.rsplit(".", 1)
        monkeypatch.setattr(importlib.import_module(module), attr, _no_work)
    cli = importlib.import_module(f"experiments.{name}.cli")
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("usage:") and [x for x in lines if ": error: " in x] == lines[-1:]
    return lines[-1]  # the usage, then one line "<prog>: error: <message>"


SIZE_CASES = [
    (name, flag, value) for flag, names in FLAGS.items() for name in names for value in ("0", "-5")
]


@pytest.mark.parametrize(("name", "flag", "value"), SIZE_CASES)
def test_sizes_below_one_are_refused_before_any_work(
    monkeypatch, capsys, tmp_path, name, flag, value
):
    """`--batch-size 0`, `--iterations 0`, `--steps 0` / `--steps -5` (any size, count, step or
    iteration flag below 1): refused before any work, one-line error, exit code 2."""
    _, base = CLIS[name]
    line = _refused(monkeypatch, capsys, name, [*base, "--out", str(tmp_path), flag, value])
    assert f"error: argument {flag}: must be 1 or more, got {value}" in line


@pytest.mark.parametrize("name", sorted(CLIS))
def test_out_naming_a_file_is_refused_before_any_work(monkeypatch, capsys, tmp_path, name):
    """`--out` names a file, an unwritable folder or a path under a file: refused before any
    work, one-line error naming the path, exit code 2 (here: a file)."""
    out = tmp_path / "results.md"
    out.write_text("mine")
    _, base = CLIS[name]
    line = _refused(monkeypatch, capsys, name, [*base, "--out", str(out)])
    assert f"error: --out {out}: {out} is a file, not a folder" in line
    assert out.read_text() == "mine"


@pytest.mark.parametrize("name", sorted(CLIS))
def test_out_under_a_file_is_refused_before_any_work(monkeypatch, capsys, tmp_path, name):
    """`--out` names a file, an unwritable folder or a path under a file: refused before any
    work, one-line error naming the path, exit code 2 (here: under a file, which no one,
    root included, can write in)."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    out = blocker / "sub" / "out"
    _, base = CLIS[name]
    line = _refused(monkeypatch, capsys, name, [*base, "--out", str(out)])
    assert f"error: --out {out}: {out} lies under {blocker}, which is a file" in line


def test_unwritable_output_folder_is_reported(monkeypatch, tmp_path):
    """`--out` names a file, an unwritable folder or a path under a file: an unwritable folder
    is found by os.access and by a probe file (root passes os.access for any mode)."""
    from experiments.args import output_folder_problem

    assert output_folder_problem(str(tmp_path / "new" / "folder")) is None
    assert list(tmp_path.iterdir()) == []  # the check creates nothing, leaves no probe
    monkeypatch.setattr("os.access", lambda path, mode: False)
    assert output_folder_problem(str(tmp_path)) == f"cannot write in {tmp_path} (permission denied)"


def test_other_bad_flags_are_refused_before_any_work(monkeypatch, capsys, tmp_path):
    """`--batch-size 0`, `--iterations 0`, `--steps 0` / `--steps -5` (any size, count, step or
    iteration flag below 1): refused before any work; so are negative seeds, repeated seeds,
    an unwritable --cache, a missing --rewrite file and unknown rows."""
    out = ["--out", str(tmp_path / "out")]
    cases = [
        ("box_ablation", ["--seed", "-1"], "argument --seed: must be 0 or more, got -1"),
        ("box_ablation", ["--configs", "none", "none"], "--configs: repeated ['none']"),
        ("repair", ["--graph-layers", "-1"], "argument --graph-layers: must be 0 or more"),
        ("repair", ["--refine", "-1"], "argument --refine: must be 0 or more"),
        ("repair", ["--fine-damage", "1.5"], "--fine-damage must be in [0, 1], got 1.5"),
        ("repair", ["--extra-damage", "2"], "--extra-damage must be in [0, 1], got 2.0"),
        ("repair", ["--damaged-weight", "-1"], "--damaged-weight must be >= 0, got -1.0"),
        ("repair", ["--either-reading", "90"], "--either-reading must be in [0, 90) degrees"),
        ("repair", ["--learning-rate", "0"], "--learning-rate must be a positive number, got 0.0"),
        (
            "repair",
            ["--learning-rate", "nan"],
            "--learning-rate must be a positive number, got nan",
        ),
        (
            "repair",
            ["--either-reading", "3", "--damaged-weight", "1"],
            "--either-reading and --damaged-weight exclude each other",
        ),
        ("repair", ["--cache", str(tmp_path / "f" / "c")], f"--cache {tmp_path / 'f' / 'c'}: "),
        ("repair", ["--checkpoint", str(tmp_path / "no")], "no repair checkpoint at"),
        ("repair", ["--checkpoint", "chairs", "--models", "identity"], "it is 'identity'"),
        ("ood_classification", ["--seeds", "0", "0"], "--seeds: repeated [0]"),
        ("ood_classification", ["--seeds", "x"], "argument --seeds: 'x' is not an integer"),
        ("ood_classification", ["--rewrite", str(tmp_path / "no.json")], "no such file"),
        ("ood_gnn_ablation", ["--segmentation", "coacd"], "--segmentation: unknown ['coacd']"),
        ("ood_gnn_ablation", ["--descriptors", "esf", "vfx"], "--descriptors: unknown ['vfx']"),
        ("ood_gnn_ablation", ["--rewrite", str(tmp_path / "no.json")], "no such file"),
    ]
    (tmp_path / "f").write_text("")
    for name, argv, message in cases:
        line = _refused(monkeypatch, capsys, name, [*CLIS[name][1], *out, *argv])
        assert message in line, (name, argv, line)


def test_iterations_1_passes_validation_and_reaches_the_schedule(monkeypatch, tmp_path):
    """`--iterations 1` (valid): accepted; the run's warmup+cosine schedule is built for one
    step (a warmup longer than the run shrinks to `total_steps // 2`) and its update is finite."""
    from experiments.box_ablation import cli as box_cli
    from experiments.box_ablation import run as box_run
    from experiments.repair.presets import PRESETS as REPAIR_PRESETS

    args = box_cli.parse_args(["--preset", "smoke", "--iterations", "1", "--out", str(tmp_path)])
    losses, variants, settings = box_cli._choices(args, box_cli.PRESETS["smoke"])
    assert settings[losses[0]].iterations == 1 and variants[0].schedule == "warmup_cosine"

    class Reached(Exception):
        pass

    class TinyModel:  # the real run's calls up to the optimizer, without a PointNet to init
        def init(self, key, points, mask):
            return {"w": jnp.ones(3)}

    def spy(*args, **kwargs):
        raise Reached(train.make_optimizer(*args, **kwargs), kwargs)

    monkeypatch.setattr(box_run, "_model", lambda variant, settings: TinyModel())
    monkeypatch.setattr(box_run, "make_optimizer", spy)
    reference = box_run.box_reference_cloud(64, seed=0)
    with pytest.raises(Reached) as reached:
        box_run._train(
            reference, "none", losses[0], variants[0], settings[losses[0]],
            seed=0, workdir=None, progress=False,
        )  # fmt: skip
    optimizer, kwargs = reached.value.args
    assert kwargs["total_steps"] == 1 <= kwargs["warmup_steps"]  # the case that used to raise
    # The repair experiment's smoke preset warms up over 2 steps; --steps 1 must work too.
    repair = train.make_optimizer(
        1e-3, schedule="warmup_cosine", total_steps=1,
        warmup_steps=REPAIR_PRESETS["smoke"].warmup_steps, clip_norm=1.0,
    )  # fmt: skip
    for opt in (optimizer, repair):
        params = {"w": jnp.ones(3)}
        updates, _ = opt.update({"w": jnp.full(3, 0.5)}, opt.init(params), params)
        step = np.asarray(optax.apply_updates(params, updates)["w"]) - 1.0
        assert np.all(np.isfinite(step)) and np.all(step < 0)  # one real step downhill
