"""Tests for repair_jax.cache: keys, atomic writes, checksummed single-file entries, locks."""

import fcntl
import hashlib
import json
import os
import re
import warnings

import pytest

from repair_jax import cache


def test_cache_key_is_the_sha256_of_sorted_json():
    want = hashlib.sha256(json.dumps({"a": 1, "b": [2, 3]}).encode()).hexdigest()[:16]
    assert cache.cache_key({"b": (2, 3), "a": 1}) == want
    assert len(cache.cache_key({"a": 1}, length=8)) == 8


def test_atomic_write_gives_the_bytes_and_normal_permissions(tmp_path):
    path = tmp_path / "entry.bin"
    cache.write_bytes_atomic(path, b"old")
    cache.atomic_write(path, lambda f: f.write(b"new bytes"))
    assert path.read_bytes() == b"new bytes"
    assert [p.name for p in tmp_path.iterdir()] == ["entry.bin"]
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # as open() would make it


def test_failed_write_keeps_the_previous_entry_and_no_temporary(tmp_path):
    path = tmp_path / "entry.bin"
    cache.write_bytes_atomic(path, b"complete")

    def half(f):
        f.write(b"half")
        raise RuntimeError("writer died")

    with pytest.raises(RuntimeError, match="writer died"):
        cache.atomic_write(path, half)
    assert path.read_bytes() == b"complete"
    assert [p.name for p in tmp_path.iterdir()] == ["entry.bin"]


def _write(value: bytes, f) -> None:
    f.write(value)


def _read(path) -> bytes:
    data = path.read_bytes()
    if not data.startswith(b"v"):
        raise ValueError("not a value")
    return data


def test_cached_entry_builds_once_and_records_its_sha256(tmp_path):
    path = tmp_path / "entry.bin"
    calls = []

    def build():
        calls.append(1)
        return b"v1"

    assert cache.cached_entry(path, build, write=_write, read=_read) == b"v1"
    assert cache.cached_entry(path, build, write=_write, read=_read) == b"v1"
    assert calls == [1]
    side = cache.digest_path(path)
    assert side.name == "entry.bin.sha256"
    assert side.read_text() == f"{hashlib.sha256(b'v1').hexdigest()}  entry.bin\n"  # sha256sum


def test_entry_without_checksum_is_adopted_when_it_reads(tmp_path):
    path = tmp_path / "entry.bin"
    path.write_bytes(b"v-legacy")  # written before checksums were recorded
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = cache.cached_entry(path, lambda: b"v-new", write=_write, read=_read)
    assert got == b"v-legacy"
    assert cache.digest_path(path).read_text().split()[0] == cache.file_sha256(path)


@pytest.mark.parametrize("fault", ["bytes changed", "sidecar malformed", "unreadable"])
def test_corrupt_entry_is_reported_with_its_path_and_rebuilt(fault, tmp_path):
    path = tmp_path / "entry.bin"
    cache.cached_entry(path, lambda: b"v1", write=_write, read=_read)
    if fault == "bytes changed":
        path.write_bytes(b"v2")  # reads fine, but is not what was written
    elif fault == "sidecar malformed":
        cache.digest_path(path).write_text("00\n")
    else:
        path.write_bytes(b"garbage")
        cache.digest_path(path).unlink()
    with pytest.warns(cache.CacheWarning, match=re.escape(str(path))) as record:
        got = cache.cached_entry(path, lambda: b"v3", write=_write, read=_read)
    assert got == b"v3" and path.read_bytes() == b"v3"
    assert "\n" not in str(record[0].message)
    assert cache.digest_path(path).read_text().split()[0] == cache.file_sha256(path)


def test_cached_entry_removes_temporaries_of_killed_writers(tmp_path):
    path = tmp_path / "entry.bin"
    stale = tmp_path / ".entry.bin.abc123.tmp"
    stale.write_bytes(b"half")
    other = tmp_path / ".other.bin.abc123.tmp"  # another entry's: not ours to remove
    other.write_bytes(b"half")
    cache.cached_entry(path, lambda: b"v1", write=_write, read=_read)
    assert not stale.exists() and other.exists()


def test_entry_lock_is_exclusive(tmp_path):
    path = tmp_path / "entry"
    with cache.entry_lock(path):
        fd = os.open(tmp_path / "entry.lock", os.O_RDWR)
        try:
            with pytest.raises(BlockingIOError):
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
    fd = os.open(tmp_path / "entry.lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released
    finally:
        os.close(fd)
