"""Cached datasets of procedural objects as sharded ``.npz`` files of padded parts.

``build_dataset(split, count, seed, segmentation, budgets)`` generates ``count`` objects
(:mod:`repair_jax.data.shapes`), samples a cloud on each (:mod:`repair_jax.data.sampling`),
segments it (:func:`repair_jax.segment.segment`), pads it (:func:`repair_jax.parts.pad_parts`)
and writes the results in shards under ``cache_dir/<split>-<segmentation>-<key>/``, ``key`` a
hash of every parameter and of :data:`FORMAT_VERSION`. Shards are built in parallel worker
processes (:func:`repair_jax.parallel.process_map`), each written atomically
(:func:`repair_jax.cache.atomic_write`: a unique temporary file, fsync, rename), so an
interrupted build resumes from the shards it finished. Object ``i`` uses seeds derived from
``(seed, i)`` only, and the zip members are written in a fixed order with a fixed timestamp, so
the same parameters give byte-identical shards. ``manifest.json`` (written last) lists the
shards and their sha256.

Several processes or machines: ``build_dataset(..., shard=(i, n))`` (or ``python -m
repair_jax.data.shards build ... --shard i/n``) builds only the shard files ``j % n == i`` (or,
with ``claim=True`` / ``--claim`` and a shared folder, the next shard files that no other part
has claimed) and a part manifest, and :func:`repair_jax.data.shards.merge_dataset` writes the
``manifest.json`` of a single-process build, byte for byte. Under ``jax.distributed`` every
process builds its part by itself (claimed) and process 0 merges (:mod:`repair_jax.data.shards`).

Reliability: a build holds :func:`repair_jax.cache.entry_lock` on the folder
(``<folder>.lock`` beside it), so concurrent builders of one dataset wait for each other and
the later ones reuse the result. A build that finds the folder verifies it first: a
``manifest.json`` that does not parse, a listed shard that is missing or whose sha256 differs
from the manifest, or an unlisted shard (of an interrupted build) that does not read back is
reported with its path (:class:`repair_jax.cache.CacheWarning`) and rebuilt. Loading
(:func:`load_dataset`) checks every shard's sha256 against the manifest and raises a
``ValueError`` naming the shard when it differs (``build_dataset`` repairs it).

What a shard holds (``S`` objects; ``M = budgets.num_points``, ``P``, ``N`` the part budgets), all
in the undamaged object, so that a damage applied later knows where every point belongs:

* the :class:`~repair_jax.parts.PartBatch` fields with a leading ``[S]``: ``points [S, P, N, 3]``,
  ``point_mask``, ``part_mask``, ``centers``, ``adjacency``, ``num_parts``, ``point_index``;
* ``part_gt_ids [S, P, N] int32``: the ground-truth part of every slot (-1 for padded parts);
* ``cloud [S, M, 3] float32``, ``cloud_gt_ids [S, M] int32`` and ``cloud_seg_ids [S, M] int32``:
  the raw sampled cloud, its ground-truth part ids and the segmentation the parts came from;
* ``label [S] int32`` (index into ``shapes.CLASSES``), ``gt_num_parts [S] int32``,
  ``object_seed [S] int64``, ``extra_parts [S] int32`` (redundant parts of the OOD variants).

``variety="real"`` builds the objects of ``shapes.generate(..., variety="real")`` (the part
granularities of real meshes); ``params.json`` then records ``"variety"``. A base build records
no variety, so its key is the key from before varieties existed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from repair_jax import parts as parts_lib
from repair_jax import segment as segment_lib
from repair_jax.cache import (
    atomic_write,
    cache_key,
    entry_lock,
    file_sha256,
    warn_corrupt,
    write_bytes_atomic,
)
from repair_jax.data import sampling, shapes
from repair_jax.parallel import process_map

FORMAT_VERSION = "datasets-v1"
SPLITS = {"chairs": ("chair",), "tables": ("table",), "mugs": ("mug",), "all": shapes.CLASSES}
SEGMENTATIONS = ("gt", "coacd")
_PART_FIELDS = parts_lib.PartBatch._fields
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: The part manifests of a sharded build (:mod:`repair_jax.data.shards`).
PART_MANIFEST_GLOB = "manifest.part-*-of-*.json"


#: The budgets type of a dataset: :class:`repair_jax.parts.Budgets` (one type for datasets and
#: the repair task). Its ``dataclasses.asdict`` is part of the dataset key.
Budgets = parts_lib.Budgets


def _derived_seed(*values: int) -> int:
    return int(np.random.SeedSequence([int(v) for v in values]).generate_state(1)[0])


def object_spec(
    split: str, index: int, seed: int, ood: bool, variety: str = "base"
) -> tuple[str, int, int]:
    """``(label, object_seed, extra_parts)`` of object ``index`` of a split.

    Classes of ``"all"`` alternate (chair, table, mug, chair, ...); object ``j`` of a class is
    object ``j`` of ``shapes.generate_many(label, count, seed, ood=ood, variety=variety)``
    (the seeds do not depend on ``variety``; it is validated here).
    """
    _check_variety(variety)
    labels = SPLITS[split]
    label = labels[index % len(labels)]
    j = index // len(labels)
    extra = int(np.random.default_rng([int(seed), j, 7]).integers(1, 7)) if ood else 0
    return label, shapes.object_seed(seed, j), extra


def _check_variety(variety: str) -> None:
    if variety not in shapes.VARIETIES:
        raise ValueError(f"unknown variety {variety!r}; expected one of {shapes.VARIETIES}")


def segmentation_configs(split: str) -> dict:
    """The CoACD settings of every class of a split, ``{label: settings dict}`` (cache keys)."""
    return {lab: dataclasses.asdict(segment_lib.config_for(lab)) for lab in SPLITS[split]}


def _params(split, count, seed, segmentation, budgets, ood, shard_size, variety="base") -> dict:
    """The build parameters (the key's input). ``variety`` is recorded only when it is not
    ``"base"``, so the keys of base datasets are those from before varieties existed."""
    coacd = segmentation_configs(split) if segmentation == "coacd" else None
    out = {
        "version": FORMAT_VERSION,
        "split": split,
        "count": int(count),
        "seed": int(seed),
        "segmentation": segmentation,
        "coacd": coacd,
        "budgets": dataclasses.asdict(budgets),
        "ood": bool(ood),
        "shard_size": int(shard_size),
    }
    if segmentation != "gt":
        out["segmentation_version"] = segment_lib.ALGORITHM_VERSION
    if variety != "base":
        out["variety"] = variety
    return out


def dataset_key(params: dict) -> str:
    """Hash of the build parameters: the cache folder's name suffix
    (:func:`repair_jax.cache.cache_key`, 16 hex characters)."""
    return cache_key(params)


def build_object(
    split: str,
    index: int,
    seed: int,
    segmentation: str,
    budgets: Budgets,
    ood: bool,
    variety: str = "base",
):
    """All stored arrays of one object (no leading dimension); see the module docstring.
    ``variety``: the generator variety (``shapes.generate``)."""
    label, obj_seed, extra = object_spec(split, index, seed, ood, variety)
    obj = shapes.generate(label, obj_seed, extra_parts=extra, variety=variety)
    return object_arrays(obj, index, seed, segmentation, budgets, object_seed=obj_seed, extra=extra)


def object_arrays(
    obj,
    index: int,
    seed: int,
    segmentation: str,
    budgets: Budgets,
    *,
    object_seed: int = -1,
    extra: int = 0,
):
    """All stored arrays of one object, generated or loaded (no leading dimension; see the
    module docstring): its cloud sampled and segmented with seeds derived from ``(seed,
    index)``, padded to ``budgets``. ``object_seed``: the generator seed (-1: not generated);
    ``extra``: its redundant parts. Errors name the object."""
    if obj.label not in shapes.CLASSES:
        raise ValueError(f"{obj.name}: class {obj.label!r} is not one of {shapes.CLASSES}")
    cloud, gt_ids = sampling.sample_surface_points(
        obj, budgets.num_points, _derived_seed(seed, index, 1)
    )
    seg_ids = segment_lib.segment(obj, cloud, method=segmentation, gt_part_ids=gt_ids)
    try:
        batch = parts_lib.pad_parts(
            cloud,
            seg_ids,
            max_parts=budgets.max_parts,
            points_per_part=budgets.points_per_part,
            seed=_derived_seed(seed, index, 2),
            adjacency=budgets.adjacency,
            contact_tol=budgets.contact_tol,
            merge_excess=budgets.merge_excess,
        )
    except ValueError as err:
        raise ValueError(f"{obj.name}: {err}") from err
    part_gt = np.where(batch.point_index >= 0, gt_ids[np.maximum(batch.point_index, 0)], -1)
    out = {name: np.asarray(value) for name, value in batch._asdict().items()}
    out.update(
        part_gt_ids=part_gt.astype(np.int32),
        cloud=cloud.astype(np.float32),
        cloud_gt_ids=gt_ids.astype(np.int32),
        cloud_seg_ids=seg_ids.astype(np.int32),
        label=np.asarray(shapes.CLASSES.index(obj.label), np.int32),
        gt_num_parts=np.asarray(obj.num_parts, np.int32),
        object_seed=np.asarray(object_seed, np.int64),
        extra_parts=np.asarray(extra, np.int32),
    )
    return out


def write_npz_to(f, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as ``.npz`` bytes (readable by ``np.load``) to the seekable binary file
    ``f``, with sorted members and a fixed timestamp, so equal arrays give equal bytes."""
    with zipfile.ZipFile(f, "w", compression=zipfile.ZIP_STORED) as zf:
        for key in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[key]), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE), buf.getvalue())


