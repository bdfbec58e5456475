"""experiments.segmentation: scores against independent recomputations, the Markdown table,
the presets and (slow) the command line end to end."""

import json

import numpy as np
import pytest

from experiments.segmentation import cli, presets, report, run
from repair_jax import segment
from repair_jax.data import sampling, shapes


def _ari_reference(true, pred):
    """ARI from its definition over all point pairs (O(N^2), independent of the contingency
    table of ``segment.adjusted_rand_index``)."""
    true, pred = np.asarray(true), np.asarray(pred)
    iu = np.triu_indices(len(true), 1)
    same_t = (true[:, None] == true[None, :])[iu]
    same_p = (pred[:, None] == pred[None, :])[iu]
    index = float(np.sum(same_t & same_p))
    a, b, total = float(same_t.sum()), float(same_p.sum()), float(len(same_t))
    expected = a * b / total
    return (index - expected) / ((a + b) / 2 - expected)


def test_evaluate_segmentation_matches_a_direct_recomputation():
    res = run.evaluate_segmentation(["table"], 2, 0, num_points=256, configs={"r": "crease"})
    objs = shapes.generate_many("table", 2, 0)
    aris, k_gt, k_pred = [], [], []
    for i, obj in enumerate(objs):
        pts, gt = sampling.sample_surface_points(obj, 256, i)
        ids = segment.segment_crease(obj, pts)
        aris.append(_ari_reference(gt, ids))
        k_gt.append(len(np.unique(gt)))
        k_pred.append(len(np.unique(ids)))
    r = res["r"]["table"]
    assert r["ari_mean"] == pytest.approx(np.mean(aris), abs=1e-12)
    assert r["ari_min"] == pytest.approx(np.min(aris), abs=1e-12)
    assert r["parts_gt"] == np.mean(k_gt) and r["parts_pred"] == np.mean(k_pred)
    assert r["abs_part_error"] == np.mean(np.abs(np.subtract(k_pred, k_gt)))
    with pytest.raises(ValueError, match="a config must be"):
        run.evaluate_segmentation(["table"], 1, 0, configs={"x": "acd"})
    assert run.DEFAULT_COMPARISON == {"coacd-tuned": None, "recommended": "auto"}


def test_method_and_config_of_each_spec():
    crease = segment.CreaseConfig(sheet_ratio=2.0)
    assert run._method_and_config(None) == ("coacd", None)
    assert run._method_and_config(run.BASELINE_CONFIG) == ("coacd", run.BASELINE_CONFIG)
    assert run._method_and_config(crease) == ("crease", crease)
    assert run._method_and_config("auto") == ("auto", None)


def test_segmentation_table_rows_carry_the_numbers():
    results = {
        "a": {
            "chair": dict(
                ari_mean=0.91234,
                ari_min=0.5,
                parts_gt=8.25,
                parts_pred=7.0,
                abs_part_error=1.25,
                seconds_per_object=0.126,
            )
        },
        "b": {
            "mug": dict(
                ari_mean=-0.1,
                ari_min=-0.2,
                parts_gt=2.0,
                parts_pred=3.0,
                abs_part_error=1.0,
                seconds_per_object=2.0,
            )
        },
    }
    lines = report.segmentation_table(results).splitlines()
    assert len(lines) == 4
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    assert rows[0][:2] == ["a", "chair"] and rows[1][:2] == ["b", "mug"]
    np.testing.assert_allclose(
        [float(c) for c in rows[0][2:]], [0.912, 0.5, 8.2, 7.0, 1.2, 0.13], atol=1e-12
    )
    np.testing.assert_allclose(
        [float(c) for c in rows[1][2:]], [-0.1, -0.2, 2.0, 3.0, 1.0, 2.0], atol=1e-12
    )


def test_presets_and_their_documented_commands():
    assert set(presets.PRESETS) == {"smoke", "default"}
    assert presets.smoke() == presets.SMOKE and presets.SMOKE.count == 2
    assert presets.DEFAULT.count == 20 and presets.DEFAULT.seed == 1000
    for name, fn in presets.PRESETS.items():
        assert f"python -m experiments.segmentation --preset {name}" in fn.__doc__


@pytest.mark.slow
def test_cli_smoke_writes_json_and_markdown_that_agree(tmp_path):
    payload = cli.main(["--preset", "smoke", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["results"] == payload["results"]
    assert set(saved["results"]) == {"coacd-tuned", "recommended"}
    assert saved["preset"] == {"count": 2, "num_points": 2048, "seed": 1000, "tuning_seed": 0}
    md = (tmp_path / "results.md").read_text()
    assert report.segmentation_table(payload["results"]) in md  # (the JSON has sorted keys)
    assert report.segmentation_table(payload["results_tuning_objects"]) in md
    # Same numbers as evaluating the recommended backend directly on the tuning objects.
    direct = run.evaluate_segmentation(shapes.CLASSES, 2, 0, configs={"recommended": "auto"})
    for label in shapes.CLASSES:
        got, want = (
            saved["results_tuning_objects"]["recommended"][label],
            direct["recommended"][label],
        )
        for key in ("ari_mean", "ari_min", "parts_gt", "parts_pred", "abs_part_error"):
            assert got[key] == pytest.approx(want[key], abs=1e-12)
