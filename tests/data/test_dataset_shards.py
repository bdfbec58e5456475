"""Tests for repair_jax.data.shards: a dataset built in parts and merged is, byte for byte, the
dataset of a single-process build; the merge names what is missing or damaged."""

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from repair_jax import parts
from repair_jax.cache import CacheWarning
from repair_jax.data import datasets, shards

BUDGETS = parts.Budgets(num_points=512, max_parts=16, points_per_part=32, adjacency="contact")
# 5 objects of "all" (chair, table, mug alternating) in shards of 2: shard files 0, 1, 2.
ARGS = ("all", 5, 0, "gt", BUDGETS)
OPTIONS = dict(workers=1, progress=False, shard_size=2)
TIMEOUT_S = 240  # every subprocess: import (about 5 s alone, 12 s on a loaded 2-core box) + build


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The single-process build (shard None): its folder."""
    cache = tmp_path_factory.mktemp("single")
    return datasets.build_dataset(*ARGS, cache_dir=cache, **OPTIONS)


def _files(folder: Path) -> dict[str, bytes]:
    """Every file of a dataset folder (temporaries included), name -> bytes."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _build_parts(cache, n: int, order=None) -> Path:
    for i in order if order is not None else range(n):
        folder = datasets.build_dataset(*ARGS, cache_dir=cache, shard=(i, n), **OPTIONS)
    return folder


@pytest.mark.parametrize("n", [2, 3, 4])  # 4: more parts than shard files (part 3 has none)
def test_parts_merged_equal_the_single_process_build(reference, tmp_path, n):
    folder = _build_parts(tmp_path, n, order=reversed(range(n)))
    assert folder.name == reference.name  # the part count is not in the key
    with pytest.raises(ValueError, match="merge"):
        datasets.load_dataset(folder)
    assert shards.merge_dataset(folder) == folder
    single = _files(reference)
    assert sorted(single) == ["manifest.json", "params.json"] + [
        f"shard-0000{j}.npz" for j in range(3)
    ]
    assert _files(folder) == single  # every file, manifest included, byte for byte
    assert shards.merge_dataset(folder) == folder and _files(folder) == single  # idempotent


def test_each_part_writes_only_its_own_files(tmp_path):
    folder = datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard="0/2", **OPTIONS)
    assert sorted(_files(folder)) == [
        shards.part_manifest_name(0, 2),
        "shard-00000.npz",
        "shard-00002.npz",
    ]
    part = json.loads((folder / shards.part_manifest_name(0, 2)).read_text())
    assert part["part"] == [0, 2]
    assert [e["file"] for e in part["shards"]] == ["shard-00000.npz", "shard-00002.npz"]
    assert [e["count"] for e in part["shards"]] == [2, 1]


def test_one_part_of_one_is_the_whole_build(reference, tmp_path):
    folder = datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard=(0, 1), **OPTIONS)
    assert _files(folder) == _files(reference)


def test_merge_names_the_missing_part(tmp_path):
    folder = datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard=(1, 2), **OPTIONS)
    with pytest.raises(ValueError, match=r"shard-00000\.npz.*--shard 0/2"):
        shards.merge_dataset(folder)
    assert not (folder / "manifest.json").exists()
    with pytest.raises(ValueError, match="no part manifests"):
        shards.merge_dataset(tmp_path / "all-gt-0000000000000000")


def test_merge_refuses_a_damaged_shard_and_its_part_rebuilds_it(reference, tmp_path):
    folder = _build_parts(tmp_path, 2)
    shard = folder / "shard-00001.npz"
    data = bytearray(shard.read_bytes())
    # The middle byte lies in array data (the arrays are 44.9 of the 46.4 kB of the file), so a
    # member's CRC-32 no longer matches: the part's read-back check finds it.
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"shard-00001\.npz.*sha256 differs"):
        shards.merge_dataset(folder)
    with pytest.warns(CacheWarning, match=str(shard)):
        datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard=(1, 2), **OPTIONS)
    shards.merge_dataset(folder)
    assert _files(folder) == _files(reference)