def write_npz_deterministic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` to ``path`` by :func:`write_npz_to`, atomically
    (:func:`repair_jax.cache.atomic_write`: a unique temporary file beside it, fsync, rename),
    so concurrent writers never collide and a reader never sees a partial file."""
    atomic_write(path, lambda f: write_npz_to(f, arrays))


def _shard_name(i: int) -> str:
    return f"shard-{i:05d}.npz"


def _shard_index(name: str) -> int:
    """The inverse of :func:`_shard_name`."""
    return int(name.split("-")[1].split(".")[0])


def _build_shard(job: tuple) -> tuple[int, int]:
    folder, shard, start, stop, split, seed, segmentation, budgets, ood, variety = job
    objects = [
        build_object(split, i, seed, segmentation, budgets, ood, variety)
        for i in range(start, stop)
    ]
    arrays = {key: np.stack([o[key] for o in objects]) for key in objects[0]}
    write_npz_deterministic(Path(folder) / _shard_name(shard), arrays)
    return shard, stop - start


def build_dataset(
    split: str,
    count: int,
    seed: int,
    segmentation: str,
    budgets: Budgets,
    *,
    cache_dir: str | os.PathLike = "cache/datasets",
    workers: int | None = None,
    ood: bool = False,
    progress: bool = True,
    shard_size: int = 32,
    shard: tuple[int, int] | str | None = None,
    variety: str = "base",
    claim: bool | None = None,
) -> Path:
    """Build (or finish, or reuse) a cached dataset; returns its folder.

    Args:
      split: ``"chairs"``, ``"tables"``, ``"mugs"`` or ``"all"`` (classes alternate).
      count: number of objects.
      seed: base seed; object ``i`` depends on ``(seed, i)`` only.
      segmentation: ``"gt"`` or ``"coacd"`` (per-class settings of ``segment.config_for``).
      budgets: :class:`repair_jax.parts.Budgets` (its fields are part of the key).
      cache_dir: parent folder of the dataset folders.
      workers: worker processes (``None``: one per CPU core; 1: in this process).
      ood: the out-of-distribution variants (1 to 6 redundant legs or handles).
      progress: show a tqdm bar over objects.
      shard_size: objects per shard (part of the key).
      shard: ``(i, n)`` or ``"i/n"``: build only part ``i`` of ``n`` (the shard files ``j`` with
        ``j % n == i``) and its part manifest; :func:`repair_jax.data.shards.merge_dataset` then
        writes ``manifest.json`` once every part is there. ``None``: the whole dataset, or, when
        ``jax.distributed`` is initialised with several processes, this process's part, then a
        merge by process 0 (a shared ``cache_dir``), so every process returns the whole
        dataset. ``n == 1`` is the whole build. Not part of the key: the files do not depend
        on it (:mod:`repair_jax.data.shards`).
      variety: the generator variety (``shapes.VARIETIES``): ``"base"`` or ``"real"`` (the part
        granularities of real meshes, :mod:`repair_jax.data.variety`). Part of the key only
        when it is not ``"base"`` (base keys are unchanged).
      claim: how the parts of ``shard`` share the shard files. True: they share ``cache_dir``
        and each claims the next shard file that no part has (an ``O_EXCL`` claim file), so
        the parts finish together; False: part ``i`` takes the files ``j % n == i`` (no shared
        folder needed). None (default): True for the parts of ``jax.distributed`` processes,
        False for an explicit ``shard``. The files do not depend on it.
    """
    if split not in SPLITS:
        raise ValueError(f"build_dataset: split must be one of {sorted(SPLITS)}, got {split!r}")
    if segmentation not in SEGMENTATIONS:
        raise ValueError(
            f"build_dataset: segmentation must be one of {SEGMENTATIONS}, got {segmentation!r}"
        )
    if int(count) != count or count < 1:
        raise ValueError(f"build_dataset: count must be a positive integer, got {count!r}")
    if shard_size < 1:
        raise ValueError(f"build_dataset: shard_size must be positive, got {shard_size}")
    if variety not in shapes.VARIETIES:
        raise ValueError(
            f"build_dataset: variety must be one of {shapes.VARIETIES}, got {variety!r}"
        )
    from repair_jax.data import shards as shards_lib  # imports this module: not at the top

    part, by_process = shards_lib.resolve_shard(shard)
    params = _params(split, count, seed, segmentation, budgets, ood, shard_size, variety)
    folder = Path(cache_dir) / f"{split}-{segmentation}-{dataset_key(params)}"
    folder.parent.mkdir(parents=True, exist_ok=True)
    if part is not None:
        build = dict(workers=workers, progress=progress, claim=claim)
        return shards_lib.build_sharded(folder, params, budgets, part, by_process, **build)
    with entry_lock(folder):
        if _verified_manifest(folder, params):
            return folder
        folder.mkdir(exist_ok=True)
        for stale in folder.glob(".*.tmp"):  # of killed builds: this build holds the lock
            stale.unlink()
        write_params(folder, params)
        indices = range(len(shard_bounds(count, shard_size)))
        build_shards(folder, indices, params, budgets, workers, folder.name if progress else None)
        write_manifest(folder, params, shard_entries(folder, params, indices))
        # Part manifests of sharded builds are now redundant (this build holds the lock).
        for part_manifest in folder.glob(PART_MANIFEST_GLOB):
            part_manifest.unlink()
        shards_lib.remove_claims(folder)
    return folder


def shard_bounds(count: int, shard_size: int) -> list[tuple[int, int]]:
    """``[(start, stop)]`` of every shard file's objects, in shard-file order."""
    return [(s, min(s + shard_size, count)) for s in range(0, count, shard_size)]


def build_shards(folder: Path, indices, params: dict, budgets, workers, desc: str | None) -> None:
    """Build the shard files ``indices`` of the dataset ``params`` in ``folder`` that are not
    there; a shard left by an unfinished build that reads back is kept
    (:func:`_unlisted_shard_ok`). ``workers`` as in :func:`build_dataset`; a tqdm bar named
    ``desc`` over these shards' objects unless ``desc`` is None."""
    bounds = shard_bounds(params["count"], params["shard_size"])
    indices = list(indices)
    todo = [i for i in indices if not _unlisted_shard_ok(folder / _shard_name(i))]
    split, seed, segmentation = params["split"], params["seed"], params["segmentation"]
    variety = params.get("variety", "base")
    jobs = [
        (str(folder), i, *bounds[i], split, seed, segmentation, budgets, params["ood"], variety)
        for i in todo
    ]
    total = sum(bounds[i][1] - bounds[i][0] for i in indices)
    done = total - sum(bounds[i][1] - bounds[i][0] for i in todo)
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    _run_shard_jobs(jobs, workers, total, done, desc)


def shard_entries(folder: Path, params: dict, indices) -> list[dict]:
    """The manifest entries (``file``, ``count``, ``sha256``) of the shard files ``indices``."""
    bounds = shard_bounds(params["count"], params["shard_size"])
    return [
        {
            "file": _shard_name(i),
            "count": bounds[i][1] - bounds[i][0],
            "sha256": file_sha256(folder / _shard_name(i)),
        }
        for i in indices
    ]


def write_params(folder: Path, params: dict) -> None:
    """Write ``params.json`` (sorted keys, one-space indent) atomically."""
    params_text = json.dumps(params, indent=1, sort_keys=True) + "\n"
    write_bytes_atomic(folder / "params.json", params_text.encode())


def write_manifest(folder: Path, params: dict, shards: list[dict]) -> None:
    """Write ``manifest.json`` (``{"params", "shards"}``, sorted keys, one-space indent: equal
    datasets give equal bytes) atomically."""
    manifest_text = json.dumps({"params": params, "shards": shards}, indent=1, sort_keys=True)
    write_bytes_atomic(folder / "manifest.json", (manifest_text + "\n").encode())


def _run_shard_jobs(jobs: list, workers: int, count: int, done: int, desc: str | None) -> None:
    """Build the shards of ``jobs`` in ``workers`` processes, with a tqdm bar over the
    ``count`` objects (``done`` already built) unless ``desc`` is None."""
    bar = None
    if desc is not None:
        from tqdm import tqdm

        bar = tqdm(total=count, initial=done, desc=desc, unit="obj")
    try:
        for _, n in process_map(_build_shard, jobs, workers=workers, ordered=False):
            if bar is not None:
                bar.update(n)
    finally:
        if bar is not None:
            bar.close()


def _read_manifest(folder: Path) -> dict:
    """The parsed ``manifest.json`` of ``folder``; ValueError naming it when it is missing or
    does not parse as a manifest."""
    path = folder / "manifest.json"
    if not path.exists():
        if any(folder.glob(PART_MANIFEST_GLOB)):
            raise ValueError(
                f"{folder}: no manifest.json, but part manifests of a sharded build: merge them "
                f"(python -m repair_jax.data.shards merge {folder})"
            )
        raise ValueError(f"{folder}: no manifest.json (not a dataset, or its build did not finish)")
    try:
        manifest = json.loads(path.read_text())
        for entry in manifest["shards"]:
            if not (isinstance(entry["file"], str) and len(entry["sha256"]) == 64):
                raise ValueError("bad shard entry")
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a valid manifest ({type(err).__name__}: {err})") from err
    return manifest


def _verified_manifest(folder: Path, params: dict) -> bool:
    """Whether ``folder`` holds a complete dataset of ``params`` whose shards match the sha256
    of its manifest. Damage is reported (CacheWarning, with the path) and removed: a bad
    manifest, a shard that differs from it; the build then redoes what is missing."""
    path = folder / "manifest.json"
    if not path.exists():
        return False
    try:
        manifest = _read_manifest(folder)
        if manifest["params"] != json.loads(json.dumps(params)):
            raise ValueError("its parameters are not those of the folder's key")
    except ValueError as err:
        warn_corrupt(path, str(err).removeprefix(f"{path}: "))
        path.unlink()
        return False
    ok = True
    for entry in manifest["shards"]:
        shard = folder / entry["file"]
        if not shard.exists():
            warn_corrupt(shard, "missing, but listed in manifest.json")
            ok = False
        elif file_sha256(shard) != entry["sha256"]:
            warn_corrupt(shard, "its sha256 differs from manifest.json")
            shard.unlink()
            ok = False
    if not ok:
        path.unlink()
    return ok


def _unlisted_shard_ok(shard: Path) -> bool:
    """Whether a shard left by an unfinished build reads back (every member's CRC); one that
    does not is reported (CacheWarning) and removed."""
    if not shard.exists():
        return False
    try:
        with zipfile.ZipFile(shard) as zf:
            bad = zf.testzip()
        if bad is not None:
            raise ValueError(f"bad CRC-32 of member {bad}")
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
        warn_corrupt(shard, err)
        shard.unlink()
        return False
    return True


def _load_arrays(path: str | os.PathLike) -> dict[str, np.ndarray]:
    folder = Path(path)
    manifest = _read_manifest(folder)
    shards = []
    for entry in manifest["shards"]:
        shard = folder / entry["file"]
        if not shard.exists():
            raise ValueError(
                f"{shard}: missing, but listed in manifest.json (build_dataset rebuilds it)"
            )
        data = shard.read_bytes()
        if hashlib.sha256(data).hexdigest() != entry["sha256"]:
            raise ValueError(
                f"{shard}: its sha256 differs from manifest.json (corrupt; build_dataset "
                "rebuilds it)"
            )
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            shards.append({key: npz[key] for key in npz.files})
    return {key: np.concatenate([s[key] for s in shards]) for key in shards[0]}


def load_dataset(path: str | os.PathLike) -> parts_lib.PartBatch:
    """The padded parts of a built dataset: a PartBatch with a leading ``[B]`` on every field."""
    arrays = _load_arrays(path)
    return parts_lib.PartBatch(*(arrays[name] for name in _PART_FIELDS))


def load_dataset_extras(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Everything else a dataset stores, ``[B, ...]`` each: ``part_gt_ids``, ``cloud``,
    ``cloud_gt_ids``, ``cloud_seg_ids``, ``label``, ``gt_num_parts``, ``object_seed``,
    ``extra_parts`` (see the module docstring)."""
    arrays = _load_arrays(path)
    return {key: value for key, value in arrays.items() if key not in _PART_FIELDS}
