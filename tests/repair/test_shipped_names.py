"""Shipped checkpoint names: every retired name loads the checkpoint that replaced it, a folder of
that name wins over the alias, and an unknown name is a CheckpointError listing the shipped ones."""

import shutil

import pytest

import repair_jax
from repair_jax.checkpoint import SHIPPED_ALIASES, SHIPPED_DIR, resolve_checkpoint


@pytest.mark.parametrize("old, new", sorted(SHIPPED_ALIASES.items()))
def test_retired_name_resolves_to_its_replacement(old, new):
    assert old not in repair_jax.available_checkpoints()  # retired: no folder of its own
    assert new in repair_jax.available_checkpoints()
    assert resolve_checkpoint(old) == resolve_checkpoint(new) == SHIPPED_DIR / new


def test_a_folder_named_like_an_alias_is_that_folder(tmp_path, monkeypatch):
    old, new = sorted(SHIPPED_ALIASES.items())[0]
    shutil.copytree(SHIPPED_DIR / new, tmp_path / old)
    monkeypatch.chdir(tmp_path)
    assert resolve_checkpoint(old) == tmp_path / old


def test_unknown_name_lists_the_shipped_ones():
    with pytest.raises(repair_jax.CheckpointError, match="shipped: .*chairs"):
        resolve_checkpoint("chairz")
