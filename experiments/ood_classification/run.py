"""The out-of-distribution classification experiment (seed section 5.5), one data path:

1. :func:`make_datasets`: the procedural objects of a run (ID pool, OOD sets, FoldingNet set);
2. :func:`prepare_records`: every object sampled, segmented and described
   (:func:`repair_jax.classify.prepare_objects`, cached by :func:`repair_jax.cache.cache_key`);
3. :func:`train_codes`: the FoldingNet trained on the FoldingNet set, codes for every object;
4. :func:`make_pool`: per segmentation, the test sets' records in one pool, with the objects
   whose part graph is usable; :func:`node_features` per descriptor row;
5. methods: :func:`descriptor_kernels` -> :func:`run_svms` (global SVM and graph kernels),
   :func:`run_descriptor_network` and :func:`run_pointnet_network` (graph networks), each
   recording into a :class:`Tally`;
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

from experiments.ood_classification.presets import (
    ALL_PATHS,
    CLASSES,
    SEED_REPORTED,
    SVM_METHODS,
    OODPreset,
)
from repair_jax.cache import cache_key, cached_entry
from repair_jax.classify import (
    PLACE_SUFFIX,
    UNCLASSIFIED,
    GraphNetConfig,
    ObjectRecord,
    PrepareSettings,
    build_part_graph,
    confusion_matrix,
    fit_precomputed_svm,
    graph_is_classifiable,
    graph_kernel_matrix,
    median_sq_distance,
    pad_graphs,
    part_placement,
    path_length_share,
    predict_graph_network,
    predict_precomputed_svm,
    prepare_objects,
    rbf_kernel,
    train_graph_ensemble,
    with_placement,
)
from repair_jax.classify.wwl import wwl_kernel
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
# 4. One segmentation's pool of test objects, node features
# ---------------------------------------------------------------------------------------------


def pool_sets(sets: dict) -> tuple[list, dict]:
    """The records of ``sets`` (``{name: [ObjectRecord]}``) in one list, and each set's
    indices into it: ``(pool, {name: index array})``."""
    pool = [r for recs in sets.values() for r in recs]
    offs = np.cumsum([0] + [len(recs) for recs in sets.values()])
    return pool, {k: np.arange(offs[i], offs[i + 1]) for i, k in enumerate(sets)}


@dataclasses.dataclass
class SegmentationPool:
    """The test sets' records under one segmentation, pooled (kernels are computed once over
    all of them).

    Fields:
      seg: the segmentation; names: the set names (``"id"`` first); records: ``[N]`` records;
      where: ``{set: index array into records}``; labels: ``[N]`` class names; y: ``[N]``
      class indices; set_of: ``[N]`` set names; ok: ``[N] bool`` usable part graph
      (:func:`repair_jax.classify.graph_is_classifiable`); max_parts: the part budget.
    """

    seg: str
    names: list[str]
    records: list[ObjectRecord]
    where: dict[str, np.ndarray]
    labels: np.ndarray
    y: np.ndarray
    set_of: np.ndarray
    ok: np.ndarray
    max_parts: int

    def segmentations(self) -> list:
        """Every record's :class:`repair_jax.classify.SegmentedObject` of ``seg``."""
        return [r.segmentations[self.seg] for r in self.records]


def make_pool(
    recs: dict[str, list[ObjectRecord]], seg: str, test_sets: Sequence[str], classes=CLASSES
) -> SegmentationPool:
    """The pool of ``test_sets`` (``ood_large`` only with ``"gt"``) under segmentation ``seg``."""
    sets = {k: recs[k] for k in test_sets if seg == "gt" or k != "ood_large"}
    records, where = pool_sets(sets)
    labels = np.array([r.label for r in records])
    set_of = np.empty(len(records), dtype=object)
    for k in sets:
        set_of[where[k]] = k
    return SegmentationPool(
        seg=seg,
        names=list(sets),
        records=records,
        where=where,
        labels=labels,
        y=np.array([classes.index(c) for c in labels]),
        set_of=set_of,
        ok=np.array([graph_is_classifiable(r.segmentations[seg]) for r in records]),
        max_parts=max(r.segmentations[seg].num_parts for r in records),
    )


