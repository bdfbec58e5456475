"""The out-of-distribution classification experiment (seed section 5.5), one data path:

1. :func:`make_datasets`: the procedural objects of a run (ID pool, OOD sets, FoldingNet set);
2. :func:`prepare_records`: every object sampled, segmented and described
   (:func:`repair_jax.classify.prepare_objects`, cached by :func:`repair_jax.cache.cache_key`);
3. :func:`train_codes`: the FoldingNet trained on the FoldingNet set, codes for every object;
4. :func:`~experiments.ood_classification.methods.make_pool`: per segmentation, the test
   sets' records in one pool, with the objects whose part graph is usable;
   :func:`node_features` per descriptor row;
5. methods (:mod:`experiments.ood_classification.methods`): :func:`descriptor_kernels` ->
   :func:`run_svms` (global SVM and graph kernels), :func:`run_descriptor_network` and
   :func:`run_pointnet_network` (graph networks), each recording into a :class:`Tally`;
6. :func:`make_report`: the report dict that
   :func:`experiments.ood_classification.report.write_report` renders.

:func:`run_ood_experiment` runs them in that order; presets are in
:mod:`experiments.ood_classification.presets`.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import time
from collections.abc import Callable, Sequence

import numpy as np

from experiments.ood_classification.methods import (
    SegmentationPool,
    Tally,
    descriptor_kernels,
    make_pool,
    node_features,
    run_descriptor_network,
    run_pointnet_network,
    run_svms,
    segment_stats,
    split_indices,
    unclassifiable_names,
)
from experiments.ood_classification.presets import (
    CLASSES,
    SEED_REPORTED,
    OODPreset,
)
from repair_jax.cache import cache_key, cached_entry
from repair_jax.classify import (
    ObjectRecord,
    PrepareSettings,
    prepare_objects,
)
from repair_jax.data.shapes import generate_many
from repair_jax.nn.foldingnet import encode, normalize_clouds, train_foldingnet
from repair_jax.segment import ALGORITHM_VERSION

# ---------------------------------------------------------------------------------------------
# 1-3. Objects, prepared records, FoldingNet codes
# ---------------------------------------------------------------------------------------------


def _per_class(total: int, classes: Sequence[str]) -> list[int]:
    base, extra = divmod(total, len(classes))
    return [base + (1 if i < extra else 0) for i in range(len(classes))]


def make_datasets(preset: OODPreset, classes: Sequence[str] = CLASSES) -> dict:
    """The run's objects: ``{"id": [...], "ood": [...], "ood_large": [...], "folding": [...]}``.

    Generator seeds: ID pool 1000 + class, OOD 2000 + class, large OOD 3000 + class, FoldingNet
    set 4000 + class (so the sets never share an object).
    """
    out = {"id": [], "ood": [], "ood_large": [], "folding": []}
    for ci, label in enumerate(classes):
        out["id"] += generate_many(label, preset.id_per_class, 1000 + ci)
        out["folding"] += generate_many(label, preset.folding_per_class, 4000 + ci)
    for key, total, base in (
        ("ood", preset.ood_count, 2000),
        ("ood_large", preset.ood_large_count, 3000),
    ):
        for ci, (label, n) in enumerate(zip(classes, _per_class(total, classes), strict=True)):
            out[key] += generate_many(label, n, base + ci, ood=True)
    return out


def foldingnet_training_clouds(records: Sequence[ObjectRecord]) -> tuple[np.ndarray, np.ndarray]:
    """Normalised gt part clouds and whole clouds of ``records``: ``[C, M, 3]``, ``[C, M]``."""
    pts, masks = [], []
    for r in records:
        s = r.segmentations["gt"]
        pts.append(s.part_points)
        masks.append(s.part_mask)
        pts.append(r.global_points[None])
        masks.append(np.ones((1, r.global_points.shape[0]), bool))
    p, m = np.concatenate(pts), np.concatenate(masks)
    return normalize_clouds(p, m), m


def add_foldingnet_codes(records: Sequence[ObjectRecord], params, model) -> dict:
    """FoldingNet codes ``{id(record): (global [code], {seg: parts [K, code]})}``.

    All clouds are normalised and encoded in one call (fixed chunks: one compilation).
    """
    glob = np.stack([r.global_points for r in records])
    clouds, masks, index = [glob], [np.ones(glob.shape[:2], bool)], []
    offset = len(records)
    for r in records:
        for seg, s in r.segmentations.items():
            index.append((id(r), seg, offset, offset + s.num_parts))
            offset += s.num_parts
            clouds.append(s.part_points)
            masks.append(s.part_mask)
    pts, m = np.concatenate(clouds), np.concatenate(masks)
    codes = encode(params, normalize_clouds(pts, m), m, model=model)
    out = {id(r): (codes[i], {}) for i, r in enumerate(records)}
    for key, seg, a, b in index:
        out[key][1][seg] = codes[a:b]
    return out


def prepare_set(
    preset: OODPreset,
    objects: Sequence,
    key: str,
    settings: PrepareSettings,
    seed: int,
    *,
    cache_dir: str | None,
    log: Callable[[str], None],
) -> list[ObjectRecord]:
    """:func:`repair_jax.classify.prepare_objects` of the set ``key``, loaded from or written
    to ``cache_dir`` (None: no cache) under :func:`repair_jax.cache.cache_key` of the set, the
    settings, the seed, the object names and :data:`repair_jax.segment.ALGORITHM_VERSION`.
    The pickle is a :func:`repair_jax.cache.cached_entry`: written atomically (a kill mid-write
    leaves no partial file), checksummed in ``<name>.sha256``, locked while built; a corrupt
    file is reported with its path and rebuilt."""
    if cache_dir is None:
        return prepare_objects(
            objects, settings, seed=seed, workers=preset.workers, log=log, desc=key
        )
    os.makedirs(cache_dir, exist_ok=True)
    digest = cache_key(
        {
            "set": key,
            "settings": dataclasses.asdict(settings),
            "seed": seed,
            "names": [o.name for o in objects],
            "segment_version": ALGORITHM_VERSION,
        }
    )
    path = os.path.join(cache_dir, f"{preset.name}-{key}-{digest}.pkl")
    loaded = [True]

    def build() -> list[ObjectRecord]:
        loaded[0] = False
        return prepare_objects(
            objects, settings, seed=seed, workers=preset.workers, log=log, desc=key
        )

    out = cached_entry(path, build, write=pickle.dump, read=_read_pickle)
    if loaded[0]:
        log(f"  {key}: loaded from {path}")
    return out


def _read_pickle(path) -> list[ObjectRecord]:
    with open(path, "rb") as f:
        return pickle.load(f)


def prepare_records(
    preset: OODPreset, data: dict, *, cache_dir: str | None, log: Callable[[str], None]
) -> dict[str, list[ObjectRecord]]:
    """Every set of :func:`make_datasets` prepared (:func:`prepare_set`): the ID pool and the
    seed's OOD set with all ``preset.segmentations``, the large OOD set and the FoldingNet set
    with ``"gt"`` only; set seeds 1, 2, 3, 4."""
    full = dataclasses.replace(preset.prepare, segmentations=preset.segmentations)
    gt_only = dataclasses.replace(preset.prepare, segmentations=("gt",))
    sets = (("id", full, 1), ("ood", full, 2), ("ood_large", gt_only, 3), ("folding", gt_only, 4))
    return {
        key: prepare_set(preset, data[key], key, settings, seed, cache_dir=cache_dir, log=log)
        for key, settings, seed in sets
    }


def train_codes(
    preset: OODPreset, recs: dict[str, list[ObjectRecord]], log: Callable[[str], None]
) -> tuple[dict, list]:
    """The FoldingNet (``preset.folding``, seed 0) trained on the ``folding`` set's clouds, and
    the codes of the test sets' objects: ``(codes, [(step, chamfer)])``."""
    clouds, masks = foldingnet_training_clouds(recs["folding"])
    fparams, fhist = train_foldingnet(clouds, masks, config=preset.folding, seed=0)
    codes = add_foldingnet_codes(
        recs["id"] + recs["ood"] + recs["ood_large"], fparams, preset.folding.model()
    )
    fold_curve = [(h["step"], h["loss"]) for h in fhist if h.get("kind") == "train"]
    log(
        f"  foldingnet: {len(clouds)} clouds, chamfer {fold_curve[0][1]:.4f} -> "
        f"{fold_curve[-1][1]:.4f}"
    )
    return codes, fold_curve


