"""Cache keys and checksums: one hasher for every cached file of the library and experiments.

A cache entry is named by :func:`cache_key` of the parameters that determine its content (JSON
with sorted keys, so dict order never matters), and its bytes are checked by
:func:`file_sha256`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path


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
