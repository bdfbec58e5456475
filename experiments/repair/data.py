"""Data of the object-repair experiment: the stored training objects and the held-out test
sets (built by the full protocol, cached by every parameter they depend on)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from repair_jax import repair
from repair_jax import segment as segment_lib
from repair_jax.cache import cache_key, cached_entry
from repair_jax.data import datasets, shapes
from repair_jax.parallel import process_map
from repair_jax.parts import Budgets

if TYPE_CHECKING:
    from experiments.repair.run import RepairConfig

FORMAT = "repair-testset-v1"


def training_arrays(config: RepairConfig, cache_dir, *, progress: bool = True) -> dict:
    """The stored training objects (generated ones built once and cached) as arrays for the
    DamageSampler: the ``train_objects`` plain ones, then ``ood_train_objects`` with redundant
    parts (which the sampler damages like any part, and otherwise leaves in place), then
    ``coacd_train_objects`` segmented by CoACD (other objects again), then the objects of
    ``train_meshes`` (a folder of your meshes, :func:`mesh_training_arrays`, read and checked
    first, before anything is built, and read anew at every start: not cached)."""
    # Stored with the full graph whatever config.adjacency (the sampler recomputes the graph).
    b = dataclasses.replace(config.budgets, adjacency="full")
    meshes = mesh_training_arrays(config) if config.train_meshes else None
    parts = []
    sets = (
        (config.train_objects, False, config.train_segmentation, 0),
        (config.ood_train_objects, True, config.train_segmentation, 2000),
        (config.coacd_train_objects, False, "coacd", 4000),
    )
    for count, ood, segmentation, offset in sets:
        if not count:
            continue
        folder = datasets.build_dataset(
            config.split,
            count,
            config.seed + offset,  # other objects than the plain ones
            segmentation,
            b,
            cache_dir=cache_dir,
            workers=config.workers,
            progress=progress,
            ood=ood,
            **({"variety": config.variety} if config.variety != "base" else {}),
        )
        arrays = datasets.load_dataset(folder)._asdict()
        arrays.update(datasets.load_dataset_extras(folder))
        parts.append(arrays)
    if meshes is not None:
        parts.append(meshes)
    if len(parts) == 1:
        return parts[0]
    return {k: np.concatenate([a[k] for a in parts]) for k in parts[0]}


def mesh_training_arrays(config: RepairConfig) -> dict:
    """The stored arrays of the meshes in ``config.train_meshes``: a folder with a
    ``manifest.json`` as ``experiments.real_meshes`` reads it (one entry per object: its file or
    files, class, up axis and how its parts are given), each object loaded cleaned, z-up and
    normalised, its parts as ``experiments.real_meshes`` takes them (``load_entry``'s default:
    one file per part for ``files``, else the connected pieces), then stored as the generated
    objects are (``config.train_segmentation``; seeds from ``config.seed``). Only the entries of the
    split's class (every class for ``all``). An object of one part gives nothing to repair and
    is skipped; what was taken and skipped is printed.

    Raises:
      ValueError: a bad manifest (every problem listed), an object that does not load or pad
        (named), or no usable object of the class.
    """
    from experiments.real_meshes import manifest as manifest_lib

    folder = Path(config.train_meshes)
    classes = datasets.SPLITS[config.split]
    entries = [e for e in manifest_lib.read_manifest(folder) if e.label in classes]
    b = dataclasses.replace(config.budgets, adjacency="full")
    seed = config.seed + 6000  # the meshes' own sampling seeds
    rows, skipped = [], []
    for i, entry in enumerate(entries):
        try:
            obj, _, _ = manifest_lib.load_entry(entry)
        except (ValueError, OSError) as e:
            raise ValueError(f"--train-meshes {folder}: {entry.name}: {e}") from None
        if obj.num_parts < 2:
            skipped.append(entry.name)
            continue
        try:
            rows.append(datasets.object_arrays(obj, i, seed, config.train_segmentation, b))
        except ValueError as e:
            raise ValueError(f"--train-meshes {folder}: {entry.name}: {e}") from None
    if skipped:
        print(f"--train-meshes: skipped {len(skipped)} one-part object(s): {', '.join(skipped)}")
    if not rows:
        raise ValueError(
            f"--train-meshes {folder}: no object of class {' / '.join(classes)} with two or "
            f"more parts ({len(entries)} entries of the class, {len(skipped)} of one part)"
        )
    print(f"--train-meshes: {len(rows)} object(s) from {folder}")
    return {k: np.stack([r[k] for r in rows]) for k in rows[0]}


def _test_example(job) -> repair.RepairBatch:
    split, index, seed, ood, segmentation, budgets, damage = job
    label, obj_seed, extra = datasets.object_spec(split, index, seed, ood)
    obj = shapes.generate(label, obj_seed, extra_parts=extra)
    return repair.make_repair_example(
        obj, obj_seed % (2**31), budgets=budgets, segmentation=segmentation, damage=damage
    )


def test_seed(config: RepairConfig, ood: bool) -> int:
    """Generator seed of the held-out test objects (disjoint from training)."""
    return config.seed + 1000 + (500 if ood else 0)


def _budgets_key(budgets: Budgets) -> dict:
    """The budgets as they enter a test set's key. ``merge_excess`` is left out when True: test
    sets were always built merging (before ``Budgets`` had the field), so their keys stay."""
    key = dataclasses.asdict(budgets)
    if key["merge_excess"]:
        del key["merge_excess"]
    return key


def test_set_filename(config: RepairConfig, segmentation: str, count: int, *, ood: bool) -> str:
    """Cache file name of a test set: a hash of every parameter its contents depend on,
    including, for automatic segmentations, their settings and
    :data:`repair_jax.segment.ALGORITHM_VERSION` (a test set built by older segmentation code is
    rebuilt, not reused)."""
    params = dict(
        format=FORMAT,
        split=config.split,
        count=count,
        seed=test_seed(config, ood),
        ood=ood,
        segmentation=segmentation,
        budgets=_budgets_key(config.budgets),
        damage=dataclasses.asdict(config.damage),
    )
    if segmentation != "gt":
        params["segmentation_config"] = datasets.segmentation_configs(config.split)
        params["segmentation_version"] = segment_lib.ALGORITHM_VERSION
    return f"repair-test-{config.split}-{segmentation}-{cache_key(params)}.npz"


def test_set(
    config: RepairConfig,
    segmentation: str,
    count: int,
    *,
    ood: bool,
    cache_dir,
    progress: bool = True,
) -> repair.RepairBatch:
    """A held-out test set by the full protocol, cached by every parameter it depends on.

    Objects come from seed ``config.seed + 1000`` (disjoint from training); object ``i``'s
    damage is fixed by its own seed, so every model is scored on the same damaged objects.
    The file is a :func:`repair_jax.cache.cached_entry` (atomic, checksummed in
    ``<name>.sha256``, locked while built; a corrupt file is reported and rebuilt).
    """
    seed = test_seed(config, ood)
    path = Path(cache_dir) / test_set_filename(config, segmentation, count, ood=ood)

    def build() -> repair.RepairBatch:
        jobs = [
            (config.split, i, seed, ood, segmentation, config.budgets, config.damage)
            for i in range(count)
        ]
        bar = None
        if progress:
            from tqdm import tqdm

            desc = f"test set {segmentation}{' ood' if ood else ''}"
            bar = tqdm(total=count, desc=desc, unit="obj", leave=False)
        examples = []
        for ex in process_map(_test_example, jobs, workers=config.workers or os.cpu_count() or 1):
            examples.append(ex)
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        return repair.stack(examples)

    return cached_entry(path, build, write=_write_test_set, read=_read_test_set)


def _write_test_set(batch: repair.RepairBatch, f) -> None:
    datasets.write_npz_to(f, batch._asdict())


def _read_test_set(path: Path) -> repair.RepairBatch:
    """A cached test set; every field is read whole (its zip CRC checked), so damage raises."""
    with np.load(path) as data:
        return repair.RepairBatch(*(data[f] for f in repair.RepairBatch._fields))


def test_sets(config: RepairConfig, cache_dir, *, progress: bool = True) -> dict:
    """``{name: RepairBatch}``: ``gt``, ``coacd``, ``crease`` and ``ood_gt`` (those with objects;
    ``gt`` always)."""
    sets = {  # name: (segmentation, objects, out of distribution)
        "gt": ("gt", config.test_objects, False),
        "coacd": ("coacd", config.coacd_test_objects, False),
        "crease": ("crease", config.crease_test_objects, False),
        "ood_gt": ("gt", config.ood_test_objects, True),
    }
    return {
        name: test_set(config, seg, count, ood=ood, cache_dir=cache_dir, progress=progress)
        for name, (seg, count, ood) in sets.items()
        if count or name == "gt"
    }
