"""The repair experiment end to end on the smoke preset: files, checkpoint, resume."""

import dataclasses
import json

import numpy as np
import pytest

from experiments.repair.cli import PRESETS
from experiments.repair.run import run
from repair_jax import train
from repair_jax.repair import inference


def test_smoke_run_writes_results_and_resumes(tmp_path):
    config = dataclasses.replace(
        PRESETS["smoke"],
        workers=1,
        models=("graph", "identity"),
        test_objects=2,
        coacd_test_objects=1,
        crease_test_objects=1,
        ood_test_objects=1,
    )
    out = tmp_path / "out"
    first = run(config, out, cache_dir=tmp_path / "cache", progress=False)
    for name in ("results.json", "results.md", "curves.png", "repairs.png"):
        assert (out / name).stat().st_size > 0, name
    graph = first["models"]["graph"]
    assert set(graph) >= {"gt", "coacd", "crease", "ood_gt"}
    assert graph["gt"]["count"] == 2 and 0.0 <= graph["gt"]["part_accuracy"] <= 1.0
    ident = first["models"]["identity"]["gt"]
    np.testing.assert_allclose(ident["cd_after"], ident["cd_before"], rtol=1e-6)
    assert "| graph | gt | 2 |" in (out / "results.md").read_text()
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
    assert "Evaluated checkpoint" in (out2 / "results.md").read_text()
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
    from experiments.repair import run as repair_experiment
    from repair_jax import segment

    cfg = PRESETS["smoke"]
    name = repair_experiment.test_set_filename
    before = {seg: name(cfg, seg, 4, ood=False) for seg in ("gt", "coacd", "crease")}
    monkeypatch.setattr(segment, "ALGORITHM_VERSION", segment.ALGORITHM_VERSION + 1)
    after = {seg: name(cfg, seg, 4, ood=False) for seg in ("gt", "coacd", "crease")}
    assert after["gt"] == before["gt"]
    assert after["coacd"] != before["coacd"] and after["crease"] != before["crease"]
    monkeypatch.undo()
    tweaked = dict(segment.CLASS_CONFIGS)
    tweaked["chair"] = dataclasses.replace(tweaked["chair"], threshold=0.07)
    monkeypatch.setattr(segment, "CLASS_CONFIGS", tweaked)
    assert name(cfg, "coacd", 4, ood=False) != before["coacd"]
    assert name(cfg, "gt", 4, ood=False) == before["gt"]