def test_merge_refuses_parts_of_other_parameters(tmp_path):
    folder = _build_parts(tmp_path / "a", 2)
    other = datasets.build_dataset(
        "all", 5, 1, "gt", BUDGETS, cache_dir=tmp_path / "b", shard=(1, 2), **OPTIONS
    )
    name = shards.part_manifest_name(1, 2)
    shutil.copy(other / name, folder / name)  # a part of seed 1 in the folder of seed 0
    with pytest.raises(ValueError, match="parameters differ"):
        shards.merge_dataset(folder)
    (folder / shards.part_manifest_name(0, 2)).unlink()
    with pytest.raises(ValueError, match="belong to a folder named"):
        shards.merge_dataset(folder)


def test_whole_build_over_parts_reuses_their_shards(reference, tmp_path):
    folder = _build_parts(tmp_path, 2)
    stamps = {p.name: p.stat().st_mtime_ns for p in folder.glob("shard-*.npz")}
    assert datasets.build_dataset(*ARGS, cache_dir=tmp_path, **OPTIONS) == folder
    assert {p.name: p.stat().st_mtime_ns for p in folder.glob("shard-*.npz")} == stamps
    assert _files(folder) == _files(reference)  # the part manifests are gone
    # A part of a merged dataset writes nothing.
    datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard=(0, 2), **OPTIONS)
    assert _files(folder) == _files(reference)


def _shards_listed(folder: Path, i: int, n: int) -> list[str]:
    part = json.loads((folder / shards.part_manifest_name(i, n)).read_text())
    return [entry["file"] for entry in part["shards"]]


def test_claimed_parts_merged_equal_the_single_process_build(reference, tmp_path):
    # One at a time, the first part claims every shard file and the second finds none left.
    for i in (0, 1):
        folder = datasets.build_dataset(
            *ARGS, cache_dir=tmp_path, shard=(i, 2), claim=True, **OPTIONS
        )
    assert _shards_listed(folder, 0, 2) == [f"shard-0000{j}.npz" for j in range(3)]
    assert _shards_listed(folder, 1, 2) == []
    claims = shards.claims_folder(folder)
    assert sorted(c.name for c in claims.iterdir()) == [f"shard-0000{j}.npz" for j in range(3)]
    assert {c.read_text() for c in claims.iterdir()} == {"0/2\n"}
    shards.merge_dataset(folder)
    assert _files(folder) == _files(reference)
    assert not claims.exists()  # the merge removes the claims beside the folder


def test_a_claimed_part_skips_claimed_shards_and_a_relaunch_builds_its_own(reference, tmp_path):
    # Part 1 claimed shard 1 and was killed before writing it; part 0 builds the others.
    folder = tmp_path / reference.name
    shards.claims_folder(folder).mkdir(parents=True)
    (shards.claims_folder(folder) / "shard-00001.npz").write_text("1/2\n")
    datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard=(0, 2), claim=True, **OPTIONS)
    assert _shards_listed(folder, 0, 2) == ["shard-00000.npz", "shard-00002.npz"]
    assert not (folder / "shard-00001.npz").exists()
    with pytest.raises(ValueError, match=r"shard-00001\.npz.*--shard 1/2 --claim"):
        shards.merge_dataset(folder)
    # Relaunched, part 1 releases its stale claim, claims shard 1 again and builds it.
    datasets.build_dataset(*ARGS, cache_dir=tmp_path, shard=(1, 2), claim=True, **OPTIONS)
    assert _shards_listed(folder, 1, 2) == ["shard-00001.npz"]
    shards.merge_dataset(folder)
    assert _files(folder) == _files(reference)


def test_claims_are_exclusive(tmp_path):
    assert shards._try_claim(tmp_path, 3, "0/2")
    assert not shards._try_claim(tmp_path, 3, "1/2")  # the second claimant loses
    assert (tmp_path / "shard-00003.npz").read_text() == "0/2\n"


def test_shard_arguments():
    assert shards.parse_shard("1/2") == (1, 2)
    assert shards.resolve_shard(None) == (None, False)  # jax.distributed not initialised
    assert shards.resolve_shard("0/1") == (None, False)
    assert shards.resolve_shard((1, 3)) == ((1, 3), False)
    assert shards.part_shards(5, (1, 2)) == [1, 3]
    for bad in ("2/2", "-1/2", "0/0", "1", "a/b", "1/2/3"):
        with pytest.raises(ValueError, match="shard"):
            shards.parse_shard(bad)
    with pytest.raises(ValueError, match="0 <= i < n"):
        datasets.build_dataset(*ARGS, cache_dir="unused", shard=(2, 2), **OPTIONS)