def segment_stats(pool: SegmentationPool) -> dict:
    """``{set: {"mean_parts", "min_parts", "max_parts"}}`` of the pool's segmentation."""
    out = {}
    for k in pool.names:
        counts = [pool.records[i].segmentations[pool.seg].num_parts for i in pool.where[k]]
        out[k] = {
            "mean_parts": float(np.mean(counts)),
            "min_parts": int(min(counts)),
            "max_parts": int(max(counts)),
        }
    return out


def unclassifiable_names(pool: SegmentationPool) -> dict:
    """``{set: [names of the objects whose part graph is unusable]}``."""
    return {k: [pool.records[i].name for i in pool.where[k] if not pool.ok[i]] for k in pool.names}


def _descriptor(record: ObjectRecord, desc: str, seg: str | None, codes: dict) -> np.ndarray:
    if desc == "foldingnet":
        g, parts = codes[id(record)]
        return g if seg is None else parts[seg]
    if seg is None:
        return getattr(record, f"global_{desc}")
    return getattr(record.segmentations[seg], desc)


def split_indices(
    labels: Sequence[str], train_per_class: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Stratified split of the ID pool: ``train_per_class`` of every class to train, the rest to
    test, drawn by ``default_rng((seed, 17))``."""
    y = np.asarray(labels)
    rng = np.random.default_rng((seed, 17))
    tr, te = [], []
    for c in sorted(set(y.tolist())):
        idx = rng.permutation(np.flatnonzero(y == c))
        if len(idx) <= train_per_class:
            raise ValueError(f"class {c!r} has {len(idx)} objects; need > {train_per_class}")
        tr += idx[:train_per_class].tolist()
        te += idx[train_per_class:].tolist()
    return np.sort(tr), np.sort(te)


def standardize_nodes(
    train_nodes: Sequence[np.ndarray], *sets: Sequence[np.ndarray], mode: str = "dim"
) -> list[list[np.ndarray]]:
    """Centre node descriptors on the training nodes' mean and scale them: ``"dim"`` by each
    dimension's std (z-scores), ``"global"`` by one scale for all dimensions (the root mean
    per-dimension variance), which keeps the descriptor's own geometry (the isotropic distance
    that the gaussian node kernels see).

    Args:
      train_nodes: per graph ``[K_i, D]`` node descriptors (the statistics come from these).
      sets: further lists of ``[K_j, D]`` arrays, transformed the same way.

    Returns:
      ``[train_nodes, *sets]`` transformed (same shapes).
    """
    x = np.concatenate(train_nodes)
    mu = x.mean(0)
    if mode == "dim":
        sd = x.std(0)
        sd = np.where(sd > 1e-6 * max(float(sd.max()), 1e-12), sd, 1.0)
    elif mode == "global":
        sd = max(float(np.sqrt(np.mean(x.var(0)))), 1e-12)
    else:
        raise ValueError(f"mode must be 'dim' or 'global', got {mode!r}")
    return [[(a - mu) / sd for a in s] for s in (train_nodes, *sets)]


def seed_split(pool: SegmentationPool, split: tuple[np.ndarray, np.ndarray]):
    """A seed's training objects (pool indices) and test sets: ``(train, {set: indices})``,
    the ID test set being the rest of the ID pool."""
    tr_id, te_id = split
    evals = {"id": pool.where["id"][te_id], **{k: pool.where[k] for k in pool.names if k != "id"}}
    return pool.where["id"][tr_id], evals


def node_features(pool: Sequence[ObjectRecord], desc: str, seg: str, codes: dict, reference):
    """Node attributes ``[K_i, D]`` of every object in ``pool`` for descriptor row ``desc``
    (``esf``, ``vfh``, ``foldingnet``, any with ``+place``: :func:`with_placement` scaled on the
    ``reference`` indices)."""
    base, placed = desc.removesuffix(PLACE_SUFFIX), desc.endswith(PLACE_SUFFIX)
    feats = [_descriptor(r, base, seg, codes) for r in pool]
    if placed:
        places = [part_placement(r.segmentations[seg], r.points) for r in pool]
        feats = with_placement(feats, places, reference)
    return feats


# ---------------------------------------------------------------------------------------------
# 5. Methods: SVMs on the global descriptor and on graph kernels, graph networks
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Tally:
    """What the methods measured, in the order they measured it (the report's order).

    Fields:
      accuracy: ``{seg or "global": {desc: {method: {set: [accuracy per seed]}}}}``.
      confusion: ``{(seg, desc, method, set): [C, C] counts summed over seeds}``.
      selections: the CV choice of every SVM fit (segmentation, descriptor, method, seed,
        gamma_factor, C, cv_accuracy).
      segment_stats, unclassifiable, path_length_share: per segmentation (and descriptor).
    """

    classes: tuple[str, ...]
    accuracy: dict = dataclasses.field(default_factory=dict)
    confusion: dict = dataclasses.field(default_factory=dict)
    selections: list = dataclasses.field(default_factory=list)
    segment_stats: dict = dataclasses.field(default_factory=dict)
    unclassifiable: dict = dataclasses.field(default_factory=dict)
    path_length_share: dict = dataclasses.field(default_factory=dict)

    def record(self, seg, desc, method, set_name, y_true, y_pred) -> None:
        """One seed's predictions ``y_pred`` (class names or :data:`UNCLASSIFIED`) of a set."""
        acc = float(np.mean(np.asarray(y_true) == np.asarray(y_pred)))
        per_set = self.accuracy.setdefault(seg, {}).setdefault(desc, {}).setdefault(method, {})
        per_set.setdefault(set_name, []).append(acc)
        key = (seg, desc, method, set_name)
        self.confusion[key] = self.confusion.get(key, 0) + confusion_matrix(
            y_true, y_pred, self.classes
        )


def _embed(pool: SegmentationPool, k: np.ndarray) -> np.ndarray:
    """A ``[n_ok, n_ok]`` matrix over the usable graphs as ``[N, N]`` over the pool (NaN
    elsewhere, never read: the SVMs of the graph kernels use usable objects only)."""
    ok_idx = np.flatnonzero(pool.ok)
    full = np.full((len(pool.records), len(pool.records)), np.nan)
    full[np.ix_(ok_idx, ok_idx)] = k
    return full


def descriptor_kernels(
    pool: SegmentationPool, feats: list, desc: str, preset: OODPreset, codes: dict, tally: Tally
) -> dict:
    """Kernel matrices ``{method: {gamma factor: [N, N]}}`` of one descriptor row over the pool.

    GraphHopper and shortest path (local, and all paths unless ``+place``): gaussian node
    kernel, ``gamma = f / median`` squared distance of the ID pool's nodes. WWL:
    ``exp(-f D / median D)`` over the usable ID graphs. Global SVM (unless ``+place``): RBF on
    the whole-cloud descriptor. Also records the all-paths self-similarity by path length.
    """
    placed = desc.endswith(PLACE_SUFFIX)
    where_id, ok_idx = pool.where["id"], np.flatnonzero(pool.ok)
    graphs = [
        build_part_graph(
            pool.records[i].segmentations[pool.seg].adjacency, feats[i], name=pool.records[i].name
        )
        for i in ok_idx
    ]
    g0 = 1.0 / median_sq_distance(np.concatenate([feats[i] for i in where_id]))
    kernels = {}
    for method in ("graphhopper", "shortest_path") + (() if placed else tuple(ALL_PATHS)):
        kernels[method] = {
            f: _embed(
                pool,
                graph_kernel_matrix(
                    graphs,
                    ALL_PATHS.get(method, method),
                    gamma=f * g0,
                    max_hops=None if method in ALL_PATHS else preset.kernel_max_hops,
                    num_blocks=preset.kernel_blocks,
                ),
            )
            for f in preset.gamma_factors
        }
    if not placed:
        tally.path_length_share.setdefault(pool.seg, {})[desc] = path_length_share(
            graphs, pool.labels[ok_idx], pool.set_of[ok_idx], tally.classes, gamma=g0
        )
    dist_ok = graph_kernel_matrix(graphs, "wwl_distance", num_blocks=preset.kernel_blocks)
    id_ok = where_id[pool.ok[where_id]]
    dist_id = _embed(pool, dist_ok)[np.ix_(id_ok, id_ok)]
    med_d = float(np.median(dist_id[np.triu_indices(len(id_ok), 1)]))
    kernels["wwl"] = {
        f: _embed(pool, wwl_kernel(dist_ok, f / max(med_d, 1e-12)))
        for f in preset.wwl_gamma_factors
    }
    if not placed:
        glob = np.stack([_descriptor(r, desc, None, codes) for r in pool.records])
        glob = glob.astype(np.float64)
        rg0 = 1.0 / median_sq_distance(glob[where_id])
        kernels["global_svm"] = {
            f: rbf_kernel(glob, glob, f * rg0) for f in preset.rbf_gamma_factors
        }
    return kernels


def run_svms(
    pool: SegmentationPool,
    kernels: dict,
    desc: str,
    seed: int,
    split: tuple[np.ndarray, np.ndarray],
    preset: OODPreset,
    tally: Tally,
) -> None:
    """Fit every SVM column of :data:`SVM_METHODS` present in ``kernels`` on the seed's
    training objects (CV over the gamma factors and C) and record its test predictions. The
    global SVM runs once (first segmentation) under ``"global"`` and uses every object; the
    graph kernels use objects with a usable graph (the others count as UNCLASSIFIED)."""
    tr, evals = seed_split(pool, split)
    for method in SVM_METHODS:
        is_global = method == "global_svm"
        if (is_global and pool.seg != preset.segmentations[0]) or method not in kernels:
            continue  # the global SVM does not depend on the segmentation; "+place" rows
        ks = kernels[method]
        train = tr if is_global else tr[pool.ok[tr]]
        fitted = fit_precomputed_svm(
            {f: k[np.ix_(train, train)] for f, k in ks.items()},
            pool.labels[train],
            Cs=preset.Cs,
            n_splits=preset.cv_splits,
            seed=seed,
        )
        tally.selections.append(
            {
                "segmentation": pool.seg,
                "descriptor": desc,
                "method": method,
                "seed": seed,
                "gamma_factor": fitted.param,
                "C": fitted.C,
                "cv_accuracy": fitted.cv_accuracy,
            }
        )
        for set_name, idx in evals.items():
            use = idx if is_global else idx[pool.ok[idx]]
            pred = np.full(len(idx), UNCLASSIFIED, dtype=object)
            pred[np.isin(idx, use)] = predict_precomputed_svm(
                fitted, ks[fitted.param][np.ix_(use, train)]
            )
            seg = "global" if is_global else pool.seg
            tally.record(seg, desc, method, set_name, pool.labels[idx], pred)


def fit_predict_graph_network(
    feats, adjacency, y, train_idx, evals: dict, *, max_parts, config, seed, num_classes
) -> dict:
    """Train the descriptor graph network (an ensemble of ``config.ensemble``) on the objects
    ``train_idx`` (node features standardised on their nodes, ``config.standardize``) and
    predict the objects of each ``evals[name]``.

    Args:
      feats: per object ``[K_i, D]`` node descriptors; adjacency: per object ``[K_i, K_i]``
        bool; y: ``[N]`` class indices; train_idx and ``evals[name]``: index arrays into them.
      max_parts: the part budget every graph is padded to (one compiled shape).

    Returns:
      ``{name: [len(evals[name])] predicted class indices}``.
    """
    node_sets = standardize_nodes(
        [feats[i] for i in train_idx],
        *[[feats[i] for i in idx] for idx in evals.values()],
        mode=config.standardize,
    )
    train_b = pad_graphs(
        node_sets[0], [adjacency[i] for i in train_idx], y[train_idx], max_parts=max_parts
    )
    model, params, _ = train_graph_ensemble(
        train_b, num_classes=num_classes, config=config, seed=seed
    )
    out = {}
    for (name, idx), nodes in zip(evals.items(), node_sets[1:], strict=True):
        b = pad_graphs(nodes, [adjacency[i] for i in idx], y[idx], max_parts=max_parts)
        out[name] = predict_graph_network(model, params, b)
    return out


def seed_network_predictions(
    pool: SegmentationPool,
    feats: list,
    split: tuple[np.ndarray, np.ndarray],
    config: GraphNetConfig,
    *,
    seed: int,
    num_classes: int,
) -> tuple[dict, dict, dict]:
    """One seed's descriptor graph network on the pool: trained on the training objects with a
    usable graph, predicting the evaluation objects with one. Returns ``(evals, evals_ok,
    preds)``: ``{set: indices}``, the usable ones of each set, and ``{set: [len(evals_ok[set])]
    int}`` predicted classes."""
    tr, evals = seed_split(pool, split)
    evals_ok = {k: idx[pool.ok[idx]] for k, idx in evals.items()}
    preds = fit_predict_graph_network(
        feats,
        [s.adjacency for s in pool.segmentations()],
        pool.y,
        tr[pool.ok[tr]],
        evals_ok,
        max_parts=pool.max_parts,
        config=config,
        seed=seed,
        num_classes=num_classes,
    )
    return evals, evals_ok, preds


def run_descriptor_network(
    pool: SegmentationPool,
    feats: list,
    desc: str,
    seed: int,
    split: tuple[np.ndarray, np.ndarray],
    preset: OODPreset,
    tally: Tally,
) -> None:
    """The descriptor graph network of one seed (:func:`fit_predict_graph_network` on the
    objects with a usable graph; the others count as UNCLASSIFIED), recorded."""
    evals, evals_ok, preds = seed_network_predictions(
        pool, feats, split, preset.gnn, seed=seed, num_classes=len(tally.classes)
    )
    for set_name, idx in evals.items():
        pred = np.full(len(idx), UNCLASSIFIED, dtype=object)
        pred[np.isin(idx, evals_ok[set_name])] = np.array(tally.classes)[preds[set_name]]
        tally.record(pool.seg, desc, "graph_network", set_name, pool.labels[idx], pred)


def run_pointnet_network(
    pool: SegmentationPool,
    seed: int,
    split: tuple[np.ndarray, np.ndarray],
    preset: OODPreset,
    tally: Tally,
) -> None:
    """The end-to-end graph network of one seed: a PointNet per part on the raw part points
    (``preset.gnn`` with ``pointnet_ensemble`` members and no descriptor noise), recorded as
    descriptor row ``"pointnet"``."""
    segs = pool.segmentations()

    def batch(idx):
        return pad_graphs(
            [segs[i].part_points for i in idx],
            [segs[i].adjacency for i in idx],
            pool.y[idx],
            max_parts=pool.max_parts,
            point_masks=[segs[i].part_mask for i in idx],
        )

    tr, evals = seed_split(pool, split)
    config = dataclasses.replace(
        preset.gnn, ensemble=preset.gnn.pointnet_ensemble, feature_noise=0.0
    )
    model, params, _ = train_graph_ensemble(
        batch(tr[pool.ok[tr]]),
        num_classes=len(tally.classes),
        node_encoder="pointnet",
        config=config,
        seed=seed,
    )
    for set_name, idx in evals.items():
        pred = np.full(len(idx), UNCLASSIFIED, dtype=object)
        pred[pool.ok[idx]] = np.array(tally.classes)[
            predict_graph_network(model, params, batch(idx[pool.ok[idx]]))
        ]
        tally.record(pool.seg, "pointnet", "graph_network", set_name, pool.labels[idx], pred)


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
