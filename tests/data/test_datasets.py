"""Tests for repair_jax.datasets: byte-identical builds, resume, shapes of what loads back."""

import json

import numpy as np
import pytest

from repair_jax import parts
from repair_jax.cache import CacheWarning
from repair_jax.data import datasets, shapes

BUDGETS = parts.Budgets(num_points=512, max_parts=16, points_per_part=32, adjacency="contact")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """One tiny gt dataset (5 chairs, shards of 2), built in this process."""
    cache = tmp_path_factory.mktemp("cache")
    path = datasets.build_dataset(
        "chairs", 5, 0, "gt", BUDGETS, cache_dir=cache, workers=1, progress=False, shard_size=2
    )
    return cache, path


def _shard_bytes(path):
    return {p.name: p.read_bytes() for p in sorted(path.glob("shard-*.npz"))}


def test_load_dataset_shapes_and_contents(built):
    _, path = built
    b = datasets.load_dataset(path)
    assert isinstance(b, parts.PartBatch)
    assert b.points.shape == (5, 16, 32, 3) and b.points.dtype == np.float32
    assert b.point_mask.shape == (5, 16, 32) and b.part_mask.shape == (5, 16)
    assert b.adjacency.shape == (5, 16, 16) and b.num_parts.shape == (5,)
    extras = datasets.load_dataset_extras(path)
    assert extras["cloud"].shape == (5, 512, 3)
    assert extras["cloud_gt_ids"].shape == (5, 512)
    assert extras["part_gt_ids"].shape == (5, 16, 32)
    assert np.all(extras["label"] == shapes.CLASSES.index("chair"))
    # gt segmentation: one part per ground-truth part, and each slot knows its true part.
    np.testing.assert_array_equal(b.num_parts, extras["gt_num_parts"])
    np.testing.assert_array_equal(extras["cloud_seg_ids"], extras["cloud_gt_ids"])
    i = 3
    idx = b.point_index[i][b.part_mask[i]]
    np.testing.assert_array_equal(b.points[i][b.part_mask[i]], extras["cloud"][i][idx])
    np.testing.assert_array_equal(
        extras["part_gt_ids"][i][b.part_mask[i]], extras["cloud_gt_ids"][i][idx]
    )
    # Object 0 is object 0 of shapes.generate_many.
    assert extras["object_seed"][0] == shapes.object_seed(0, 0)


def test_same_parameters_give_identical_bytes_and_resume(built, tmp_path):
    cache, path = built
    other = datasets.build_dataset(
        "chairs", 5, 0, "gt", BUDGETS, cache_dir=tmp_path, workers=1, progress=False, shard_size=2
    )
    assert other.name == path.name
    first = _shard_bytes(path)
    assert len(first) == 3 and first == _shard_bytes(other)
    # Interrupted build: a shard and the manifest are gone; the rebuild fills in the same bytes.
    (other / "shard-00001.npz").unlink()
    (other / "manifest.json").unlink()
    untouched = (other / "shard-00000.npz").stat().st_mtime_ns
    datasets.build_dataset(
        "chairs", 5, 0, "gt", BUDGETS, cache_dir=tmp_path, workers=1, progress=False, shard_size=2
    )
    assert (other / "shard-00000.npz").stat().st_mtime_ns == untouched
    assert _shard_bytes(other) == first
    manifest = json.loads((other / "manifest.json").read_text())
    assert [s["count"] for s in manifest["shards"]] == [2, 2, 1]


def test_parameters_change_the_key(built, tmp_path):
    _, path = built
    other = datasets.build_dataset(
        "chairs", 2, 1, "gt", BUDGETS, cache_dir=tmp_path, workers=1, progress=False, shard_size=2
    )
    assert other.name != path.name


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="split"):
        datasets.build_dataset("sofas", 2, 0, "gt", BUDGETS, cache_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="segmentation"):
        datasets.build_dataset("chairs", 2, 0, "acd", BUDGETS, cache_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="manifest"):
        datasets.load_dataset(tmp_path)


@pytest.mark.slow  # spawns two worker processes, each importing the library
def test_two_worker_processes_give_the_same_bytes(built, tmp_path):
    _, path = built
    other = datasets.build_dataset(
        "chairs", 5, 0, "gt", BUDGETS, cache_dir=tmp_path, workers=2, progress=False, shard_size=2
    )
    assert _shard_bytes(other) == _shard_bytes(path)