def test_command_line_in_process(reference, tmp_path, capsys):
    common = ["build", "--split", "all", "--count", "5", "--segmentation", "gt"]
    common += ["--num-points", "512", "--points-per-part", "32", "--adjacency", "contact"]
    common += ["--shard-size", "2", "--cache", str(tmp_path), "--workers", "1", "--no-progress"]
    for i in (0, 1):
        folder = shards.main(common + ["--shard", f"{i}/2"])
    assert folder.name == reference.name
    assert shards.main(["merge", str(folder)]) == folder
    assert capsys.readouterr().out.split() == [str(folder)] * 3
    assert _files(folder) == _files(reference)
    with pytest.raises(SystemExit):
        shards.main(common + ["--shard", "2/2"])
    with pytest.raises(SystemExit):  # merging a folder without parts: one error line, exit 1
        shards.main(["merge", str(tmp_path / "nothing")])
    assert "error: " in capsys.readouterr().err


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    return env


def _run_together(commands: list[list[str]], cwd) -> list[str]:
    """Run the commands at the same time; their stdout. Each has TIMEOUT_S; on a failure or a
    timeout every process still running is killed."""
    procs = [
        subprocess.Popen(c, cwd=cwd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for c in commands
    ]
    outs = []
    try:
        for proc in procs:
            out, err = proc.communicate(timeout=TIMEOUT_S)
            assert proc.returncode == 0, err.decode()[-3000:]
            outs.append(out.decode())
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return outs


@pytest.mark.slow  # two processes importing the library at once
@pytest.mark.parametrize("claim", [False, True])
def test_two_processes_of_the_command_line(reference, tmp_path, claim):
    build = [sys.executable, "-m", "repair_jax.data.shards", "build", "--split", "all"]
    build += ["--count", "5", "--segmentation", "gt", "--num-points", "512"]
    build += ["--points-per-part", "32", "--adjacency", "contact", "--shard-size", "1"]
    build += ["--cache", str(tmp_path / "cache"), "--workers", "1", "--no-progress"]
    build += ["--claim"] if claim else []
    outs = _run_together([build + ["--shard", f"{i}/2"] for i in (0, 1)], cwd=tmp_path)
    folders = {Path(tmp_path, out.strip()) for out in outs}
    assert len(folders) == 1
    (folder,) = folders
    listed = [_shards_listed(folder, i, 2) for i in (0, 1)]
    # Every shard file built by exactly one part (claimed: whichever got it first).
    assert sorted(listed[0] + listed[1]) == [f"shard-0000{j}.npz" for j in range(5)]
    shards.merge_dataset(folder)
    single = datasets.build_dataset(
        *ARGS, cache_dir=tmp_path / "single", **dict(OPTIONS, shard_size=1)
    )
    assert _files(folder) == _files(single)


_DISTRIBUTED_SCRIPT = textwrap.dedent(
    """
    import sys

    import jax

    port, process_id, cache = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    jax.distributed.initialize(
        f"localhost:{port}", num_processes=2, process_id=process_id, initialization_timeout=120
    )
    from repair_jax import parts
    from repair_jax.data import datasets

    budgets = parts.Budgets(num_points=512, max_parts=16, points_per_part=32, adjacency="contact")
    folder = datasets.build_dataset(
        "all", 5, 0, "gt", budgets, cache_dir=cache, workers=1, progress=False, shard_size=2
    )
    assert datasets.load_dataset(folder).points.shape[0] == 5
    print(folder)
    jax.distributed.shutdown()
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # two jax.distributed processes on a localhost coordinator
def test_two_jax_distributed_processes_build_and_merge(reference, tmp_path):
    script = tmp_path / "build_part.py"
    script.write_text(_DISTRIBUTED_SCRIPT)
    port, cache = str(_free_port()), str(tmp_path / "cache")
    outs = _run_together(
        [[sys.executable, str(script), port, str(i), cache] for i in (0, 1)], cwd=tmp_path
    )
    folders = {Path(tmp_path, out.strip().splitlines()[-1]) for out in outs}
    assert len(folders) == 1  # both processes return the merged folder
    assert _files(folders.pop()) == _files(reference)
