"""The repair experiment end to end on the smoke preset: files, checkpoint, resume."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

from experiments.repair import data as repair_data
from experiments.repair import run as repair_run
from experiments.repair.presets import PRESETS
from experiments.repair.run import run
from repair_jax import metrics, repair, train
from repair_jax.repair import inference


def _md_row(md: str, model: str, test: str) -> list[str]:
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[:2] == [model, test]:
            return cells
    raise AssertionError(f"no row {model} / {test}")


@pytest.mark.slow
def test_smoke_run_writes_results_and_resumes(tmp_path):
    config = dataclasses.replace(
        PRESETS["smoke"],
        workers=1,
        models=("graph", "identity"),
        test_objects=2,
        coacd_test_objects=1,
        crease_test_objects=1,
        ood_test_objects=1,
        refine=0,  # one model pass: the reference below predicts once (predict_poses)
    )
    out = tmp_path / "out"
    first = run(config, out, cache_dir=tmp_path / "cache", progress=False)
    for name in ("results.json", "results.md", "curves.png", "repairs.png"):
        assert (out / name).stat().st_size > 0, name
    graph = first["models"]["graph"]
    assert set(graph) >= {"gt", "coacd", "crease", "ood_gt"}
    assert graph["gt"]["count"] == 2
    # Independent reference: the metrics of every test object, unjitted and one at a time, with
    # the exported checkpoint's poses, averaged by hand.
    tests = repair_data.test_set(
        config, "gt", 2, ood=False, cache_dir=tmp_path / "cache", progress=False
    )
    rep0 = inference.Repairer.from_pretrained(out / "checkpoint_graph")
    t, q = rep0.predict_poses(tests)
    per_object = [
        metrics.repair_metrics(
            *(f[i] for f in tests[:3]), tests.part_mask[i], tests.centers[i], t[i], q[i]
        )
        for i in range(2)
    ]
    for key in ("cd_after", "part_accuracy", "moved_success"):
        ref = np.mean([float(m[key]) for m in per_object])
        np.testing.assert_allclose(graph["gt"][key], ref, rtol=1e-5, atol=1e-7)
    ident = first["models"]["identity"]["gt"]
    np.testing.assert_allclose(ident["cd_after"], ident["cd_before"], rtol=1e-6)
    row = _md_row((out / "results.md").read_text(), "graph", "gt")
    assert int(row[2]) == 2
    assert float(row[4]) == pytest.approx(graph["gt"]["cd_after"], abs=5e-5)  # printed {:.4f}
    # The one-motion row of the main model: never more displacement on intact parts.
    one = first["models"]["graph_one"]["gt"]
    assert one["untouched_displacement"] <= graph["gt"]["untouched_displacement"] + 1e-7
    # The exported checkpoint loads and predicts.
    rep = inference.Repairer.from_pretrained(out / "checkpoint_graph")
    assert rep.budgets == config.budgets
    # A second run resumes from the finished checkpoint: no new training, same numbers.
    again = run(config, out, cache_dir=tmp_path / "cache", progress=False)
    assert again["models"]["graph"]["gt"] == graph["gt"]
    # Its training time is the training loop's, read from the log (not the instant resumed
    # call, and not wall time of the first call, which also includes compiling).
    log = [
        json.loads(line)
        for line in (out / "train_graph" / "metrics.jsonl").read_text().splitlines()
    ]
    assert again["models"]["graph"]["train_seconds"] >= train.training_seconds(log) > 0
    steps = [
        json.loads(line)["step"]
        for line in (out / "train_graph" / "metrics.jsonl").read_text().splitlines()
    ]
    assert max(steps) == config.steps
    # Evaluating the exported checkpoint (no training) reproduces the trained run's metrics.
    out2 = tmp_path / "eval"
    ev = run(
        config,
        out2,
        cache_dir=tmp_path / "cache",
        progress=False,
        checkpoint=out / "checkpoint_graph",
    )
    assert ev["models"]["graph"]["gt"] == graph["gt"]
    assert ev["models"]["graph_one"]["gt"] == one
    assert not (out2 / "train_graph").exists()
    assert ev["checkpoint"] == str(out / "checkpoint_graph")
    other = dataclasses.replace(config, points_per_part=config.points_per_part * 2)
    with pytest.raises(ValueError, match="budgets"):
        run(
            other,
            tmp_path / "bad",
            cache_dir=tmp_path / "cache",
            progress=False,
            checkpoint=out / "checkpoint_graph",
        )


def test_test_set_cache_key_tracks_segmentation(monkeypatch):
    """A cached CoACD test set built by other segmentation settings or code must not be reused
    (it once was: the chairs CoACD test set of an earlier session predated the current merge
    rules); gt test sets do not depend on them."""
    from repair_jax import segment

    cfg = PRESETS["smoke"]
    name = repair_data.test_set_filename
    before = {seg: name(cfg, seg, 4, ood=False) for seg in ("gt", "coacd", "crease")}
    monkeypatch.setattr(segment, "ALGORITHM_VERSION", segment.ALGORITHM_VERSION + 1)
    after = {seg: name(cfg, seg, 4, ood=False) for seg in ("gt", "coacd", "crease")}
    assert after["gt"] == before["gt"]
    assert after["coacd"] != before["coacd"] and after["crease"] != before["crease"]
    monkeypatch.undo()
    # Other CoACD settings for chairs (patched where the key reads them: segment.config_for).
    original = segment.config_for

    def tweaked(label):
        config = original(label)
        return dataclasses.replace(config, threshold=0.07) if label == "chair" else config

    monkeypatch.setattr(segment, "config_for", tweaked)
    assert name(cfg, "coacd", 4, ood=False) != before["coacd"]
    assert name(cfg, "gt", 4, ood=False) == before["gt"]


def test_test_set_names_are_unchanged_by_the_budgets_refactor(monkeypatch):
    """Names measured with the code before ``Budgets`` had ``merge_excess``: caches stay valid."""
    cfg = PRESETS["smoke"]
    assert (
        repair_data.test_set_filename(cfg, "gt", 4, ood=False)
        == "repair-test-chairs-gt-14b88a18bdcb9267.npz"
    )
    assert (
        repair_data.test_set_filename(cfg, "gt", 4, ood=True)
        == "repair-test-chairs-gt-01543352d0d5d4c2.npz"
    )
    mugs = dataclasses.replace(PRESETS["default"], split="mugs")
    # Measured at segmentation ALGORITHM_VERSION 2; a newer segmentation must change the name
    # (its cached segments are stale), and nothing else may.
    current = repair_data.test_set_filename(mugs, "coacd", 4, ood=False)
    monkeypatch.setattr(repair_data.segment_lib, "ALGORITHM_VERSION", 2)
    assert (
        repair_data.test_set_filename(mugs, "coacd", 4, ood=False)
        == "repair-test-mugs-coacd-381c38ff880098da.npz"
    )
    monkeypatch.undo()
    if repair_data.segment_lib.ALGORITHM_VERSION != 2:
        assert current != "repair-test-mugs-coacd-381c38ff880098da.npz"


@pytest.mark.slow
def test_anyframe_finetune_starts_from_the_checkpoint_and_adds_rows(tmp_path):
    """A fine-tune from an exported checkpoint, trained in the bounding-box frame with redundant
    parts, reports the any-frame and SO(3) rows; a checkpoint of another model is refused."""
    base = dataclasses.replace(
        PRESETS["smoke"],
        workers=1,
        models=("graph",),
        test_objects=2,
        coacd_test_objects=0,
        crease_test_objects=0,
        ood_test_objects=1,
        steps=2,
        refine=1,  # every row refined once (the rows' path through refined_predictor)
        one_motion="relative",  # every row's poses through relative_to_rest
    )
    first = tmp_path / "first"
    run(base, first, cache_dir=tmp_path / "cache", progress=False)
    tuned = dataclasses.replace(
        base,
        init_checkpoint=str(first / "checkpoint_graph"),
        frame_jitter_deg=90.0,
        yaw_hypotheses=2,
        ood_train_objects=2,
        learning_rate=0.0,  # no update: the fine-tune's model is the checkpoint's
        snap=True,  # the any-frame rows through predict_any_frame(snap=True)
    )
    res = run(tuned, tmp_path / "tuned", cache_dir=tmp_path / "cache", progress=False)
    graph = res["models"]["graph"]
    assert {"gt_anyframe", "ood_gt_anyframe", "gt_so3"} <= set(graph)
    assert graph["gt_anyframe"]["count"] == 2 and graph["gt_so3"]["count"] == 2
    assert res["config"]["snap"] is True
    assert "minimum-area" in (tmp_path / "tuned" / "results.md").read_text()
    # Each checkpoint records the inference choices its run evaluated it with, and a Repairer of
    # it repairs that way: the first run's default snap (False), the fine-tune's given True.
    for folder, snap in (("first", False), ("tuned", True)):
        ckpt = tmp_path / folder / "checkpoint_graph"
        recorded = json.loads((ckpt / "config.json").read_text())["inference"]
        assert recorded == {
            "refine": 1,
            "snap": snap,
            "score": "motion",
            "facing_prior": "none",
            "one_motion": "relative",
        }
        rep = inference.Repairer.from_pretrained(ckpt)
        assert (rep.refine, rep.snap, rep.facing_prior, rep.one_motion) == (
            1,
            snap,
            "none",
            "relative",
        )
    assert "relative to the common motion" in (tmp_path / "tuned" / "results.md").read_text()
    # learning rate 0: the fine-tune starts from (and keeps) the first run's parameters
    assert graph["gt"] == first_metrics(first)
    # No known up axis (row gt_so3): relative to the rest unless "own" is given, whatever the
    # checkpoint records, as Repairer(frame="so3"); here a copy recording "own".
    assert res["so3_one_motion"] == "relative"
    own_ckpt = tmp_path / "own_ckpt"
    shutil.copytree(tmp_path / "tuned" / "checkpoint_graph", own_ckpt)
    cfg_json = json.loads((own_ckpt / "config.json").read_text())
    cfg_json["inference"]["one_motion"] = "own"
    (own_ckpt / "config.json").write_text(json.dumps(cfg_json))
    evals = {}
    for given in (None, "own"):
        cfg = dataclasses.replace(tuned, init_checkpoint=None, one_motion=given)
        out = tmp_path / f"eval_{given}"
        evals[given] = run(
            cfg, out, cache_dir=tmp_path / "cache", progress=False, checkpoint=own_ckpt
        )
        evals[given]["md"] = (out / "results.md").read_text()
    assert [evals[g]["so3_one_motion"] for g in (None, "own")] == ["relative", "own"]
    assert evals[None]["config"]["one_motion"] == "own"  # the other rows: the checkpoint's
    rows = [evals[g]["models"]["graph"] for g in (None, "own")]
    assert rows[0]["gt_anyframe"] == rows[1]["gt_anyframe"]
    assert rows[0]["gt_so3"]["cd_after"] != rows[1]["gt_so3"]["cd_after"]
    line = "Row `gt_so3` (no known up axis) relative"
    assert line in evals[None]["md"] and line not in evals["own"]["md"]
    assert all("Row `gt_so3`: up hypotheses `hull+pca`" in e["md"] for e in evals.values())
    wider = dataclasses.replace(tuned, feature_dim=base.feature_dim * 2)
    with pytest.raises(ValueError, match="init_checkpoint"):
        run(wider, tmp_path / "bad", cache_dir=tmp_path / "cache", progress=False)


def first_metrics(out):
    return json.loads((out / "results.json").read_text())["models"]["graph"]["gt"]


def test_refine_flag_reaches_the_config(monkeypatch, tmp_path):
    """``--refine N`` sets the evaluation's refinement passes; without it the config leaves
    them to ``run``, which resolves them as ``Repairer`` does."""
    from experiments.repair import cli

    seen = []
    monkeypatch.setattr(cli, "run", lambda config, *a, **k: seen.append(config) or {})
    (tmp_path / "results.md").write_text("")  # main prints it after the run
    for argv, want in (([], None), (["--refine", "0"], 0), (["--refine", "2"], 2)):
        cli.main(["--preset", "smoke", "--out", str(tmp_path), *argv])
        assert seen[-1].refine == want
    assert PRESETS["default"].refine is None


def test_training_flags_reach_the_config(monkeypatch, tmp_path):
    """``--damaged-weight W``, ``--extra-damage P`` and ``--either-reading DEG`` set the
    training's loss weight, extra damage and readings; without them the preset's values (0, 0.5
    and 0) stay; ``--part-budget K`` and
    ``--graph-aggregate max`` reach the model spec (and a run without them writes the spec it
    always wrote); ``--learning-rate`` the training's rate."""
    from experiments.repair import cli

    seen = []
    monkeypatch.setattr(cli, "run", lambda config, *a, **k: seen.append(config) or {})
    (tmp_path / "results.md").write_text("")
    for argv, want in (
        ([], (0.0, 0.5, 0.0)),
        (["--damaged-weight", "3", "--extra-damage", "0.15"], (3.0, 0.15, 0.0)),
        (["--either-reading", "3"], (0.0, 0.5, 3.0)),
    ):
        cli.main(["--preset", "smoke", "--out", str(tmp_path), *argv])
        c = seen[-1]
        assert (c.damaged_weight, c.extra_damage, c.either_reading_deg) == want
    cli.main(["--preset", "smoke", "--out", str(tmp_path), "--part-budget", "24"])
    assert repair_run.model_spec(seen[-1], "graph")["kwargs"]["part_budget"] == 24
    assert "part_budget" not in repair_run.model_spec(seen[0], "graph")["kwargs"]  # as before
    cli.main(["--preset", "smoke", "--out", str(tmp_path), "--graph-aggregate", "max"])
    assert repair_run.model_spec(seen[-1], "graph")["kwargs"]["aggregate"] == "max"
    assert "aggregate" not in repair_run.model_spec(seen[0], "graph")["kwargs"]
    cli.main(["--preset", "smoke", "--out", str(tmp_path), "--points-per-part", "16"])
    assert seen[-1].budgets.points_per_part == 16  # training, test sets and the checkpoint
    assert seen[0].points_per_part == PRESETS["smoke"].points_per_part
    cli.main(["--preset", "smoke", "--out", str(tmp_path), "--coacd-train-objects", "8"])
    assert (seen[-1].coacd_train_objects, seen[0].coacd_train_objects) == (8, 0)
    cli.main(["--preset", "smoke", "--out", str(tmp_path), "--learning-rate", "1.5e-4"])
    assert (seen[-1].learning_rate, seen[0].learning_rate) == (
        1.5e-4,
        PRESETS["smoke"].learning_rate,
    )