def prepare_run(
    preset: OODPreset,
    *,
    classes: Sequence[str] = CLASSES,
    cache_dir: str | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Steps 1-3: the objects of a run, prepared, and the FoldingNet codes.

    Returns:
      ``{"data": make_datasets(...), "recs": {set: [ObjectRecord]}, "codes": FoldingNet codes
      (:func:`add_foldingnet_codes`), "timings": {"prepare_s", "foldingnet_s"}, "fold_curve":
      [(step, loss)]}``.
    """
    data = make_datasets(preset, classes)
    log(
        f"[{preset.name}] objects: id {len(data['id'])}, ood {len(data['ood'])}, "
        f"ood_large {len(data['ood_large'])}, foldingnet {len(data['folding'])}"
    )
    t = time.perf_counter()
    recs = prepare_records(preset, data, cache_dir=cache_dir, log=log)
    timings = {"prepare_s": time.perf_counter() - t}
    log(f"  prepared in {timings['prepare_s']:.0f} s")
    t = time.perf_counter()
    codes, fold_curve = train_codes(preset, recs, log)
    timings["foldingnet_s"] = time.perf_counter() - t
    log(f"  foldingnet trained and applied in {timings['foldingnet_s']:.0f} s")
    return {
        "data": data,
        "recs": recs,
        "codes": codes,
        "timings": timings,
        "fold_curve": fold_curve,
    }


# ---------------------------------------------------------------------------------------------
# 6. The run and its report
# ---------------------------------------------------------------------------------------------


def make_report(
    preset: OODPreset, seeds: Sequence[int], run: dict, tally: Tally, timings: dict
) -> dict:
    """The report dict (``results.json``) of the run so far."""
    classes = tally.classes
    return {
        "preset": dataclasses.asdict(preset),
        "seeds": list(seeds),
        "classes": list(classes),
        "sizes": {k: len(v) for k, v in run["data"].items()}
        | {"train": len(classes) * preset.train_per_class},
        "timings_s": timings,
        "foldingnet_curve": run["fold_curve"],
        "segment_stats": tally.segment_stats,
        "unclassifiable": tally.unclassifiable,
        "path_length_share": tally.path_length_share,
        "accuracy": tally.accuracy,
        "confusion": {"|".join(k): v.tolist() for k, v in tally.confusion.items()},
        "selections": tally.selections,
        "seed_reported": SEED_REPORTED,
    }


def classify_segmentation(
    pool: SegmentationPool,
    splits: dict,
    preset: OODPreset,
    codes: dict,
    tally: Tally,
    *,
    log: Callable[[str], None],
    on_descriptor: Callable[[], None],
) -> None:
    """Every method on one segmentation's pool: per descriptor row the kernels, then per seed
    the SVMs and the descriptor network (``on_descriptor()`` after each row); then the
    PointNet network per seed."""
    tally.segment_stats[pool.seg] = segment_stats(pool)
    log(f"  [{pool.seg}] parts per object: {tally.segment_stats[pool.seg]}")
    tally.unclassifiable[pool.seg] = unclassifiable_names(pool)
    if not pool.ok.all():
        log(
            f"  [{pool.seg}] part graphs with < 2 nodes or no edges (counted wrong): "
            f"{tally.unclassifiable[pool.seg]}"
        )
    for desc in preset.descriptors:
        tk = time.perf_counter()
        feats = node_features(pool.records, desc, pool.seg, codes, pool.where["id"])
        kernels = descriptor_kernels(pool, feats, desc, preset, codes, tally)
        log(
            f"  [{pool.seg}/{desc}] kernels for {len(pool.records)} graphs "
            f"in {time.perf_counter() - tk:.0f} s"
        )
        for seed, split in splits.items():
            run_svms(pool, kernels, desc, seed, split, preset, tally)
            run_descriptor_network(pool, feats, desc, seed, split, preset, tally)
        log(f"  [{pool.seg}/{desc}] done ({time.perf_counter() - tk:.0f} s)")
        on_descriptor()
    tk = time.perf_counter()
    for seed, split in splits.items():
        run_pointnet_network(pool, seed, split, preset, tally)
    log(f"  [{pool.seg}/pointnet] graph network done ({time.perf_counter() - tk:.0f} s)")


def run_ood_experiment(
    preset: OODPreset,
    *,
    seeds: Sequence[int] | None = None,
    log: Callable[[str], None] = print,
    cache_dir: str | None = None,
    on_partial: Callable[[dict], None] | None = None,
) -> dict:
    """Run the whole experiment; returns the report
    (:func:`experiments.ood_classification.report.write_report`).

    Args:
      seeds: override ``preset.seeds``.
      cache_dir: folder for pickled prepared objects (sampling, segmentation, ESF/VFH), keyed
        by the settings and object names, so a rerun skips the preparation. None: no cache.
      on_partial: called with the report so far after every (segmentation, descriptor) stage
        (e.g. to write partial results of a long run).
    """
    t_start = time.perf_counter()
    seeds = tuple(preset.seeds if seeds is None else seeds)
    run = prepare_run(preset, classes=CLASSES, cache_dir=cache_dir, log=log)
    recs, timings = run["recs"], run["timings"]
    test_sets = ["id", "ood"] + (["ood_large"] if recs["ood_large"] else [])
    id_labels = [r.label for r in recs["id"]]
    splits = {s: split_indices(id_labels, preset.train_per_class, s) for s in seeds}
    tally = Tally(CLASSES)

    def partial_report() -> None:
        if on_partial is not None:
            on_partial(make_report(preset, seeds, run, tally, timings))

    t = time.perf_counter()
    for seg in preset.segmentations:
        pool = make_pool(recs, seg, test_sets)
        classify_segmentation(
            pool, splits, preset, run["codes"], tally, log=log, on_descriptor=partial_report
        )
    timings["classify_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    log(f"[{preset.name}] total {timings['total_s']:.0f} s")
    return make_report(preset, seeds, run, tally, timings)
