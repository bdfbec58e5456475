"""The OOD experiment's smoke preset end to end (writes results.json/.md and the PNG)."""

import json

import numpy as np
import pytest

from experiments.ood_classification import cli as ood_classification
from experiments.ood_classification import run as ood_experiment
from repair_jax import classify


@pytest.fixture(scope="module")
def smoke_cache(tmp_path_factory):
    """A preparation cache shared by the smoke runs of this module (prepared once)."""
    return str(tmp_path_factory.mktemp("ood_cache"))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, smoke_cache):
    out = tmp_path_factory.mktemp("ood_smoke")
    report = ood_classification.main(
        ["--preset", "smoke", "--out", str(out), "--cache", smoke_cache]
    )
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
            for m in ood_experiment.METHODS[1:]:
                (a,) = acc["gt"][desc][m][set_name]
                assert 0.0 <= a <= 1.0
                # accuracies are fractions of the test set size
                assert abs(a * n_test[set_name] - round(a * n_test[set_name])) < 1e-9
    conf = report["confusion"]["gt|esf|graphhopper|ood"]
    assert sum(map(sum, conf)) == n_test["ood"]
    assert len(acc["gt"]["pointnet"]["graph_network"]["ood"]) == 1
    # The placement-aware row has the kernels and the network, not the global/all-paths columns.
    placed = acc["gt"]["vfh+place"]
    assert set(placed) == {"graphhopper", "shortest_path", "wwl", "graph_network"}
    assert "vfh+place" not in acc["global"]
    share = report["path_length_share"]["gt"]["esf"]
    for set_name in ("id", "ood"):
        for c in report["classes"]:
            assert sum(share[set_name][c]) == pytest.approx(1.0, abs=1e-3)
    assert report["preset"]["kernel_max_hops"] == 1
    chosen = [s for s in report["selections"] if s["method"] == "wwl"]
    assert all(s["C"] in report["preset"]["Cs"] for s in chosen)


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset"):
        ood_experiment.make_preset("huge")


def test_part_placement_tells_a_seat_from_a_table_top():
    from repair_jax.data import shapes

    settings = classify.PrepareSettings(num_points=1024, part_points=64, segmentations=("gt",))
    chair = classify.prepare_object(shapes.generate("chair", 0), settings, seed=0)
    table = classify.prepare_object(shapes.generate("table", 0), settings, seed=0)
    place = {
        name: classify.part_placement(r.segmentations["gt"], r.points)
        for name, r in (("chair", chair), ("table", table))
    }
    assert place["chair"].shape == (chair.segmentations["gt"].num_parts, 5)
    height = place["chair"][:, 0]
    seat, back = 0, chair.segmentations["gt"].num_parts - 1  # ('seat', legs..., 'back')
    assert 0.2 < height[seat] < 0.7 and height[back] > height[seat]
    assert place["table"][0, 0] > 0.8  # the top is the highest part
    assert np.all(place["chair"][:, 2:] >= 0) and np.all(np.diff(place["chair"][:, 2:]) <= 0)
    # Both blocks get a unit median squared distance over the reference nodes.
    d = [chair.segmentations["gt"].vfh, table.segmentations["gt"].vfh]
    mixed = classify.with_placement(d, [place["chair"], place["table"]], np.arange(2))
    nodes = np.concatenate(mixed)
    assert classify.median_sq_distance(nodes[:, : d[0].shape[1]]) == pytest.approx(1.0, rel=1e-4)
    assert classify.median_sq_distance(nodes[:, d[0].shape[1] :]) == pytest.approx(1.0, rel=1e-4)


def test_gnn_ablation_baseline_is_the_experiments_graph_network(smoke_run, smoke_cache, tmp_path):
    from experiments.ood_gnn_ablation import cli as ood_gnn_ablation

    _, report = smoke_run
    out = tmp_path / "ablation"
    args = ["--preset", "smoke", "--out", str(out), "--cache", smoke_cache]
    args += ["--descriptors", "vfh", "foldingnet"]
    abl = ood_gnn_ablation.main([*args, "--variants", "baseline", "global scale"])
    # the smoke preset's network is the reference with a global scale
    assert ood_experiment.make_preset("smoke").gnn.standardize == "global"
    for desc in ("vfh", "foldingnet"):
        for set_name in ("id", "ood"):
            # same objects, split, seed and config: the same predictions as the experiment's
            assert (
                abl["accuracy"]["global scale"][desc][set_name]
                == report["accuracy"]["gt"][desc]["graph_network"][set_name]
            )
            assert len(abl["accuracy"]["baseline"][desc][set_name]) == 1
    md = (out / "results.md").read_text()
    assert "| global scale |" in md and "## ood" in md and "'standardize': 'global'" in md
    assert abl["command"].startswith("python -m experiments.ood_gnn_ablation")
    again = tmp_path / "again"
    ood_gnn_ablation.main(["--rewrite", str(out / "results.json"), "--out", str(again)])
    assert (again / "results.md").read_text() == md
    with pytest.raises(SystemExit):
        ood_gnn_ablation.main([*args, "--variants", "bogus"])


def test_standardize_nodes_dim_and_global():
    rng = np.random.default_rng(0)
    scales = np.array([1.0, 10.0, 0.01])
    train = [rng.normal(size=(5, 3)) * scales + 4.0 for _ in range(40)]
    test = [rng.normal(size=(3, 3)) * scales for _ in range(4)]
    (tr_d, te_d) = ood_experiment.standardize_nodes(train, test, mode="dim")
    x = np.concatenate(tr_d)
    np.testing.assert_allclose(x.mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(x.std(0), 1.0, atol=1e-9)  # every dimension weighs the same
    (tr_g, te_g) = ood_experiment.standardize_nodes(train, test, mode="global")
    x = np.concatenate(tr_g)
    assert np.mean(x.var(0)) == pytest.approx(1.0)
    # one scale: the dimensions keep their relative spread, distances keep their ratios
    ratio = x.std(0) / np.concatenate(train).std(0)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    d_raw = np.linalg.norm(test[0][0] - test[1][0]) / np.linalg.norm(test[0][1] - test[2][2])
    d_new = np.linalg.norm(te_g[0][0] - te_g[1][0]) / np.linalg.norm(te_g[0][1] - te_g[2][2])
    assert d_new == pytest.approx(d_raw)
    with pytest.raises(ValueError, match="mode"):
        ood_experiment.standardize_nodes(train, mode="minmax")


def test_node_distances_smoke(smoke_run, smoke_cache, tmp_path):
    from experiments.ood_gnn_ablation import cli as ood_gnn_ablation

    out = tmp_path / "dist"
    rep = ood_gnn_ablation.main(
        ["--preset", "smoke", "--out", str(out), "--cache", smoke_cache, "--node-distances"]
    )
    assert set(rep["distances"]) == set(ood_experiment.make_preset("smoke").descriptors)
    d = rep["distances"]["vfh"]
    assert set(d) == {"dim", "global"}
    for mode in d.values():
        for stats in mode.values():
            assert 0.0 < stats["median"] <= stats["p95"]
    md = (out / "node_distances.md").read_text()
    assert "| vfh | dim |" in md and "| vfh | global |" in md