def test_snap_flag_reaches_the_config(monkeypatch, tmp_path):
    """``--snap`` / ``--no-snap`` set the any-frame rows' snapping; without either the config
    leaves it to ``run`` (the checkpoint's ``inference.snap``, as ``Repairer``)."""
    from experiments.repair import cli

    seen = []
    monkeypatch.setattr(cli, "run", lambda config, *a, **k: seen.append(config) or {})
    (tmp_path / "results.md").write_text("")
    for argv, want in (([], None), (["--snap"], True), (["--no-snap"], False)):
        cli.main(["--preset", "smoke", "--out", str(tmp_path), *argv])
        assert seen[-1].snap is want
    assert PRESETS["default"].snap is None


def test_base_stage_is_the_default_training_then_the_finetune_starts_from_it(monkeypatch, tmp_path):
    """``base_steps`` with no init checkpoint: the main model first trains as the default preset
    trains it (its objects, frame and schedule), and the fine-tune starts from those parameters;
    with an init checkpoint, or for a baseline, there is no base stage."""
    calls = []

    def fake_train(config, kind, arrays, workdir, *, init_params=None, **kwargs):
        calls.append((config, kind, workdir.name, arrays, init_params))
        return "model", f"params of {workdir.name}", [{"kind": "train", "step": 1, "time_s": 2.0}]

    monkeypatch.setattr(repair_run, "train_model", fake_train)
    monkeypatch.setattr(
        repair_run,
        "training_arrays",
        lambda config, *a, **k: f"arrays {config.variety} {config.ood_train_objects}",
    )
    gt = repair.RepairBatch(*[np.zeros((20, 1))] * 6)
    config = PRESETS["anyframe"]

    def obtain(config, kind="graph"):
        calls.clear()
        args = (None, "fine-tune arrays", {"gt": gt}, tmp_path, False, tmp_path)
        return repair_run._obtain_model(config, kind, *args)

    _, params, histories, seconds = obtain(config)
    (base, _, base_dir, base_arrays, base_init), (fine, _, fine_dir, fine_arrays, init) = calls
    assert (base_dir, base_arrays, base_init) == ("train_graph_base", "arrays base 0", None)
    assert (fine_dir, fine_arrays, init) == (
        "train_graph",
        "fine-tune arrays",
        "params of train_graph_base",
    )
    assert fine is config and params == "params of train_graph"
    assert set(histories) == {"graph_base", "graph"} and seconds >= 4.0
    # the base stage is the default preset's training (the evaluation settings aside)
    plain = PRESETS["default"]
    assert base.steps == config.base_steps == plain.steps
    evaluation = dict(models=plain.models, yaw_hypotheses=plain.yaw_hypotheses)
    assert dataclasses.replace(base, **evaluation) == plain
    from_checkpoint = repair_run.resolve_base_steps(
        dataclasses.replace(config, init_checkpoint="chairs")
    )
    for other in (from_checkpoint, config):
        kind = "global" if other is config else "graph"
        obtain(other, kind)
        assert [c[2] for c in calls] == [f"train_{kind}"]
    obtain(dataclasses.replace(config, base_steps=0))
    assert [c[2] for c in calls] == ["train_graph"]
    # the fine-tune's own training flags stay out of the base stage
    weighted = dataclasses.replace(
        config, damaged_weight=3.0, extra_damage=0.15, coacd_train_objects=4
    )
    obtain(
        dataclasses.replace(
            weighted, damaged_weight=0.0, either_reading_deg=3.0, train_meshes=str(tmp_path)
        )
    )
    (base, *_), (fine, *_) = calls
    assert dataclasses.replace(base, **evaluation) == plain
    assert (fine.either_reading_deg, fine.train_meshes) == (3.0, str(tmp_path))
    obtain(weighted)
    (base, *_), (fine, *_) = calls
    assert dataclasses.replace(base, **evaluation) == plain and fine is weighted


