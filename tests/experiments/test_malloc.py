"""The experiments' restart with glibc's malloc on transparent huge pages (experiments.malloc)."""

import os
import subprocess
import sys

import pytest

from experiments import malloc

GLIBC_NEW, GLIBC_OLD = (2, 36), (2, 34)


@pytest.mark.parametrize("thp", ["madvise", "always"])
def test_hugetlb_env_adds_the_tunable(thp):
    env = {"PATH": "/bin"}
    new = malloc.hugetlb_env(env, GLIBC_NEW, thp)
    assert new == {"PATH": "/bin", "GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}
    assert env == {"PATH": "/bin"}  # the input is not modified


def test_hugetlb_env_keeps_other_tunables():
    env = {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}
    new = malloc.hugetlb_env(env, GLIBC_NEW, "madvise")
    assert new["GLIBC_TUNABLES"] == "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"


@pytest.mark.parametrize(
    "env, glibc, thp",
    [
        ({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}, GLIBC_NEW, "madvise"),  # the user opts out
        ({"GLIBC_TUNABLES": "x=1:glibc.malloc.hugetlb=2"}, GLIBC_NEW, "madvise"),  # their choice
        ({}, GLIBC_OLD, "madvise"),  # no such tunable before glibc 2.35
        ({}, (1, 99), "madvise"),
        ({}, None, "madvise"),  # not glibc
        ({}, GLIBC_NEW, "never"),  # the kernel gives no huge pages
        ({}, GLIBC_NEW, None),
    ],
)
def test_hugetlb_env_changes_nothing(env, glibc, thp):
    assert malloc.hugetlb_env(env, glibc, thp) is None


@pytest.mark.parametrize(
    "text, mode",
    [
        ("always [madvise] never\n", "madvise"),
        ("[always] madvise never\n", "always"),
        ("always madvise [never]\n", "never"),
        ("garbage\n", None),
    ],
)
def test_thp_mode_reads_the_bracketed_word(tmp_path, text, mode):
    path = tmp_path / "enabled"
    path.write_text(text)
    assert malloc.thp_mode(str(path)) == mode


def test_thp_mode_unreadable(tmp_path):
    assert malloc.thp_mode(str(tmp_path / "missing")) is None


def test_glibc_version_is_a_pair_or_none():
    version = malloc.glibc_version()
    if sys.platform.startswith("linux") and version is None:
        pytest.skip("not glibc (musl?)")
    if version is not None:
        assert len(version) == 2 and version >= (2, 0)


@pytest.mark.parametrize(
    "text, version",
    [("glibc 2.36", (2, 36)), ("glibc 2.35.1", (2, 35)), ("glibc x.y", None), ("", None)],
)
def test_glibc_version_parses_confstr(monkeypatch, text, version):
    monkeypatch.setattr(malloc.os, "confstr", lambda name: text)
    assert malloc.glibc_version() == version


def test_glibc_version_off_glibc(monkeypatch):
    def missing(name):
        raise ValueError(name)  # what os.confstr raises for a name the platform lacks

    monkeypatch.setattr(malloc.os, "confstr", missing)
    assert malloc.glibc_version() is None


CHILD = (
    "import os, sys; print('start', flush=True); "
    "from experiments.malloc import reexec_with_hugetlb; reexec_with_hugetlb(); "
    "print('tunables', os.environ.get('GLIBC_TUNABLES'), 'args', sys.argv[1:])"
)


def _run(env):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, "a", "--b"],
        env={**env, "PYTHONPATH": root},
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return out.stdout.splitlines()


def test_reexec_restarts_once_with_the_tunable_where_it_applies():
    env = {k: v for k, v in os.environ.items() if k != "GLIBC_TUNABLES"}
    expected = None
    if sys.platform.startswith("linux"):
        expected = malloc.hugetlb_env(env, malloc.glibc_version(), malloc.thp_mode())
    lines = _run(env)
    if expected is None:  # nothing to change here: one start, no tunable
        assert lines == ["start", "tunables None args ['a', '--b']"]
    else:  # the process restarted itself once, with its arguments and the tunable
        assert lines == ["start", "start", "tunables glibc.malloc.hugetlb=1 args ['a', '--b']"]


def test_reexec_keeps_the_users_choice():
    env = {**os.environ, "GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}
    assert _run(env) == ["start", "tunables glibc.malloc.hugetlb=0 args ['a', '--b']"]
