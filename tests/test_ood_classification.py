"""The OOD experiment's smoke preset end to end (writes results.json/.md and the PNG)."""

import json

import pytest

from experiments import ood_classification
from repair_jax import classify


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ood_smoke")
    report = ood_classification.main(["--preset", "smoke", "--out", str(out)])
    return out, report


def test_smoke_writes_files(smoke_run):
    out, report = smoke_run
    for name in ("results.json", "results.md", "confusion_difference.png"):
        assert (out / name).stat().st_size > 0
    data = json.loads((out / "results.json").read_text())
    assert data["preset"]["name"] == "smoke" and data["seeds"] == [0]
    md = (out / "results.md").read_text()
    assert "| esf |" in md and "graphhopper" in md and "84%" in md
    assert "graphhopper_all_paths" in md and "What was wrong with GraphHopper" in md
    assert "gap between the global SVM" in md
    assert (out / "confusion_difference.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_smoke_report_is_complete(smoke_run):
    _, report = smoke_run
    acc = report["accuracy"]
    n_test = {"id": 3 * (5 - 3), "ood": 6}
    for desc in classify.DESCRIPTORS:
        for set_name in ("id", "ood"):
            assert len(acc["global"][desc]["global_svm"][set_name]) == 1
            for m in classify.METHODS[1:]:
                (a,) = acc["gt"][desc][m][set_name]
                assert 0.0 <= a <= 1.0
                # accuracies are fractions of the test set size
                assert abs(a * n_test[set_name] - round(a * n_test[set_name])) < 1e-9
    conf = report["confusion"]["gt|esf|graphhopper|ood"]
    assert sum(map(sum, conf)) == n_test["ood"]
    assert len(acc["gt"]["pointnet"]["graph_network"]["ood"]) == 1
    share = report["path_length_share"]["gt"]["esf"]
    for set_name in ("id", "ood"):
        for c in report["classes"]:
            assert sum(share[set_name][c]) == pytest.approx(1.0, abs=1e-3)
    assert report["preset"]["kernel_max_hops"] == 1
    chosen = [s for s in report["selections"] if s["method"] == "wwl"]
    assert all(s["C"] in report["preset"]["Cs"] for s in chosen)


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset"):
        classify.make_preset("huge")