def test_training_arrays_append_coacd_segmented_objects(tmp_path):
    """``coacd_train_objects`` appends that many other objects, segmented by CoACD, after the
    plain ones: the same arrays as their own CoACD dataset, and segments that are not the parts."""
    from repair_jax.data import datasets

    config = dataclasses.replace(
        PRESETS["smoke"], split="chairs", workers=1, train_objects=1, coacd_train_objects=2
    )
    arrays = repair_data.training_arrays(config, tmp_path, progress=False)
    plain = repair_data.training_arrays(
        dataclasses.replace(config, coacd_train_objects=0), tmp_path, progress=False
    )
    b = dataclasses.replace(config.budgets, adjacency="full")
    folder = datasets.build_dataset(
        "chairs", 2, config.seed + 4000, "coacd", b, cache_dir=tmp_path, workers=1, progress=False
    )
    coacd = datasets.load_dataset(folder)._asdict() | datasets.load_dataset_extras(folder)
    assert set(arrays) == set(coacd)
    for key, value in arrays.items():
        np.testing.assert_array_equal(value[:1], plain[key], err_msg=key)
        np.testing.assert_array_equal(value[1:], coacd[key], err_msg=key)
    assert not np.array_equal(coacd["cloud_seg_ids"], coacd["cloud_gt_ids"])
    from experiments.repair import report

    assert "and 2 segmented by CoACD" in report._training_words(config.to_json())
    assert "CoACD" not in report._training_words(PRESETS["smoke"].to_json())


