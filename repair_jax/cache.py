"""Cache entries: keys, checksums, atomic writes, locks, and the one way to load-or-build.

A cache entry is named by :func:`cache_key` of the parameters that determine its content (JSON
with sorted keys, so dict order never matters), and its bytes are checked by
:func:`file_sha256`.

Writing (:func:`atomic_write`): the bytes go to a unique temporary file in the entry's folder
(``.<name>.<random>.tmp``, :func:`tempfile.mkstemp`), are flushed and ``fsync``-ed, and the
file is renamed onto the entry with :func:`os.replace` (then the folder is ``fsync``-ed where
the system allows). A reader of the entry's path therefore sees either no file, the previous
complete file or the new complete file, and any number of concurrent writers never collide on a
temporary name. A kill mid-write leaves only a temporary file behind.

Single-file entries (:func:`cached_entry`: the repair experiment's test sets, the OOD
experiment's prepared-objects pickles) record their checksum in a sidecar ``<name>.sha256``
beside them, one line in ``sha256sum`` format (``<hex digest>  <name>``, so
``sha256sum -c <name>.sha256`` checks it by hand). The sidecar is written before the entry is
renamed into place, and loading verifies it. An entry without a sidecar (written before
checksums were recorded, or by a run killed between the two renames) is accepted when its reader
succeeds, and its sidecar is then written. A corrupt or half-written entry (unreadable, or not
matching its checksum) is reported with its path (a :class:`CacheWarning`) and rebuilt.
Dataset folders (:mod:`repair_jax.data.datasets`) record their shards' checksums in their
``manifest.json`` instead.

Concurrent builders of one entry are serialised by :func:`entry_lock`: an exclusive
``fcntl.flock`` on ``<name>.lock`` beside the entry (the lock files are left in place; removing
them would race). The second builder waits, then loads what the first one wrote. Where
``fcntl`` is missing (Windows), or the lock file cannot be created (a read-only cache), there
is no lock; writes are still atomic.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO, TypeVar

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

T = TypeVar("T")

# The process umask, so that atomically written files get the permissions ``open`` would give
# them (mkstemp creates 0600 files). Read once at import: os.umask can only be read by setting.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


class CacheWarning(UserWarning):
    """A cache entry was corrupt or half-written; the message names its path. It is rebuilt."""


def cache_key(params, *, length: int = 16) -> str:
    """Hex digest (``length`` characters) of the sha256 of ``params`` as sorted-key JSON.

    ``params`` is anything ``json.dumps`` takes (``default=str`` covers tuples' elements such as
    paths); equal parameters give equal keys in every process and on every machine.
    """
    blob = json.dumps(params, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:length]


def file_sha256(path) -> str:
    """The sha256 hex digest of the file at ``path``."""
    digest = hashlib.sha256()
    with open(Path(path), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def warn_corrupt(path, reason) -> None:
    """Report a corrupt cache entry at ``path`` (one line: path, reason) as a CacheWarning."""
    if isinstance(reason, BaseException):
        reason = f"{type(reason).__name__}: {reason}"
    reason = " ".join(str(reason).split())
    warnings.warn(f"{path}: corrupt cache entry ({reason}); rebuilding it", CacheWarning, 3)


def fsync_folder(folder) -> None:
    """``fsync`` a folder, so that a rename in it survives a crash (where the system allows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def temp_name_pattern(path) -> str:
    """The glob pattern of the temporary files of entry ``path`` (in its folder)."""
    return f".{Path(path).name}.*.tmp"


@contextlib.contextmanager
def _temp_file(path: Path):
    """A unique, fsync-ed temporary file beside ``path``: yields ``(file, temp_path)``; the
    temporary file is removed if the body raises."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "w+b") as f:
            yield f, Path(tmp)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path, write: Callable[[BinaryIO], None]) -> None:
    """Write the entry ``path`` atomically: ``write(f)`` fills a unique temporary file (binary,
    seekable) in the same folder, which is flushed, fsync-ed and renamed onto ``path``."""
    path = Path(path)
    with _temp_file(path) as (f, tmp):
        write(f)
    _commit(tmp, path)


def _commit(tmp, path: Path, *, before=None) -> None:
    """Rename the complete temporary file ``tmp`` onto ``path`` (after ``before()``, if given)
    and fsync the folder; on any failure the temporary file is removed and the error raised."""
    try:
        if before is not None:
            before()
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_folder(path.parent)


def write_bytes_atomic(path, data: bytes) -> None:
    """``atomic_write`` of the bytes ``data``."""
    atomic_write(path, lambda f: f.write(data))


@contextlib.contextmanager
def entry_lock(path):
    """Hold an exclusive lock on the cache entry ``path`` (a file or a folder): ``fcntl.flock``
    on ``<path>.lock`` beside it, released when the body ends (or the process dies)."""
    path = Path(path)
    if fcntl is None:
        yield
        return
    try:
        fd = os.open(path.with_name(path.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:  # a read-only cache: nothing will be written, so nothing to serialise
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def digest_path(path) -> Path:
    """The checksum sidecar of a single-file entry: ``<name>.sha256`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def _recorded_digest(path: Path) -> str | None:
    """The sha256 recorded for ``path``; None when no sidecar exists. Raises ValueError when
    the sidecar is malformed."""
    side = digest_path(path)
    try:
        text = side.read_text()
    except FileNotFoundError:
        return None
    fields = text.split()
    if len(fields) != 2 or len(fields[0]) != 64 or fields[1] != path.name:
        raise ValueError(f"malformed checksum file {side.name}")
    return fields[0]


def _record_digest(path: Path, digest: str) -> None:
    write_bytes_atomic(digest_path(path), f"{digest}  {path.name}\n".encode())


def _load_verified(path: Path, read: Callable[[Path], T]) -> T:
    """``read(path)`` after checking the recorded checksum (or, with none, adopting it)."""
    recorded = _recorded_digest(path)
    if recorded is None:
        value = read(path)  # raises on a corrupt entry
        with contextlib.suppress(OSError):
            _record_digest(path, file_sha256(path))
        return value
    actual = file_sha256(path)
    if actual != recorded:
        raise ValueError(f"sha256 {actual[:12]}... differs from the recorded {recorded[:12]}...")
    return read(path)


def _discard(path: Path) -> None:
    for p in (path, digest_path(path)):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def write_entry(path, value: T, write: Callable[[T, BinaryIO], None]) -> None:
    """Write ``value`` as the single-file entry ``path`` with its checksum sidecar: the
    temporary file is complete and its digest recorded before it is renamed into place."""
    path = Path(path)
    with _temp_file(path) as (f, tmp):
        write(value, f)
    _commit(tmp, path, before=lambda: _record_digest(path, file_sha256(tmp)))


def cached_entry(
    path,
    build: Callable[[], T],
    *,
    write: Callable[[T, BinaryIO], None],
    read: Callable[[Path], T],
) -> T:
    """Load the single-file cache entry ``path``, or build and write it; returns the value.

    Under :func:`entry_lock`: a present entry is verified against its checksum and read with
    ``read(path)``; a corrupt one (bad checksum, or ``read`` raising) is reported with its path
    (:class:`CacheWarning`), removed and rebuilt. Temporary files of earlier, killed writers of
    this entry are removed (every writer of it holds the lock). ``write(value, f)`` writes the
    value to a binary file; ``read`` must raise on a damaged file (read every byte it needs).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with entry_lock(path):
        for stale in path.parent.glob(temp_name_pattern(path)):
            with contextlib.suppress(OSError):
                stale.unlink()
        if path.exists():
            try:
                return _load_verified(path, read)
            except Exception as err:  # any damage: a truncated zip, pickle, npy header, ...
                warn_corrupt(path, err)
                _discard(path)
        value = build()
        write_entry(path, value, write)
        return value
