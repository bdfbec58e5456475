"""The box ablation's validation selection (experiments.box_ablation.select), the ``seed`` preset
and the Table 6.7 summary: fake eval histories with a known answer, and one tiny real run."""

import dataclasses
import types

import jax.numpy as jnp
import numpy as np
import pytest

from experiments.box_ablation import cli, presets, report, select
from experiments.box_ablation import run as box


def _history(cds: list[float], every: int = 100) -> list[dict]:
    """Validation rows at steps every, 2 every, ...; ``test_cd`` is a decoy (another set)."""
    test = [0.5] * (len(cds) - 1) + [0.01]  # the test set would choose the last one
    return [
        {"step": every * (i + 1), "kind": "eval", "cd": c, "test_cd": t}
        for i, (c, t) in enumerate(zip(cds, test, strict=True))
    ]


def test_eval_steps_are_where_fit_evaluates():
    assert select.eval_steps(1000, 250) == [250, 500, 750, 1000]
    assert select.eval_steps(1100, 250) == [250, 500, 750, 1000, 1100]  # and at the end
    assert select.eval_steps(100, 250) == [100]
    assert select.window_steps(1100, 250, 2) == (1000, 1100)
    assert select.window_steps(500, 250, 5) == (250, 500)
    with pytest.raises(ValueError, match="last"):
        select.window_steps(500, 250, 0)


def test_choose_takes_the_best_validation_row_of_the_window_only():
    # Global best (0.01) at step 200 is outside the last 3 evaluations; the window's best
    # validation CD is 0.3 at step 900; the decoy test column would pick step 1000.
    cds = [0.9, 0.01, 0.8, 0.7, 0.6, 0.55, 0.5, 0.5, 0.3, 0.4]
    evals = _history(cds)
    window = select.window_steps(1000, 100, 3)
    assert window == (800, 900, 1000)
    assert select.choose(evals, window)["step"] == 900
    assert select.choose(evals, window, key="test_cd")["step"] == 1000  # the decoy disagrees
    assert select.choose(evals, select.window_steps(1000, 100, 10))["step"] == 200
    # Ties go to the earliest row (as the selector keeps the first).
    assert select.choose(_history([0.5, 0.2, 0.2]), (200, 300))["step"] == 200
    with pytest.raises(ValueError, match="no evaluation"):
        select.choose(evals, (1100,))


def _states(cds):
    """Fake train states: params at step s hold the value s (as a JAX array)."""
    return [
        types.SimpleNamespace(
            step=jnp.asarray(100 * (i + 1)), params={"w": jnp.full(3, 100.0 * (i + 1))}
        )
        for i in range(len(cds))
    ]


def test_selector_keeps_a_copy_of_the_chosen_params_and_survives_a_resume(tmp_path):
    cds = [0.9, 0.01, 0.8, 0.7, 0.6, 0.55, 0.5, 0.5, 0.3, 0.4]
    rows = iter(_history(cds))
    window = select.window_steps(1000, 100, 3)
    selector = select.ValidationSelector(window, workdir=str(tmp_path))
    eval_fn = selector.wrap(lambda state: {k: v for k, v in next(rows).items() if k != "step"})
    history = []
    for state in _states(cds):
        history.append({"step": int(state.step), **eval_fn(state)})
        state.params["w"].delete()  # as the donating train step does to the state's buffers
    np.testing.assert_array_equal(selector.params_for(history)["w"], 900.0)
    assert selector.row["step"] == 900 and selector.row["cd"] == 0.3
    # A resumed run (new process) reads the choice back from the workdir.
    resumed = select.ValidationSelector(window, workdir=str(tmp_path))
    assert resumed.row == selector.row
    np.testing.assert_array_equal(resumed.params_for(history)["w"], 900.0)
    # A kept choice that the history contradicts is an error, not a silent wrong row.
    with pytest.raises(RuntimeError, match="chooses step 900"):
        select.ValidationSelector(window).params_for(history)