def test_results_name_the_base_stage_only_where_one_ran():
    from experiments.repair import report

    cfg = PRESETS["anyframe"].to_json()
    assert report._training_words(cfg).startswith(
        "Training: 4000 steps as the default preset trains, then a fine-tune of 1500 steps"
    )
    tuned = repair_run.resolve_base_steps(
        dataclasses.replace(PRESETS["anyframe"], init_checkpoint="chairs")
    )
    for other in (tuned.to_json(), {**cfg, "base_steps": 0}):
        assert report._training_words(other).startswith("Training: 1500 steps x batch 16")


def test_a_finetune_may_pack_where_its_checkpoint_did_not():
    """``--init-checkpoint`` checks the model's architecture: ``part_budget`` (how the model runs)
    may differ from the checkpoint's, a width or the graph aggregation may not (the shipped
    ``mugs`` takes the max over neighbours)."""
    config = dataclasses.replace(PRESETS["anyframe"], split="mugs", graph_aggregate="max")
    spec = repair_run.model_spec(dataclasses.replace(config, part_budget=64), "graph")
    params = repair_run._init_params("mugs", spec)
    assert jax.tree.leaves(params)
    wider = repair_run.model_spec(dataclasses.replace(config, feature_dim=128), "graph")
    mean = repair_run.model_spec(dataclasses.replace(config, graph_aggregate="mean"), "graph")
    for other in (wider, mean):
        with pytest.raises(ValueError, match="is not the config's model"):
            repair_run._init_params("mugs", other)


