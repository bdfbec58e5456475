"""Fault injection on repair checkpoints (issue 12, Deliver 3): a changed or missing parameter
file and an unknown model setting are CheckpointErrors naming the file or key; a checkpoint
without checksums loads with a warning.

Every test here failed on the code before the fix (checked by running this file against the
old tree). Only the public API is used (``repair_jax.Repairer``, ``repair_jax.CheckpointError``)
except where a test needs the new checksum helpers.
"""

import json
import shutil
from pathlib import Path

import pytest

import repair_jax

SHIPPED = Path(repair_jax.__file__).resolve().parent / "checkpoints"


@pytest.fixture
def copied(tmp_path) -> Path:
    """A copy of the shipped ``tables`` checkpoint (the original is never touched)."""
    dest = tmp_path / "tables"
    shutil.copytree(SHIPPED / "tables", dest)
    return dest


def _largest_param_file(path: Path) -> Path:
    files = [f for f in (path / "params").rglob("*") if f.is_file()]
    return max(files, key=lambda f: f.stat().st_size)


def _edit_config(path: Path, edit) -> None:
    config = json.loads((path / "config.json").read_text())
    edit(config)
    (path / "config.json").write_text(json.dumps(config))


def test_flipped_parameter_byte_is_a_checkpoint_error_naming_the_file(copied):
    """shipped checkpoint with one parameter byte XOR 0x01"""
    target = _largest_param_file(copied)
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x01  # lands in the raw float data: loaded silently as ~6e35 before
    target.write_bytes(bytes(data))
    with pytest.raises(repair_jax.CheckpointError, match=target.name) as err:
        repair_jax.Repairer.from_pretrained(copied)
    assert "sha256" in str(err.value)


def test_missing_parameter_file_is_a_checkpoint_error_naming_the_file(copied):
    """shipped checkpoint with a parameter file deleted"""
    target = next(f for f in sorted((copied / "params").rglob("*")) if f.is_file())
    target.unlink()
    with pytest.raises(repair_jax.CheckpointError, match=f"{target.name}.*missing"):
        repair_jax.Repairer.from_pretrained(copied)


def test_unknown_model_setting_is_a_checkpoint_error_naming_the_key(copied):
    """checkpoint `config.json` with an unknown model setting"""
    _edit_config(copied, lambda c: c["model"]["kwargs"].update(dropout_rate=0.1))
    with pytest.raises(repair_jax.CheckpointError, match="'dropout_rate'"):
        repair_jax.Repairer.from_pretrained(copied)


def test_checkpoint_without_checksums_loads_with_a_warning(copied):
    """checkpoint written before checksums (no `params_sha256` in `config.json`)"""
    _edit_config(copied, lambda c: c.pop("params_sha256", None))
    with pytest.warns(UserWarning, match="no parameter checksums") as caught:
        repairer = repair_jax.Repairer.from_pretrained(copied)
    assert any(copied.name in str(w.message) for w in caught)
    assert repairer.budgets.max_parts == 16  # it loaded


def test_saved_checkpoint_records_and_verifies_checksums(copied, tmp_path):
    """a checkpoint saved by `save_checkpoint` is verified on load"""
    from repair_jax.checkpoint import load_checkpoint, params_checksums, save_checkpoint

    model, params, budgets, config = load_checkpoint(copied)
    saved = save_checkpoint(
        tmp_path / "saved", model_spec=config["model"], params=params, budgets=budgets
    )
    recorded = json.loads((saved / "config.json").read_text())["params_sha256"]
    assert recorded == params_checksums(saved / "params") and len(recorded) > 3
    load_checkpoint(saved)  # verifies cleanly
    target = _largest_param_file(saved)
    target.write_bytes(target.read_bytes()[:-1] + bytes([target.read_bytes()[-1] ^ 0x01]))
    with pytest.raises(repair_jax.CheckpointError, match=target.name):
        load_checkpoint(saved)
