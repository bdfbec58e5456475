"""Dataset builds spread over processes or machines: parts, part manifests and the merge.

A dataset (:func:`repair_jax.data.datasets.build_dataset`) is a folder of shard files
``shard-00000.npz, shard-00001.npz, ...`` (``shard_size`` objects each) and a ``manifest.json``.
Every shard file depends on the dataset's parameters and its index only, so any process can
build any of them. A build in ``n`` parts gives part ``i`` the shard files ``j`` with
``j % n == i`` (round robin, so the parts get a similar mix of classes):

* part ``i`` writes only its own shard files and its part manifest
  ``manifest.part-<i>-of-<n>.json`` (``{"params", "part": [i, n], "shards"}``, the entries
  of ``manifest.json``), each atomically (:func:`repair_jax.cache.atomic_write`); no two parts
  write the same file;
* :func:`merge_dataset` checks that the part manifests agree on the parameters (and that these
  hash to the folder's key), that every shard file is listed and matches its sha256, then writes
  ``params.json`` and ``manifest.json`` exactly as a single-process build does and removes the
  part manifests: the folder is then byte for byte the folder of a single-process build.

Locks: a part holds a shared ``flock`` on ``<folder>.lock`` (the lock a whole build and the
merge hold exclusively, :func:`repair_jax.cache.entry_lock`), so parts run side by side while a
whole build or a merge waits for them, and an exclusive lock on ``<folder>.part-<i>-of-<n>.lock``,
so a relaunched part waits for the first and reuses its files. A part that finds shard files of
an interrupted run keeps those that read back. Concurrent parts must use the same ``n`` (a part
of another ``n`` may own the same shard file).

Balanced parts (``claim=True``, ``--claim``; the default under ``jax.distributed``): parts that
share the cache folder take shard files dynamically instead. Each builder claims the next
unclaimed shard file in index order by creating ``<folder>.claims/shard-<j>.npz`` with
``O_CREAT | O_EXCL`` (atomic: exactly one part gets each), builds it, and repeats; its part
manifest lists the shards it claimed. Objects differ in cost (CoACD: 0.3 to 4.3 CPU s each),
so a static split can leave one part idle while another finishes; claimed parts end within
about one shard's build of each other (keep shards small against ``count / n``). A relaunched
part releases its killed run's claims whose file is missing; the merge removes the claims
folder and names the part of a claim whose shard is missing. The merged folder is the same.

Machines without a shared file system: run ``build --shard i/n`` on each, copy every folder's
shard files and part manifests into one folder (``rsync``), and run ``merge`` there. Under
``jax.distributed`` (several processes, a shared cache folder) ``build_dataset`` does all of it
itself: each process builds part ``jax.process_index()`` of ``jax.process_count()``, waits for
the others, process 0 merges, and every process returns the whole dataset.

Command line (prints the dataset folder)::

    python -m repair_jax.data.shards build --split chairs --count 512 --segmentation coacd \\
        --shard 0/2 --workers 1        # on the first machine; --shard 1/2 on the second
    python -m repair_jax.data.shards merge cache/datasets/chairs-coacd-<key>
    # one shared folder: add --claim to every part for balanced parts, then merge as above

Give every process its own core: ``--workers 1`` with ``OMP_NUM_THREADS=1`` per process when
several run on one machine (the worker pool sets ``OMP_NUM_THREADS=1`` in its workers itself).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shutil
import sys
from pathlib import Path

from repair_jax.cache import entry_lock, file_sha256, write_bytes_atomic
from repair_jax.data import datasets
from repair_jax.parallel import process_map

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` as ``(i, n)``; ValueError unless ``0 <= i < n``."""
    try:
        i, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise ValueError(f"shard must be 'i/n' with integers i and n, got {text!r}") from None
    return check_shard((i, n))


