"""Argument types and checks shared by the experiments' command lines.

Every command checks its arguments and its output folders right after parsing, before any data
is prepared or any model is built, and reports a bad one as argparse does: a one-line
``error: ...`` on stderr and exit code 2.

* :func:`positive_int` (sizes, counts, steps, iterations, batch sizes, workers: 1 or more) and
  :func:`non_negative_int` (seeds, layer counts that may be 0) are argparse ``type=`` functions.
* :func:`check_output_folder` refuses a folder that is a file, lies under a file, or cannot be
  written (checked with ``os.access`` and by creating and removing a probe file, since
  ``os.access`` says yes to root for any mode bits).
* :func:`check_input_file` refuses a file argument (``--rewrite``) that is missing.
* :func:`check_unique` refuses repeated values (``--seeds 0 0`` would count seed 0 twice).
* :func:`given` keeps the flags that were given (not ``None``): the overrides of a preset.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def positive_int(text: str) -> int:
    """An integer of 1 or more (argparse ``type=``)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An integer of 0 or more (argparse ``type=``)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def _nearest_existing(path: str) -> str:
    """``path`` itself or its nearest ancestor that exists (as a file or a folder)."""
    current = os.path.abspath(path)
    while not os.path.lexists(current):
        parent = os.path.dirname(current)
        if parent == current:
            break
        current = parent
    return current


def _probe_writable(folder: str) -> str | None:
    """None if a file can be created (and removed) in ``folder``, else the reason."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return "permission denied"
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-probe-", dir=folder)
    except OSError as e:
        return e.strerror or type(e).__name__
    os.close(fd)
    os.remove(probe)
    return None


def output_folder_problem(path: str) -> str | None:
    """Why ``path`` cannot be used as an output folder, or None if it can (nothing is created).

    A folder that does not exist yet is fine when its nearest existing ancestor is a folder in
    which this process can create files.
    """
    if os.path.exists(path) and not os.path.isdir(path):
        return f"{path} is a file, not a folder"
    existing = _nearest_existing(path)
    if not os.path.isdir(existing):
        return f"{path} lies under {existing}, which is a file, not a folder"
    reason = _probe_writable(existing)
    if reason is not None:
        return f"cannot write in {existing} ({reason})"
    return None


def check_output_folder(parser: argparse.ArgumentParser, path: str, flag: str = "--out") -> None:
    """``parser.error`` (exit code 2) unless ``path`` can be used as an output folder."""
    problem = output_folder_problem(path)
    if problem is not None:
        parser.error(f"{flag} {path}: {problem}")


def check_input_file(parser: argparse.ArgumentParser, path: str, flag: str) -> None:
    """``parser.error`` (exit code 2) unless ``path`` is a readable file."""
    if not os.path.isfile(path):
        parser.error(f"{flag} {path}: no such file")
    if not os.access(path, os.R_OK):
        parser.error(f"{flag} {path}: not readable")


def check_unique(parser: argparse.ArgumentParser, values: Sequence | None, flag: str) -> None:
    """``parser.error`` (exit code 2) if ``values`` repeats an entry."""
    if values is None:
        return
    repeated = sorted({v for v in values if list(values).count(v) > 1}, key=str)
    if repeated:
        parser.error(f"{flag}: repeated {repeated}")


def check_choices(
    parser: argparse.ArgumentParser, values: Sequence | None, allowed: Sequence, flag: str
) -> None:
    """``parser.error`` (exit code 2) if some of ``values`` are not in ``allowed``."""
    if values is None:
        return
    unknown = [v for v in values if v not in allowed]
    if unknown:
        parser.error(f"{flag}: unknown {unknown}; choose from {list(allowed)}")


def given(**values) -> dict:
    """``values`` without the ``None`` ones: the flags a user gave, to override a preset's fields
    with ``dataclasses.replace(preset, **given(...))``."""
    return {k: v for k, v in values.items() if v is not None}