def test_coacd_dataset_one_table(tmp_path):
    path = datasets.build_dataset(
        "tables", 1, 0, "coacd", BUDGETS, cache_dir=tmp_path, workers=1, progress=False
    )
    params = json.loads((path / "params.json").read_text())
    assert (
        params["coacd"]["table"]["threshold"] == datasets.segment_lib.config_for("table").threshold
    )
    b = datasets.load_dataset(path)
    extras = datasets.load_dataset_extras(path)
    k = int(b.num_parts[0])
    assert k == extras["cloud_seg_ids"][0].max() + 1
    assert b.part_mask[0].sum() == k
    # Every slot's ground-truth id is recorded even when a segment straddles true parts.
    assert np.all(extras["part_gt_ids"][0][b.part_mask[0]] >= 0)


def test_dataset_key_is_unchanged_by_the_budgets_refactor():
    """The key of these parameters before ``Budgets`` moved to ``repair_jax.parts`` (measured on
    the old code): cached datasets stay valid."""
    params = datasets._params("chairs", 5, 0, "gt", BUDGETS, False, 2)
    assert datasets.dataset_key(params) == "7d83b35b9314a455"
    params = datasets._params("tables", 1, 0, "coacd", BUDGETS, False, 32)
    # Measured at segmentation ALGORITHM_VERSION 2; a newer segmentation must change the key
    # (its cached segments are stale), and nothing else may.
    assert datasets.dataset_key({**params, "segmentation_version": 2}) == "8325b0a1be2c2cc8"
    assert params["segmentation_version"] >= 2
    if params["segmentation_version"] != 2:
        assert datasets.dataset_key(params) != "8325b0a1be2c2cc8"


def test_interrupted_build_with_a_damaged_shard_and_temporaries_is_finished(built, tmp_path):
    """A build killed before its manifest left a truncated shard (a disk fault) and a
    temporary file: the next build reports the shard by path, rebuilds it, removes the
    temporary file and gives the bytes of an uninterrupted build."""
    _, path = built
    other = datasets.build_dataset(
        "chairs", 5, 0, "gt", BUDGETS, cache_dir=tmp_path, workers=1, progress=False, shard_size=2
    )
    (other / "manifest.json").unlink()
    shard = other / "shard-00002.npz"
    shard.write_bytes(shard.read_bytes()[:100])
    (other / ".shard-00001.npz.x1y2.tmp").write_bytes(b"half")
    with pytest.warns(CacheWarning, match=str(shard)):
        datasets.build_dataset(
            "chairs",
            5,
            0,
            "gt",
            BUDGETS,
            cache_dir=tmp_path,
            workers=1,
            progress=False,
            shard_size=2,
        )
    assert _shard_bytes(other) == _shard_bytes(path)
    assert not list(other.glob(".*"))
    assert (other / "manifest.json").read_bytes() == (path / "manifest.json").read_bytes()


def test_variety_enters_the_key_only_when_not_base(tmp_path):
    base = datasets._params("chairs", 5, 0, "gt", BUDGETS, False, 2)
    assert "variety" not in base
    assert datasets._params("chairs", 5, 0, "gt", BUDGETS, False, 2, "base") == base
    real = datasets._params("chairs", 5, 0, "gt", BUDGETS, False, 2, "real")
    assert real == {**base, "variety": "real"}
    assert datasets.dataset_key(real) != datasets.dataset_key(base) == "7d83b35b9314a455"
    with pytest.raises(
        ValueError, match=r"variety must be one of \('base', 'real', 'real2', 'real3'\)"
    ):
        datasets.build_dataset(
            "chairs", 2, 0, "gt", BUDGETS, cache_dir=tmp_path, progress=False, variety="rea"
        )
    with pytest.raises(ValueError, match="variety"):
        datasets.object_spec("chairs", 0, 0, False, "x")


def test_real_variety_dataset_holds_the_real_objects(tmp_path):
    path = datasets.build_dataset(
        "all", 3, 4, "gt", BUDGETS, cache_dir=tmp_path, workers=1, progress=False, variety="real"
    )
    assert json.loads((path / "params.json").read_text())["variety"] == "real"
    extras = datasets.load_dataset_extras(path)
    for i in range(3):
        label, seed, extra = datasets.object_spec("all", i, 4, False, "real")
        obj = shapes.generate(label, seed, extra_parts=extra, variety="real")
        assert extras["gt_num_parts"][i] == obj.num_parts
        assert int(extras["object_seed"][i]) == seed
        # Every ground-truth part is sampled (512 points over these few parts).
        assert set(np.unique(extras["cloud_gt_ids"][i])) == set(range(obj.num_parts))