def check_shard(shard) -> tuple[int, int]:
    """``(i, n)`` as ints; ValueError unless ``0 <= i < n``."""
    try:
        i, n = (int(v) for v in shard)
    except (TypeError, ValueError):
        raise ValueError(f"shard must be (i, n) or 'i/n', got {shard!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"shard {i}/{n}: need 0 <= i < n")
    return i, n


def resolve_shard(shard) -> tuple[tuple[int, int] | None, bool]:
    """``(part, by_process)`` of :func:`~repair_jax.data.datasets.build_dataset`'s ``shard``.

    ``part`` is ``(i, n)`` with ``n >= 2``, or None for a whole build (``shard`` None in a
    single process, or ``n == 1``). ``by_process``: the part is this process's one
    (``shard`` None under ``jax.distributed`` with several processes).
    """
    if shard is None:
        # Not imported: jax.distributed cannot be initialised (and a build need not import it).
        jax = sys.modules.get("jax")
        if jax is not None and jax.distributed.is_initialized() and jax.process_count() > 1:
            return (jax.process_index(), jax.process_count()), True
        return None, False
    part = parse_shard(shard) if isinstance(shard, str) else check_shard(shard)
    return (part if part[1] > 1 else None), False


def part_manifest_name(i: int, n: int) -> str:
    """The part manifest of part ``i`` of ``n``: ``manifest.part-<i>-of-<n>.json``."""
    return f"manifest.part-{i:05d}-of-{n:05d}.json"


def part_shards(num_shards: int, part: tuple[int, int]) -> list[int]:
    """The shard files of part ``(i, n)``: ``j`` in ``range(num_shards)`` with ``j % n == i``."""
    i, n = part
    return list(range(i, num_shards, n))


@contextlib.contextmanager
def _shared_lock(folder: Path):
    """A shared ``flock`` on ``<folder>.lock``: excludes the holders of
    :func:`repair_jax.cache.entry_lock` on ``folder``, not other shared holders."""
    if fcntl is None:
        yield
        return
    try:
        fd = os.open(folder.with_name(folder.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:  # a read-only cache: as entry_lock
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)


def _has_complete_manifest(folder: Path, params: dict, indices) -> bool:
    """Whether ``folder`` already holds a merged dataset of ``params`` whose shards ``indices``
    match its manifest (checked without changing anything: the merge repairs)."""
    try:
        manifest = datasets._read_manifest(folder)
    except ValueError:
        return False
    if manifest["params"] != json.loads(json.dumps(params)):
        return False
    listed = {entry["file"]: entry["sha256"] for entry in manifest["shards"]}
    for j in indices:
        path = folder / datasets._shard_name(j)
        if not path.exists() or listed.get(path.name) != file_sha256(path):
            return False
    return True


def build_part(
    folder: Path, params: dict, budgets, part, *, workers=None, progress=True, claim=False
) -> Path:
    """Build part ``(i, n)`` of the dataset ``params`` in ``folder``: its shard files and its
    part manifest (nothing, when a merged dataset with these shards is already there).
    ``workers`` and ``progress`` as in :func:`~repair_jax.data.datasets.build_dataset`.

    ``claim``: the parts share ``folder`` and each takes the next shard file that no part has
    claimed (:func:`build_claimed`) instead of the files ``j % n == i``: no part idles while
    another still has several to build.
    """
    i, n = check_shard(part)
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    num_shards = len(datasets.shard_bounds(params["count"], params["shard_size"]))
    part_lock = folder.with_name(f"{folder.name}.part-{i}-of-{n}")
    with _shared_lock(folder), entry_lock(part_lock):
        static = part_shards(num_shards, (i, n))
        if _has_complete_manifest(folder, params, range(num_shards) if claim else static):
            return folder
        folder.mkdir(exist_ok=True)
        desc = f"{folder.name} part {i}/{n}" if progress else None
        if claim:
            mine = build_claimed(folder, params, budgets, (i, n), workers=workers)
        else:
            mine = static
            datasets.build_shards(folder, mine, params, budgets, workers, desc)
        manifest = {
            "params": params,
            "part": [i, n],
            "shards": datasets.shard_entries(folder, params, mine),
        }
        text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
        write_bytes_atomic(folder / part_manifest_name(i, n), text.encode())
    return folder


def claims_folder(folder: Path) -> Path:
    """Where the parts of a claimed build record who builds which shard file:
    ``<folder>.claims/shard-<j>.npz`` (an empty-ish file holding ``"i/n"``), beside the
    dataset folder so that the folder itself only ever holds dataset files."""
    return folder.with_name(folder.name + ".claims")


def _claimant(claim: Path) -> str | None:
    try:
        return claim.read_text().strip()
    except OSError:
        return None


def _try_claim(claims: Path, shard: int, label: str) -> bool:
    """Create the claim of ``shard`` for ``label`` (``"i/n"``); False when a part holds it.
    ``O_CREAT | O_EXCL`` makes the creation atomic, also on a shared (NFS v3+) file system."""
    try:
        fd = os.open(claims / datasets._shard_name(shard), os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        f.write(label + "\n")
    return True


def _claim_loop(job: tuple) -> list[int]:
    """One builder of a claimed part: claim the next free shard file in index order, build
    it, repeat until every shard is claimed; the shards it built."""
    folder, params, budgets, label = job
    folder = Path(folder)
    claims = claims_folder(folder)
    built = []
    for j in range(len(datasets.shard_bounds(params["count"], params["shard_size"]))):
        if (claims / datasets._shard_name(j)).exists() or not _try_claim(claims, j, label):
            continue
        datasets.build_shards(folder, [j], params, budgets, 1, None)
        built.append(j)
    return built


def build_claimed(folder: Path, params: dict, budgets, part, *, workers=None) -> list[int]:
    """Build the shard files that part ``(i, n)`` claims, dynamically; the indices of its
    shards (sorted). The caller holds the part's lock (:func:`build_part`).

    Claims of this part left by a killed run whose shard file is missing or does not read back
    are released first (that run is gone: we hold its lock), so any part may take them. Then
    ``workers`` builders (``None``: one per core) each claim the next unclaimed shard in index
    order (an ``O_EXCL`` create in :func:`claims_folder`) and build it, until none is left.
    Shards of equal size go first and the short last one last, so a part waits at most about
    one shard's build for the others. A killed part's claims wait for that part to be started
    again; :func:`merge_dataset` names them.
    """
    i, n = check_shard(part)
    label = f"{i}/{n}"
    claims = claims_folder(folder)
    claims.mkdir(exist_ok=True)
    for claim in sorted(claims.glob("shard-*.npz")):
        if _claimant(claim) == label and not datasets._unlisted_shard_ok(folder / claim.name):
            claim.unlink()
    workers = (os.cpu_count() or 1) if workers is None else max(int(workers), 1)
    jobs = [(str(folder), params, budgets, label)] * workers
    for _ in process_map(_claim_loop, jobs, workers=workers, ordered=False):
        pass
    return sorted(
        datasets._shard_index(claim.name)
        for claim in claims.glob("shard-*.npz")
        if _claimant(claim) == label
    )


def _read_part_manifests(folder: Path) -> list[tuple[Path, dict]]:
    parts = []
    for path in sorted(folder.glob(datasets.PART_MANIFEST_GLOB)):
        try:
            manifest = json.loads(path.read_text())
            check_shard(manifest["part"])
            for entry in manifest["shards"]:
                if not (isinstance(entry["file"], str) and len(entry["sha256"]) == 64):
                    raise ValueError("bad shard entry")
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path}: not a valid part manifest ({err})") from err
        parts.append((path, manifest))
    return parts


def _merged_params(folder: Path, parts: list[tuple[Path, dict]]) -> dict:
    """The parameters every part manifest records; ValueError unless they agree and hash to
    the folder's key."""
    params = parts[0][1]["params"]
    for path, manifest in parts[1:]:
        if manifest["params"] != params:
            raise ValueError(f"{path}: its parameters differ from those of {parts[0][0].name}")
    try:
        expected = f"{params['split']}-{params['segmentation']}-{datasets.dataset_key(params)}"
        int(params["count"]), int(params["shard_size"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{parts[0][0]}: parameters lack {err}") from None
    if folder.name != expected:
        raise ValueError(f"{folder}: the parts' parameters belong to a folder named {expected}")
    return params


def _missing_parts(folder: Path, parts: list[tuple[Path, dict]], missing: list[str]) -> str:
    """Which ``--shard i/n`` runs would build the ``missing`` shard files: the part that
    claimed one (a claimed build), else the static part ``j % n``."""
    counts = sorted({manifest["part"][1] for _, manifest in parts})
    runs = set()
    for name in missing:
        claimant = _claimant(claims_folder(folder) / name)
        j = datasets._shard_index(name)
        runs |= {f"{claimant} --claim"} if claimant else {f"{j % n}/{n}" for n in counts}
    return ", ".join(f"--shard {r}" for r in sorted(runs))


def _listed_entries(folder: Path, parts: list[tuple[Path, dict]], num_shards: int) -> list:
    """``[(entry, part manifest path)]`` of shard files ``0..num_shards-1``; ValueError when
    parts disagree on an entry, list unknown files, or leave files out."""
    listed = {}
    for path, manifest in parts:
        for entry in manifest["shards"]:
            if listed.setdefault(entry["file"], (entry, path))[0] != entry:
                raise ValueError(
                    f"{path}: its entry of {entry['file']} differs from another part's"
                )
    names = [datasets._shard_name(j) for j in range(num_shards)]
    unknown = sorted(set(listed) - set(names))
    if unknown:
        raise ValueError(f"{folder}: the parts list shards {unknown} that this dataset lacks")
    missing = [name for name in names if name not in listed]
    if missing:
        raise ValueError(
            f"{folder}: shards {missing} are in no part manifest; build them with "
            f"{_missing_parts(folder, parts, missing)}"
        )
    return [listed[name] for name in names]


def _check_shard_files(folder: Path, entries: list, bounds: list[tuple[int, int]]) -> None:
    """ValueError naming the first listed shard file that is missing, differs from its part's
    sha256, or whose count is not its bounds'."""
    for (entry, part_path), (start, stop) in zip(entries, bounds, strict=True):
        shard = folder / entry["file"]
        if entry["count"] != stop - start:
            raise ValueError(f"{part_path}: lists {entry['count']} objects in {shard.name}")
        if not shard.exists() or file_sha256(shard) != entry["sha256"]:
            state = "its sha256 differs from" if shard.exists() else "missing, but listed in"
            raise ValueError(f"{shard}: {state} {part_path.name} (build that part again)")


def merge_dataset(folder: str | os.PathLike) -> Path:
    """Merge the part manifests of a sharded build into ``manifest.json``; returns the folder.

    Afterwards the folder holds exactly the files of a single-process build (``params.json``,
    the shard files, ``manifest.json``, byte for byte). Raises ValueError naming what is wrong:
    no part manifests, parts that disagree on the parameters, shard files that no part lists
    (with the ``--shard i/n`` runs that build them), or that are missing or differ from the
    sha256 their part recorded. A folder already merged (no part manifests, a valid
    ``manifest.json``) is returned as it is.
    """
    folder = Path(folder)
    with entry_lock(folder):
        parts = _read_part_manifests(folder)
        if not parts:
            if (folder / "manifest.json").exists():
                datasets._read_manifest(folder)  # raises when it does not parse
                return folder
            raise ValueError(f"{folder}: no part manifests ({datasets.PART_MANIFEST_GLOB})")
        params = _merged_params(folder, parts)
        bounds = datasets.shard_bounds(params["count"], params["shard_size"])
        entries = _listed_entries(folder, parts, len(bounds))
        _check_shard_files(folder, entries, bounds)
        for stale in folder.glob(".*.tmp"):  # of killed parts: no part runs while we hold this
            stale.unlink()
        datasets.write_params(folder, params)
        datasets.write_manifest(folder, params, [entry for entry, _ in entries])
        for path, _ in parts:
            path.unlink()
        remove_claims(folder)
    return folder


def remove_claims(folder: Path) -> None:
    """Remove the claims of a claimed build (once no part runs: the caller holds
    :func:`repair_jax.cache.entry_lock` on ``folder``)."""
    claims = claims_folder(Path(folder))
    if claims.exists():
        shutil.rmtree(claims)


def _barrier(name: str) -> None:
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices(name)


def build_sharded(
    folder, params, budgets, part, by_process, *, workers=None, progress=True, claim=None
):
    """:func:`build_part`; with ``by_process`` (this process's part under ``jax.distributed``)
    then wait for every process, merge in process 0 and wait again, so that every process
    returns the whole dataset. A part that raises leaves the others waiting at the barrier
    until ``jax.distributed`` reports the process lost. ``claim``: :func:`build_part`'s
    (None: claimed when ``by_process``, whose processes share the folder anyway)."""
    claim = by_process if claim is None else bool(claim)
    build = dict(workers=workers, progress=progress, claim=claim)
    folder = build_part(folder, params, budgets, part, **build)
    if not by_process:
        return folder
    import jax  # imported already: by_process means jax.distributed runs

    _barrier(f"build_dataset {folder.name} parts")
    error = None
    if jax.process_index() == 0:
        try:
            merge_dataset(folder)
        except ValueError as err:  # raised after the barrier, so no process waits forever
            error = err
    _barrier(f"build_dataset {folder.name} merged")
    if error is not None:
        raise error
    if not (folder / "manifest.json").exists():
        raise ValueError(
            f"{folder}: process 0 did not merge the parts (is the cache folder shared by every "
            "process? see process 0's error)"
        )
    return folder


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m repair_jax.data.shards", description=__doc__.splitlines()[0]
    )
    sub = p.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="build a dataset, or one part of it (--shard i/n)")
    build.add_argument("--split", choices=sorted(datasets.SPLITS), required=True)
    build.add_argument("--count", type=int, required=True)
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--segmentation", choices=datasets.SEGMENTATIONS, required=True)
    for field in dataclasses.fields(datasets.Budgets):
        flag = "--" + field.name.replace("_", "-")
        if isinstance(field.default, bool):
            build.add_argument(flag, action=argparse.BooleanOptionalAction, default=field.default)
        else:
            build.add_argument(flag, type=type(field.default), default=field.default)
    build.add_argument("--ood", action="store_true", help="the out-of-distribution variants")
    build.add_argument(
        "--variety", choices=datasets.shapes.VARIETIES, default="base", help="generator variety"
    )
    build.add_argument("--shard-size", type=int, default=32, help="objects per shard file")
    build.add_argument("--cache", default="cache/datasets", help="parent of dataset folders")
    build.add_argument("--workers", type=int, default=None, help="default: one per core")
    build.add_argument("--shard", type=_shard_arg, default=None, help="part i of n, as i/n")
    build.add_argument(
        "--claim",
        action="store_true",
        help="with --shard: the parts share the cache folder and each claims the next free "
        "shard file (balanced) instead of taking the files j %% n == i",
    )
    build.add_argument("--no-progress", action="store_true")
    merge = sub.add_parser("merge", help="merge the parts of a sharded build")
    merge.add_argument("folder", help="the dataset folder holding the parts")
    return p


def _shard_arg(text: str) -> tuple[int, int]:
    try:
        return parse_shard(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def main(argv=None) -> Path:
    """The command line (see the module docstring); prints and returns the dataset folder."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "merge":
            folder = merge_dataset(args.folder)
        else:
            names = [f.name for f in dataclasses.fields(datasets.Budgets)]
            budgets = datasets.Budgets(**{name: getattr(args, name) for name in names})
            folder = datasets.build_dataset(
                args.split,
                args.count,
                args.seed,
                args.segmentation,
                budgets,
                cache_dir=args.cache,
                workers=args.workers,
                ood=args.ood,
                progress=not args.no_progress,
                shard_size=args.shard_size,
                shard=args.shard,
                variety=args.variety,
                claim=args.claim or None,
            )
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(1) from None
    print(folder)
    return folder


if __name__ == "__main__":
    main()
