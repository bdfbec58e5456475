"""Start the experiments with glibc's malloc on transparent huge pages (Linux, glibc 2.35+).

About 30% of a CPU training run's time went to kernel page faults: XLA frees and re-allocates
its large step buffers, glibc hands them back to the kernel (``munmap``) and every new 4 KiB page
is faulted and zeroed again on the next step. With ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``
glibc asks for transparent huge pages (``madvise(MADV_HUGEPAGE)``) and the faults fall from
about 51,000 to 560 a step; the chairs training step takes 188 / 129 ms instead of 215 / 215 ms
(``docs/benchmarks/malloc_hugepages.py``), and the whole ``chairs_coacd`` recipe trained in 1919 s
instead of 2499 s with every loss and figure identical (``docs/any_frame/coacd_mix/``): only where
the memory comes from changes, not the numbers.

glibc reads its tunables once, when a process starts, so :func:`reexec_with_hugetlb` (called by
each ``python -m experiments.<name>`` entry point before jax is imported) starts the command
again with the tunable added, when

* the platform is Linux with glibc 2.35 or later (older glibc has no such tunable),
* the kernel offers transparent huge pages (``/sys/kernel/mm/transparent_hugepage/enabled`` is
  ``always`` or ``madvise``), and
* ``GLIBC_TUNABLES`` does not already name ``glibc.malloc.hugetlb``: a user who sets it (to 0 to
  opt out, or to 2 for reserved huge pages) keeps their choice, and the restarted process, which
  names it, does not restart again.

Anywhere else it does nothing. Code that imports :mod:`repair_jax` and trains can get the same by
setting the variable in its own launcher.
"""

from __future__ import annotations

import os
import sys

TUNABLE = "glibc.malloc.hugetlb"
THP_ENABLED = "/sys/kernel/mm/transparent_hugepage/enabled"


def glibc_version() -> tuple[int, int] | None:
    """The running glibc's ``(major, minor)``, or None off glibc (musl, macOS, Windows)."""
    try:
        text = os.confstr("CS_GNU_LIBC_VERSION")  # "glibc 2.36"
    except (AttributeError, ValueError, OSError):
        return None
    if not text or not text.startswith("glibc "):
        return None
    try:
        major, minor = text.split()[1].split(".")[:2]
        return int(major), int(minor)
    except ValueError:
        return None


def thp_mode(path: str = THP_ENABLED) -> str | None:
    """The kernel's transparent-huge-page mode (the bracketed word), or None if unreadable."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    start, end = text.find("["), text.find("]")
    return text[start + 1 : end] if 0 <= start < end else None


def hugetlb_env(
    env: dict[str, str], glibc: tuple[int, int] | None, thp: str | None
) -> dict[str, str] | None:
    """The environment to restart with, or None when nothing should change.

    Pure: ``env`` is not modified. An existing ``GLIBC_TUNABLES`` keeps its other tunables (they
    are ``:``-separated) and gets ``glibc.malloc.hugetlb=1`` appended.
    """
    if glibc is None or glibc < (2, 35) or thp not in ("always", "madvise"):
        return None
    current = env.get("GLIBC_TUNABLES", "")
    if TUNABLE in current:
        return None
    new = dict(env)
    new["GLIBC_TUNABLES"] = f"{current}:{TUNABLE}=1" if current else f"{TUNABLE}=1"
    return new


def reexec_with_hugetlb() -> None:
    """Replace this process by the same command with the tunable set (see the module text).

    Returns only when nothing is to change (or the restart is impossible); call it before any
    heavy import, as the first line of a ``__main__`` module.
    """
    if not sys.platform.startswith("linux"):
        return
    env = hugetlb_env(dict(os.environ), glibc_version(), thp_mode())
    argv = getattr(sys, "orig_argv", None)
    if env is None or not argv or not sys.executable:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        os.execve(sys.executable, [sys.executable, *argv[1:]], env)
    except OSError:
        return  # could not restart: run as is
