"""Fault injection on cache entries (issue 12, Deliver 1): corrupt, half-written, killed and
concurrently written entries are reported with their path and rebuilt, never used silently.

Every test here failed on the code before the fix. Writers are paused at chosen points by hooks
in their own processes (stdin/stdout lines), never by sleeps, so no outcome depends on timing.
"""

import dataclasses
import fcntl
import os
import re
import shutil
import signal
import traceback
import types
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from experiments.ood_classification import run as ood_run
from experiments.ood_classification.presets import make_preset
from experiments.repair import data as repair_data
from experiments.repair.presets import PRESETS
from repair_jax import parts
from repair_jax.cache import CacheWarning
from repair_jax.data import datasets

BUDGETS = parts.Budgets(num_points=128, max_parts=8, points_per_part=16, adjacency="full")
DATASET_ARGS = ("mugs", 2, 0, "gt", BUDGETS)
DATASET_KW = dict(workers=1, progress=False, shard_size=1)
TEST_CONFIG = dataclasses.replace(PRESETS["smoke"], workers=1, split="mugs", num_points=256)


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _empty(p: Path) -> None:
    p.write_bytes(b"")


def _flip(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x01
    p.write_bytes(bytes(data))


DAMAGE = {"truncated": _truncate, "emptied": _empty, "byte-flipped": _flip}


def _build_dataset(cache_dir) -> Path:
    return datasets.build_dataset(*DATASET_ARGS, cache_dir=cache_dir, **DATASET_KW)


def _files(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def clean_dataset(tmp_path_factory) -> Path:
    """A clean build of a tiny dataset (2 mugs, one per shard)."""
    return _build_dataset(tmp_path_factory.mktemp("clean"))


@pytest.fixture(scope="module")
def clean_test_set(tmp_path_factory):
    """A clean build of a one-object test set: ``(file, RepairBatch)``."""
    cache = tmp_path_factory.mktemp("clean_tests")
    batch = repair_data.test_set(TEST_CONFIG, "gt", 1, ood=False, cache_dir=cache, progress=False)
    return cache / repair_data.test_set_filename(TEST_CONFIG, "gt", 1, ood=False), batch


def _copy_dataset(clean: Path, cache_dir: Path) -> Path:
    shutil.copytree(clean, cache_dir / clean.name)
    return cache_dir / clean.name


def _assert_same_dataset(folder: Path, clean: Path) -> None:
    assert _files(folder) == _files(clean)
    for got, want in zip(datasets.load_dataset(folder), datasets.load_dataset(clean), strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_corrupt_test_set_is_reported_and_rebuilt(damage, clean_test_set, tmp_path):
    """test-set `.npz` truncated, emptied or byte-flipped: a warning names the file, and it is
    rebuilt to the same bytes and arrays as a clean build."""
    clean_file, clean_batch = clean_test_set
    for p in clean_file.parent.glob(clean_file.name + "*"):
        shutil.copy(p, tmp_path / p.name)
    target = tmp_path / clean_file.name
    DAMAGE[damage](target)
    with pytest.warns(CacheWarning, match=re.escape(str(target))):
        batch = repair_data.test_set(
            TEST_CONFIG, "gt", 1, ood=False, cache_dir=tmp_path, progress=False
        )
    assert target.read_bytes() == clean_file.read_bytes()
    for got, want in zip(batch, clean_batch, strict=True):
        np.testing.assert_array_equal(got, want)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # healed: the next load is silent
        again = repair_data.test_set(
            TEST_CONFIG, "gt", 1, ood=False, cache_dir=tmp_path, progress=False
        )
    np.testing.assert_array_equal(again.points, clean_batch.points)


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_corrupt_training_shard_is_reported_and_rebuilt(damage, clean_dataset, tmp_path):
    """training shard truncated, emptied or byte-flipped: a warning names the shard, and it is
    rebuilt to the same bytes as a clean build."""
    folder = _copy_dataset(clean_dataset, tmp_path)
    DAMAGE[damage](folder / "shard-00001.npz")
    with pytest.warns(CacheWarning, match=re.escape(str(folder / "shard-00001.npz"))):
        _build_dataset(tmp_path)
    _assert_same_dataset(folder, clean_dataset)


@pytest.mark.parametrize("fault", ["manifest truncated", "shard deleted"])
def test_broken_manifest_or_missing_shard_is_rebuilt(fault, clean_dataset, tmp_path):
    """cache `manifest.json` truncated, or a shard deleted: a warning names the file, and the
    dataset is rebuilt to the same bytes as a clean build."""
    folder = _copy_dataset(clean_dataset, tmp_path)
    if fault == "manifest truncated":
        named = folder / "manifest.json"
        _truncate(named)
    else:
        named = folder / "shard-00001.npz"
        named.unlink()
    with pytest.warns(CacheWarning, match=re.escape(str(named))):
        _build_dataset(tmp_path)
    _assert_same_dataset(folder, clean_dataset)


def test_shard_not_matching_manifest_sha256_is_detected(clean_dataset, tmp_path):
    """manifest sha256: checked on load (a readable shard with other contents is a ValueError
    naming it), and a build reports and rebuilds it."""
    folder = _copy_dataset(clean_dataset, tmp_path)
    shutil.copy(folder / "shard-00000.npz", folder / "shard-00001.npz")  # valid npz, wrong data
    with pytest.raises(ValueError, match=re.escape(str(folder / "shard-00001.npz"))):
        datasets.load_dataset(folder)
    with pytest.raises(ValueError, match="sha256"):
        datasets.load_dataset_extras(folder)
    with pytest.warns(CacheWarning, match=re.escape(str(folder / "shard-00001.npz"))):
        _build_dataset(tmp_path)
    _assert_same_dataset(folder, clean_dataset)


# --- processes: kills and concurrent writers ------------------------------------------------


class Child:
    """A forked process running ``fn(child, *args)`` (it inherits this process's imports, so it
    starts at once); it and the test talk by lines over two pipes: :meth:`say` / :meth:`wait`
    in the child, :meth:`next_line` / :meth:`go` in the test. Its exit code is 0 when ``fn``
    returned."""

    def __init__(self, fn, *args):
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # JAX warns about fork; the children never use it
            self.pid = os.fork()
        if self.pid == 0:  # the child
            code = 1
            try:
                os.close(down_w)
                os.close(up_r)
                self._down, self._up = os.fdopen(down_r), os.fdopen(up_w, "w")
                fn(self, *args)
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        os.close(down_r)
        os.close(up_w)
        self._up, self._down = os.fdopen(up_r), os.fdopen(down_w, "w")
        self.returncode = None

    # in the child
    def say(self, line: str) -> None:
        self._up.write(line + "\n")
        self._up.flush()

    def wait(self) -> None:
        self._down.readline()

    # in the test
    def next_line(self) -> str:
        line = self._up.readline()
        if not line:
            raise AssertionError(f"child {self.pid} exited with {self.join()} (see its stderr)")
        return line.strip()

    def go(self) -> None:
        self._down.write("go\n")
        self._down.flush()

    def kill(self) -> None:
        if self.returncode is None:
            os.kill(self.pid, signal.SIGKILL)
            self.join()

    def join(self) -> int:
        if self.returncode is None:
            self.returncode = os.waitstatus_to_exitcode(os.waitpid(self.pid, 0)[1])
        return self.returncode


def _kill_all(children) -> None:
    for child in children:
        child.kill()


SMOKE_OBJECTS = [types.SimpleNamespace(name="chair-0")]


class _PauseWhilePickled:
    """Pickling it tells the test and waits: the pickle's earlier bytes are written by then."""

    def __init__(self, child):
        self.child = child

    def __reduce__(self):
        self.child.say("paused")
        self.child.wait()
        return (int, (0,))


def _pickle_writer(child, cache_dir) -> None:
    payload = [b"x" * 300_000, _PauseWhilePickled(child)]
    ood_run.prepare_objects = lambda objects, settings, **kw: payload
    preset = make_preset("smoke")
    ood_run.prepare_set(
        preset, SMOKE_OBJECTS, "id", preset.prepare, 1, cache_dir=cache_dir, log=print
    )


def test_kill_during_pickle_cache_write_then_rerun(tmp_path, monkeypatch):
    """OOD prepared-objects pickle, SIGKILL during its write: no partial file is left under the
    entry's name, and the rerun builds and caches it."""
    child = Child(_pickle_writer, str(tmp_path))
    try:
        assert child.next_line() == "paused"  # 300 kB of the pickle are written by now
        assert not list(tmp_path.glob("*.pkl"))  # ... to a temporary file, not the entry
        assert [p.stat().st_size > 300_000 for p in tmp_path.glob(".*.pkl.*.tmp")] == [True]
    finally:
        child.kill()
    assert child.returncode == -signal.SIGKILL
    preset = make_preset("smoke")
    monkeypatch.setattr(ood_run, "prepare_objects", lambda objects, settings, **kw: ["rebuilt"])
    logged = []
    args = (preset, SMOKE_OBJECTS, "id", preset.prepare, 1)
    assert ood_run.prepare_set(*args, cache_dir=str(tmp_path), log=logged.append) == ["rebuilt"]

    def must_not_build(*a, **k):
        raise AssertionError("the cached entry was not reused")

    monkeypatch.setattr(ood_run, "prepare_objects", must_not_build)
    assert ood_run.prepare_set(*args, cache_dir=str(tmp_path), log=logged.append) == ["rebuilt"]
    assert any("loaded from" in line for line in logged)
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


def _npz_writer(child, final: str, k: float) -> None:
    """``write_npz_deterministic`` paused after its first member and before its rename."""
    original_writestr = zipfile.ZipFile.writestr

    def writestr(self, *args, **kwargs):
        original_writestr(self, *args, **kwargs)
        self.fp.flush()
        if len(self.filelist) == 1:
            child.say("mid")
            child.wait()

    original_replace = os.replace

    def replace(src, dst):
        if str(dst) == final:
            child.say("replace")
            child.wait()
        original_replace(src, dst)

    zipfile.ZipFile.writestr = writestr
    os.replace = replace
    datasets.write_npz_deterministic(final, {"a": np.full(20000, k), "b": np.full(20000, -k)})


def test_three_concurrent_npz_writers(tmp_path):
    """`write_npz_deterministic` with 3 concurrent writers: no write fails on the rename, and a
    reader only ever sees a complete final file (one writer's arrays)."""
    final = tmp_path / "entry.npz"
    children = [Child(_npz_writer, str(final), float(k)) for k in (1, 2, 3)]
    try:
        for child in children:
            assert child.next_line() == "mid"  # all three are half-way through their file
        assert not final.exists()
        for k, child in enumerate(children, start=1):
            child.go()
            assert child.next_line() == "replace"
            child.go()
            assert child.join() == 0  # its rename succeeded
            with np.load(final) as data:  # the reader: complete, and this writer's
                np.testing.assert_array_equal(data["a"], np.full(20000, float(k)))
                np.testing.assert_array_equal(data["b"], np.full(20000, -float(k)))
    finally:
        _kill_all(children)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["entry.npz"]


def _dataset_builder(child, cache_dir: str) -> None:
    """``build_dataset`` that announces its first lock and pauses before its first shard's
    rename until the test says go."""
    original_flock = fcntl.flock

    def flock(fd, op):
        child.say("lock")
        original_flock(fd, op)

    original_replace = os.replace
    waited = []

    def replace(src, dst):
        if str(dst).endswith(".npz") and not waited:
            waited.append(True)
            child.say("replace")
            child.wait()
        original_replace(src, dst)

    fcntl.flock = flock
    os.replace = replace
    _build_dataset(cache_dir)


def test_two_concurrent_dataset_builders(clean_dataset, tmp_path):
    """2 concurrent builders of one dataset entry: both succeed, and the entry has the bytes of
    a clean build."""
    children = [Child(_dataset_builder, str(tmp_path)) for _ in range(2)]
    try:
        # Each announces its first step (taking the entry's lock, or, without a lock, being about
        # to rename its first shard) before either may rename anything.
        firsts = [child.next_line() for child in children]
        assert set(firsts) <= {"lock", "replace"}
        for child in children:
            child.go()
        codes = [child.join() for child in children]
    finally:
        _kill_all(children)
    assert codes == [0, 0]
    _assert_same_dataset(tmp_path / clean_dataset.name, clean_dataset)