def test_facing_prior_flag_reaches_the_config(monkeypatch, tmp_path):
    """``--facing-prior`` sets the any-frame rows' prior; without it the config leaves it to
    ``run`` (the checkpoint's ``inference.facing_prior``, as ``Repairer``)."""
    from experiments.repair import cli

    seen = []
    monkeypatch.setattr(cli, "run", lambda config, *a, **k: seen.append(config) or {})
    (tmp_path / "results.md").write_text("")
    for argv, want in (
        ([], None),
        (["--facing-prior", "top"], "top"),
        (["--facing-prior", "none"], "none"),
    ):
        cli.main(["--preset", "smoke", "--out", str(tmp_path), *argv])
        assert seen[-1].facing_prior == want


def test_one_motion_flag_reaches_the_config(monkeypatch, tmp_path):
    """``--one-motion`` sets the main model's choice; without it the config leaves it to
    ``run`` (the checkpoint's ``inference.one_motion``); another word is refused."""
    from experiments.repair import cli

    seen = []
    monkeypatch.setattr(cli, "run", lambda config, *a, **k: seen.append(config) or {})
    (tmp_path / "results.md").write_text("")
    for argv, want in (([], None), (["--one-motion", "relative"], "relative")):
        cli.main(["--preset", "smoke", "--out", str(tmp_path), *argv])
        assert seen[-1].one_motion == want
    with pytest.raises(SystemExit):
        cli.main(["--preset", "smoke", "--out", str(tmp_path), "--one-motion", "rest"])