@pytest.mark.slow
def test_run_box_scores_the_params_chosen_on_the_validation_curves(tmp_path):
    settings = dataclasses.replace(
        presets.SMOKE.chamfer, iterations=6, curve_every=2, select_last=2
    )
    ref = box.box_reference_cloud(1024, seed=0)
    r = box.run_box(ref, "rotation", "chamfer", box.FAITHFUL, settings, progress=False)
    curves = {c["step"]: c for c in r["curves"]}
    assert sorted(curves) == [2, 4, 6]
    best = min((4, 6), key=lambda s: curves[s]["cd"])  # by hand: validation rows, last two
    assert r["selected"]["step"] == best
    assert r["selected"]["validation"]["cd"] == curves[best]["cd"]
    assert "ratio" in curves[best] and "rot_err_deg" in curves[best]
    np.testing.assert_allclose(
        curves[best]["ratio"] * curves[6]["cd"], curves[6]["ratio"] * curves[best]["cd"]
    )
    # The final params are step 6's: the selected scores equal them exactly iff it chose 6.
    assert (r["selected"]["summary"] == r["summary"]) == (best == 6)


def test_seed_preset_is_the_faithful_row_at_per_configuration_budgets():
    seed = presets.SEED
    assert presets.PRESETS["seed"] == presets.seed()
    assert seed.variants == ("faithful",) and set(seed.losses) == {"chamfer", "emd"}
    assert box.FAITHFUL.schedule == "constant" and box.FAITHFUL.rotation == "quat"
    for loss in ("chamfer", "emd"):
        s = getattr(seed, loss)
        assert s.feature_dim == 1024 and s.learning_rate == 1e-3 and s.select_last >= 1
        assert s.curve_examples >= 64
    budgets = dict(seed.config_iterations)
    assert set(budgets) == set(box.CONFIGS)
    args = cli.parse_args(["--preset", "seed"])
    _, _, settings = cli._choices(args, seed)
    for config, steps in budgets.items():
        assert cli._run_settings(args, seed, settings, "emd", config).iterations == steps
    # --iterations sets every run's steps.
    args = cli.parse_args(["--preset", "seed", "--iterations", "7"])
    _, _, settings = cli._choices(args, seed)
    assert cli._run_settings(args, seed, settings, "chamfer", "rotation").iterations == 7
    # The other presets have no per-configuration budgets.
    assert presets.DEFAULT.iterations("chamfer", "rotation") == presets.DEFAULT.chamfer.iterations


def _summary(cd_recon, cd_input):
    return {
        "cd_recon": cd_recon,
        "cd_input": cd_input,
        "ratio": cd_recon / cd_input if cd_input else float("nan"),
    }


def test_table_6_7_lines_put_each_run_in_its_cell():
    runs = [
        {"loss": "emd", "variant": "faithful", "config": "none", "summary": _summary(0.0012, 0.0)},
        {
            "loss": "emd",
            "variant": "faithful",
            "config": "rotation",
            "summary": _summary(0.004, 0.05),
            "selected": {"step": 750, "summary": _summary(0.002, 0.05)},
        },
    ]
    lines = report.table_6_7_lines({"runs": runs})
    assert "rotation (seed 8.4%)" in lines[0] and "none: CD recon (seed 0.0024)" in lines[0]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    assert rows == [
        ["emd", "faithful", "0.00120", "-", "8.00%", "-"],
        ["emd", "faithful, val-selected", "-", "-", "4.00%", "-"],
    ]


def test_budget_rows_read_every_shorter_budget_off_one_long_curve():
    from experiments.box_ablation import curves

    # Validation CDs every 250 steps to 2000; under a constant learning rate the budget-B run
    # is this run's prefix, so its final row is the row at B and its choice the window's best.
    cds = [0.9, 0.8, 0.1, 0.7, 0.6, 0.65, 0.2, 0.5]
    run = {"settings": {"curve_every": 250}, "evals": _history(cds, every=250)}
    rows = {
        r["budget"]: r
        for r in curves.budget_rows(run, last=3, budgets=(500, 1000, 1500, 2000, 2500))
    }
    assert sorted(rows) == [500, 1000, 1500, 2000]  # 2500 not reached
    assert rows[1000]["final"]["cd"] == 0.7 and rows[1000]["chosen"]["step"] == 750
    assert rows[1500]["chosen"]["step"] == 1250  # 750 (0.1) has left the window of the last 3
    assert rows[2000]["chosen"]["step"] == 1750
