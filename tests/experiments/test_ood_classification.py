"""The OOD experiment's smoke preset end to end (writes results.json/.md and the PNG), its
ablation, presets, preparation cache and node standardisation."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from experiments.ood_classification import cli as ood_classification
from experiments.ood_classification import methods as ood_methods
from experiments.ood_classification import presets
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


def _table_row(md: str, title: str, desc: str) -> list[str]:
    """The cells of row ``desc`` in the table under heading ``title`` of a results.md."""
    section = md.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]
    row = next(line for line in section.splitlines() if line.startswith(f"| {desc} |"))
    return [c.strip() for c in row.strip("|").split("|")][1:]


@pytest.mark.slow
def test_smoke_writes_files(smoke_run):
    out, report = smoke_run
    data = json.loads((out / "results.json").read_text())
    assert data["preset"]["name"] == "smoke" and data["seeds"] == [0]
    assert data["accuracy"] == report["accuracy"]
    # the tables render the report's numbers: mean and std over seeds, in %
    md = (out / "results.md").read_text()
    acc = report["accuracy"]
    for desc in classify.DESCRIPTORS:
        cells = _table_row(md, "Segmentation `gt`, OOD (6 objects, the seed's set)", desc)
        for method, cell in zip(presets.METHODS, cells, strict=True):
            src = acc["global"] if method == "global_svm" else acc["gt"]
            v = 100 * np.asarray(src[desc][method]["ood"])
            assert cell == f"{v.mean():.1f} ± {v.std():.1f}"
    assert (out / "confusion_difference.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_smoke_report_is_complete(smoke_run):
    _, report = smoke_run
    acc = report["accuracy"]
    n_test = {"id": 3 * (5 - 3), "ood": 6}
    for desc in classify.DESCRIPTORS:
        for set_name in ("id", "ood"):
            assert len(acc["global"][desc]["global_svm"][set_name]) == 1
            for m in presets.METHODS[1:]:
                (a,) = acc["gt"][desc][m][set_name]
                # accuracy = correct / test set size, the correct ones being the confusion
                # matrix's diagonal (unclassified objects are wrong and outside the matrix)
                cm = np.asarray(report["confusion"][f"gt|{desc}|{m}|{set_name}"])
                assert a == np.trace(cm) / n_test[set_name]
                assert cm.sum() <= n_test[set_name]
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
        presets.make_preset("huge")
    assert presets.make_preset("smoke") == presets.smoke()


def test_prepared_sets_are_cached_by_their_settings(tmp_path):
    from repair_jax.data import shapes

    preset = presets.smoke()
    objects = [shapes.generate("chair", 1), shapes.generate("mug", 2)]
    settings = classify.PrepareSettings(
        num_points=256, part_points=16, esf_samples=100, segmentations=("gt",)
    )
    lines = []

    def prepare(settings):
        return ood_experiment.prepare_set(
            preset, objects, "id", settings, 1, cache_dir=str(tmp_path), log=lines.append
        )

    first = prepare(settings)
    (path,) = tmp_path.glob("*.pkl")  # beside it: its .sha256 and .lock
    again = prepare(settings)
    assert lines[-1] == f"  id: loaded from {path}"
    np.testing.assert_array_equal(
        again[1].segmentations["gt"].vfh, first[1].segmentations["gt"].vfh
    )
    direct = classify.prepare_objects(objects, settings, seed=1)
    np.testing.assert_array_equal(direct[0].points, first[0].points)
    # other settings: another key, another file
    prepare(dataclasses.replace(settings, esf_samples=101))
    assert len(list(tmp_path.glob("*.pkl"))) == 2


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


@pytest.mark.slow
def test_gnn_ablation_baseline_is_the_experiments_graph_network(smoke_run, smoke_cache, tmp_path):
    from experiments.ood_gnn_ablation import cli as ood_gnn_ablation

    _, report = smoke_run
    out = tmp_path / "ablation"
    args = ["--preset", "smoke", "--out", str(out), "--cache", smoke_cache]
    args += ["--descriptors", "vfh", "foldingnet"]
    abl = ood_gnn_ablation.main([*args, "--variants", "baseline", "global scale"])
    # the smoke preset's network is the reference with a global scale
    assert presets.make_preset("smoke").gnn.standardize == "global"
    for desc in ("vfh", "foldingnet"):
        for set_name in ("id", "ood"):
            # same objects, split, seed and config: the same predictions as the experiment's
            assert (
                abl["accuracy"]["global scale"][desc][set_name]
                == report["accuracy"]["gt"][desc]["graph_network"][set_name]
            )
            assert len(abl["accuracy"]["baseline"][desc][set_name]) == 1
    md = (out / "results.md").read_text()
    for variant in ("baseline", "global scale"):
        cells = _table_row(md, "ood", variant)
        means = [100 * np.mean(abl["accuracy"][variant][d]["ood"]) for d in ("vfh", "foldingnet")]
        assert cells[-1] == f"{np.mean(means):.1f}"  # the mean column: over descriptors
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
    (tr_d, te_d) = ood_methods.standardize_nodes(train, test, mode="dim")
    x = np.concatenate(tr_d)
    np.testing.assert_allclose(x.mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(x.std(0), 1.0, atol=1e-9)  # every dimension weighs the same
    (tr_g, te_g) = ood_methods.standardize_nodes(train, test, mode="global")
    x = np.concatenate(tr_g)
    assert np.mean(x.var(0)) == pytest.approx(1.0)
    # one scale: the dimensions keep their relative spread, distances keep their ratios
    ratio = x.std(0) / np.concatenate(train).std(0)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    d_raw = np.linalg.norm(test[0][0] - test[1][0]) / np.linalg.norm(test[0][1] - test[2][2])
    d_new = np.linalg.norm(te_g[0][0] - te_g[1][0]) / np.linalg.norm(te_g[0][1] - te_g[2][2])
    assert d_new == pytest.approx(d_raw)
    with pytest.raises(ValueError, match="mode"):
        ood_methods.standardize_nodes(train, mode="minmax")


@pytest.mark.slow
def test_node_distances_smoke(smoke_run, smoke_cache, tmp_path):
    from experiments.ood_gnn_ablation import cli as ood_gnn_ablation

    out = tmp_path / "dist"
    rep = ood_gnn_ablation.main(
        ["--preset", "smoke", "--out", str(out), "--cache", smoke_cache, "--node-distances"]
    )
    preset = presets.make_preset("smoke")
    assert set(rep["distances"]) == set(preset.descriptors)
    # reference: nearest training node by a k-d tree over the same standardised VFH nodes
    data = ood_experiment.make_datasets(preset)
    recs = ood_experiment.prepare_records(preset, data, cache_dir=smoke_cache, log=lambda s: None)
    ids, ood = recs["id"], recs["ood"]
    tr, te = ood_methods.split_indices([r.label for r in ids], preset.train_per_class, 0)
    vfh = [r.segmentations["gt"].vfh for r in ids + ood]
    for mode in ("dim", "global"):
        train, test_id, test_ood = ood_methods.standardize_nodes(
            [vfh[i] for i in tr], [vfh[i] for i in te], vfh[len(ids) :], mode=mode
        )
        tree = cKDTree(np.concatenate(train))
        for name, nodes in (("id", test_id), ("ood", test_ood)):
            d = tree.query(np.concatenate(nodes))[0]
            got = rep["distances"]["vfh"][mode][name]
            assert got["median"] == pytest.approx(np.median(d), rel=1e-6)
            assert got["p95"] == pytest.approx(np.percentile(d, 95), rel=1e-6)
    md = (out / "node_distances.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| vfh | global |"))
    g = rep["distances"]["vfh"]["global"]
    assert row.endswith(f"| {g['ood']['p95'] / g['id']['p95']:.2f} |")
