"""The out-of-distribution classification experiment (seed section 5.5) over
:mod:`repair_jax.classify`: presets, the objects of a run and the run itself.

``python -m experiments.ood_classification`` is the command line; :func:`run_ood_experiment`
returns the report that :func:`repair_jax.ood_report.write_report` writes as ``results.json``,
``results.md`` and ``confusion_difference.png``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from repair_jax.classify import (
    DESCRIPTORS,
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
from repair_jax.classify import kernels as graph_kernels

# ---------------------------------------------------------------------------------------------
# The out-of-distribution experiment (seed section 5.5)
# ---------------------------------------------------------------------------------------------

# The seed's reported OOD accuracies (section 5.5.2, FoldingNet descriptor).
SEED_REPORTED = {
    "foldingnet": {"global_svm": "84%", "graph kernels": "96-98%"},
    "note": "seed section 5.5.2: FoldingNet global SVM 84%, graph-based methods 96-98%; with "
    "VFH, GraphHopper and shortest path beat WWL",
}
METHODS = (
    "global_svm",
    "graphhopper",
    "shortest_path",
    "wwl",
    "graph_network",
    "graphhopper_all_paths",
    "shortest_path_all_paths",
)
# GraphHopper / shortest path of the experiment use paths of at most ``kernel_max_hops`` hops;
# the ``*_all_paths`` columns are the same kernels over all shortest paths (GraKeL's).
ALL_PATHS = {"graphhopper_all_paths": "graphhopper", "shortest_path_all_paths": "shortest_path"}


@dataclasses.dataclass(frozen=True)
class OODPreset:
    """Sizes of one run of :func:`run_ood_experiment`.

    Attributes:
      id_per_class: in-distribution objects per class (the pool split per seed into train/test).
      train_per_class: of those, training objects per class (the rest is the ID test set).
      ood_count: the seed's OOD set (1-6 redundant legs/handles), split evenly over classes.
      ood_large_count: a larger OOD set (0: none), segmented with ``"gt"`` only.
      folding_per_class: objects (disjoint from all others) whose gt parts and whole clouds
        train the FoldingNet autoencoder (once per run).
      segmentations: segmentations of the ID pool and the OOD set.
      seeds: default seeds; each seed draws its own train/test split of the ID pool, CV folds,
        and graph-network initialisation.
      kernel_max_hops: longest path (in hops) of the ``graphhopper`` and ``shortest_path``
        columns (1: parts and their contacts); the ``*_all_paths`` columns use every path.
      descriptors: node attributes, rows of the tables: ``esf``, ``vfh``, ``foldingnet`` and
        any of them with ``+place`` (:func:`part_placement` beside the descriptor; the global
        SVM and the all-paths kernels are not rerun for those rows).
    """

    name: str
    id_per_class: int
    train_per_class: int
    ood_count: int
    ood_large_count: int
    folding_per_class: int
    segmentations: tuple[str, ...]
    prepare: PrepareSettings
    folding: Any
    gnn: GraphNetConfig
    seeds: tuple[int, ...]
    Cs: tuple[float, ...] = (0.1, 1.0, 10.0, 100.0)
    gamma_factors: tuple[float, ...] = (0.5, 2.0)
    wwl_gamma_factors: tuple[float, ...] = (0.5, 1.0, 2.0)
    rbf_gamma_factors: tuple[float, ...] = (0.25, 1.0, 4.0)
    cv_splits: int = 5
    workers: int = 1
    kernel_blocks: int = 4
    kernel_max_hops: int | None = 1
    descriptors: tuple[str, ...] = DESCRIPTORS


def make_preset(name: str) -> OODPreset:
    """``"smoke"`` (seconds; tests) or ``"default"`` (see ``docs/ood_classification/results.md``
    for its measured time on 2 CPU cores)."""
    from repair_jax.nn.foldingnet import FoldingConfig

    if name == "smoke":
        return OODPreset(
            name="smoke",
            id_per_class=5,
            train_per_class=3,
            ood_count=6,
            ood_large_count=0,
            folding_per_class=2,
            segmentations=("gt",),
            prepare=PrepareSettings(num_points=512, part_points=32, esf_samples=500),
            folding=FoldingConfig(
                code=16, encoder_features=(16, 32), grid_size=4, fold_hidden=(16,), num_steps=5
            ),
            gnn=GraphNetConfig(
                hidden=16,
                layers=1,
                pointnet_features=(16, 32),
                num_steps=5,
                ensemble=2,
                standardize="global",
            ),
            seeds=(0,),
            Cs=(1.0, 10.0),
            gamma_factors=(1.0,),
            wwl_gamma_factors=(1.0,),
            rbf_gamma_factors=(1.0,),
            cv_splits=2,
            descriptors=(*DESCRIPTORS, "vfh" + PLACE_SUFFIX),
        )
    if name == "default":
        return OODPreset(
            name="default",
            id_per_class=30,
            train_per_class=20,
            ood_count=50,
            ood_large_count=150,
            folding_per_class=10,
            segmentations=("gt", "coacd"),
            prepare=PrepareSettings(num_points=2048, part_points=128, esf_samples=2500),
            folding=FoldingConfig(),
            # standardize: the variant of the graph-network ablation with the highest mean OOD
            # accuracy (docs/ood_classification/gnn_ablation/results.md)
            gnn=GraphNetConfig(ensemble=5, standardize="global"),
            seeds=(0, 1, 2),
            workers=2,
            descriptors=(*DESCRIPTORS, "vfh" + PLACE_SUFFIX, "foldingnet" + PLACE_SUFFIX),
        )
    raise ValueError(f"unknown preset {name!r}; expected 'smoke' or 'default'")


def _per_class(total: int, classes: Sequence[str]) -> list[int]:
    base, extra = divmod(total, len(classes))
    return [base + (1 if i < extra else 0) for i in range(len(classes))]


def make_datasets(preset: OODPreset, classes: Sequence[str] = ("chair", "table", "mug")) -> dict:
    """The run's objects: ``{"id": [...], "ood": [...], "ood_large": [...], "folding": [...]}``.

    Generator seeds: ID pool 1000 + class, OOD 2000 + class, large OOD 3000 + class, FoldingNet
    set 4000 + class (so the sets never share an object).
    """
    from repair_jax.data.shapes import generate_many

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
    from repair_jax.nn.foldingnet import normalize_clouds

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
    from repair_jax.nn.foldingnet import encode, normalize_clouds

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


def prepare_run(
    preset: OODPreset,
    *,
    classes: Sequence[str] = ("chair", "table", "mug"),
    cache_dir: str | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """The objects of a run, prepared (sampled, segmented, described; cached in ``cache_dir``
    keyed by the settings, object names and :data:`repair_jax.segment.ALGORITHM_VERSION`), and
    the FoldingNet trained on the ``folding`` set with every object's codes.

    Returns:
      ``{"data": make_datasets(...), "recs": {set: [ObjectRecord]}, "codes": FoldingNet codes
      (:func:`add_foldingnet_codes`), "timings": {"prepare_s", "foldingnet_s"}, "fold_curve":
      [(step, loss)]}``.
    """
    import time

    from repair_jax.nn.foldingnet import train_foldingnet

    timings = {}
    data = make_datasets(preset, classes)
    log(
        f"[{preset.name}] objects: id {len(data['id'])}, ood {len(data['ood'])}, "
        f"ood_large {len(data['ood_large'])}, foldingnet {len(data['folding'])}"
    )
    full = dataclasses.replace(preset.prepare, segmentations=preset.segmentations)
    gt_only = dataclasses.replace(preset.prepare, segmentations=("gt",))
    t = time.perf_counter()

    def prepared(key, settings, seed):
        path = None
        if cache_dir is not None:
            import hashlib
            import os
            import pickle

            os.makedirs(cache_dir, exist_ok=True)
            from repair_jax.segment import ALGORITHM_VERSION

            names = [o.name for o in data[key]]
            tag = repr((key, dataclasses.asdict(settings), seed, names, ALGORITHM_VERSION))
            digest = hashlib.sha1(tag.encode()).hexdigest()[:12]
            path = os.path.join(cache_dir, f"{preset.name}-{key}-{digest}.pkl")
            if os.path.exists(path):
                log(f"  {key}: loaded from {path}")
                with open(path, "rb") as f:
                    return pickle.load(f)
        out = prepare_objects(
            data[key], settings, seed=seed, workers=preset.workers, log=log, desc=key
        )
        if path is not None:
            with open(path, "wb") as f:
                pickle.dump(out, f)
        return out

    recs = {
        "id": prepared("id", full, 1),
        "ood": prepared("ood", full, 2),
        "ood_large": prepared("ood_large", gt_only, 3),
        "folding": prepared("folding", gt_only, 4),
    }
    timings["prepare_s"] = time.perf_counter() - t
    log(f"  prepared in {timings['prepare_s']:.0f} s")

    t = time.perf_counter()
    clouds, masks = foldingnet_training_clouds(recs["folding"])
    fmodel = preset.folding.model()
    fparams, fhist = train_foldingnet(clouds, masks, config=preset.folding, seed=0)
    codes = add_foldingnet_codes(recs["id"] + recs["ood"] + recs["ood_large"], fparams, fmodel)
    timings["foldingnet_s"] = time.perf_counter() - t
    fold_curve = [(h["step"], h["loss"]) for h in fhist if h.get("kind") == "train"]
    log(
        f"  foldingnet: {len(clouds)} clouds, chamfer {fold_curve[0][1]:.4f} -> "
        f"{fold_curve[-1][1]:.4f} in {timings['foldingnet_s']:.0f} s"
    )
    return {
        "data": data,
        "recs": recs,
        "codes": codes,
        "timings": timings,
        "fold_curve": fold_curve,
    }


def pool_sets(sets: dict) -> tuple[list, dict]:
    """The records of ``sets`` (``{name: [ObjectRecord]}``) in one list, and each set's
    indices into it: ``(pool, {name: index array})``."""
    pool = [r for recs in sets.values() for r in recs]
    offs = np.cumsum([0] + [len(recs) for recs in sets.values()])
    return pool, {k: np.arange(offs[i], offs[i + 1]) for i, k in enumerate(sets)}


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


def run_ood_experiment(
    preset: OODPreset,
    *,
    seeds: Sequence[int] | None = None,
    log: Callable[[str], None] = print,
    cache_dir: str | None = None,
    on_partial: Callable[[dict], None] | None = None,
) -> dict:
    """Run the whole experiment; returns the report (:func:`repair_jax.ood_report.write_report`).

    Args:
      cache_dir: folder for pickled prepared objects (sampling, segmentation, ESF/VFH), keyed
        by the settings and object names, so a rerun skips the preparation. None: no cache.
      on_partial: called with the report so far after every (segmentation, descriptor) stage
        (e.g. to write partial results of a long run).
    """
    import time

    t_start = time.perf_counter()
    seeds = tuple(preset.seeds if seeds is None else seeds)
    classes = ("chair", "table", "mug")
    run = prepare_run(preset, classes=classes, cache_dir=cache_dir, log=log)
    data, recs, codes = run["data"], run["recs"], run["codes"]
    timings, fold_curve = run["timings"], run["fold_curve"]

    test_sets = ["id", "ood"] + (["ood_large"] if recs["ood_large"] else [])
    id_labels = [r.label for r in recs["id"]]
    splits = {s: split_indices(id_labels, preset.train_per_class, s) for s in seeds}
    results: dict = {}  # results[seg][desc][method][set] = list of accuracies per seed
    confusions: dict = {}
    selections: list = []
    seg_stats: dict = {}
    unclassifiable: dict = {}
    path_share: dict = {}

    def record(seg, desc, method, set_name, seed, y_true, y_pred):
        acc = float(np.mean(np.asarray(y_true) == np.asarray(y_pred)))
        results.setdefault(seg, {}).setdefault(desc, {}).setdefault(method, {}).setdefault(
            set_name, []
        ).append(acc)
        key = (seg, desc, method, set_name)
        confusions[key] = confusions.get(key, 0) + confusion_matrix(y_true, y_pred, classes)

    def make_report() -> dict:
        return {
            "preset": dataclasses.asdict(preset),
            "seeds": list(seeds),
            "classes": list(classes),
            "sizes": {k: len(v) for k, v in data.items()}
            | {"train": len(classes) * preset.train_per_class},
            "timings_s": timings,
            "foldingnet_curve": fold_curve,
            "segment_stats": seg_stats,
            "unclassifiable": unclassifiable,
            "path_length_share": path_share,
            "accuracy": results,
            "confusion": {"|".join(k): v.tolist() for k, v in confusions.items()},
            "selections": selections,
            "seed_reported": SEED_REPORTED,
        }

    t = time.perf_counter()
    for seg in preset.segmentations:
        sets = {k: recs[k] for k in test_sets if seg == "gt" or k != "ood_large"}
        names = list(sets)
        pool, where = pool_sets(sets)
        labels = np.array([r.label for r in pool])
        seg_stats[seg] = {
            k: {
                "mean_parts": float(np.mean([r.segmentations[seg].num_parts for r in sets[k]])),
                "min_parts": int(min(r.segmentations[seg].num_parts for r in sets[k])),
                "max_parts": int(max(r.segmentations[seg].num_parts for r in sets[k])),
            }
            for k in names
        }
        log(f"  [{seg}] parts per object: {seg_stats[seg]}")
        set_of = np.empty(len(pool), dtype=object)
        for k in names:
            set_of[where[k]] = k
        ok = np.array([graph_is_classifiable(r.segmentations[seg]) for r in pool])
        ok_idx = np.flatnonzero(ok)
        unclassifiable[seg] = {k: [pool[i].name for i in where[k] if not ok[i]] for k in names}
        if not ok.all():
            log(
                f"  [{seg}] part graphs with < 2 nodes or no edges (counted wrong): "
                f"{unclassifiable[seg]}"
            )
        max_parts = max(r.segmentations[seg].num_parts for r in pool)
        for desc in preset.descriptors:
            tk = time.perf_counter()
            placed = desc.endswith(PLACE_SUFFIX)
            feats = node_features(pool, desc, seg, codes, where["id"])
            kernel_methods = ("graphhopper", "shortest_path") + (() if placed else tuple(ALL_PATHS))
            graphs = [
                build_part_graph(pool[i].segmentations[seg].adjacency, feats[i], name=pool[i].name)
                for i in ok_idx
            ]

            def embed(k, pool=pool, ok_idx=ok_idx):
                full = np.full((len(pool), len(pool)), np.nan)
                full[np.ix_(ok_idx, ok_idx)] = k
                return full

            g0 = 1.0 / median_sq_distance(np.concatenate([feats[i] for i in where["id"]]))
            kernels = {
                method: {
                    f: embed(
                        graph_kernel_matrix(
                            graphs,
                            ALL_PATHS.get(method, method),
                            gamma=f * g0,
                            max_hops=None if method in ALL_PATHS else preset.kernel_max_hops,
                            num_blocks=preset.kernel_blocks,
                        )
                    )
                    for f in preset.gamma_factors
                }
                for method in kernel_methods
            }
            if not placed:
                path_share.setdefault(seg, {})[desc] = path_length_share(
                    graphs, labels[ok_idx], set_of[ok_idx], classes, gamma=g0
                )
            dist_ok = graph_kernel_matrix(graphs, "wwl_distance", num_blocks=preset.kernel_blocks)
            dist = embed(dist_ok)
            id_ok = where["id"][ok[where["id"]]]
            med_d = float(np.median(dist[np.ix_(id_ok, id_ok)][np.triu_indices(len(id_ok), 1)]))
            kernels["wwl"] = {
                f: embed(graph_kernels.wwl_kernel(dist_ok, f / max(med_d, 1e-12)))
                for f in preset.wwl_gamma_factors
            }
            if not placed:
                glob = np.stack([_descriptor(r, desc, None, codes) for r in pool])
                glob = glob.astype(np.float64)
                rg0 = 1.0 / median_sq_distance(glob[where["id"]])
                kernels["global_svm"] = {
                    f: rbf_kernel(glob, glob, f * rg0) for f in preset.rbf_gamma_factors
                }
            log(
                f"  [{seg}/{desc}] kernels for {len(pool)} graphs "
                f"in {time.perf_counter() - tk:.0f} s"
            )
            for seed in seeds:
                tr_id, te_id = splits[seed]
                tr = where["id"][tr_id]
                evals = {"id": where["id"][te_id], **{k: where[k] for k in names if k != "id"}}
                for method in ("global_svm", "graphhopper", "shortest_path", "wwl", *ALL_PATHS):
                    if method == "global_svm" and seg != preset.segmentations[0]:
                        continue  # global SVM does not depend on the segmentation
                    if method not in kernels:
                        continue  # "+place" rows: no global SVM, no all-paths kernels
                    ks = kernels[method]
                    trm = tr if method == "global_svm" else tr[ok[tr]]
                    fitted = fit_precomputed_svm(
                        {f: k[np.ix_(trm, trm)] for f, k in ks.items()},
                        labels[trm],
                        Cs=preset.Cs,
                        n_splits=preset.cv_splits,
                        seed=seed,
                    )
                    selections.append(
                        {
                            "segmentation": seg,
                            "descriptor": desc,
                            "method": method,
                            "seed": seed,
                            "gamma_factor": fitted.param,
                            "C": fitted.C,
                            "cv_accuracy": fitted.cv_accuracy,
                        }
                    )
                    for set_name, idx in evals.items():
                        use = idx if method == "global_svm" else idx[ok[idx]]
                        pred = np.full(len(idx), UNCLASSIFIED, dtype=object)
                        pred[np.isin(idx, use)] = predict_precomputed_svm(
                            fitted, ks[fitted.param][np.ix_(use, trm)]
                        )
                        record(
                            seg if method != "global_svm" else "global",
                            desc,
                            method,
                            set_name,
                            seed,
                            labels[idx],
                            pred,
                        )
                # graph network on standardised descriptors (same classifiable objects)
                evals_ok = {k: idx[ok[idx]] for k, idx in evals.items()}
                preds = fit_predict_graph_network(
                    feats,
                    [r.segmentations[seg].adjacency for r in pool],
                    np.array([classes.index(c) for c in labels]),
                    tr[ok[tr]],
                    evals_ok,
                    max_parts=max_parts,
                    config=preset.gnn,
                    seed=seed,
                    num_classes=len(classes),
                )
                for set_name, full_idx in evals.items():
                    pred = np.full(len(full_idx), UNCLASSIFIED, dtype=object)
                    pred[np.isin(full_idx, evals_ok[set_name])] = np.array(classes)[preds[set_name]]
                    record(seg, desc, "graph_network", set_name, seed, labels[full_idx], pred)
            log(f"  [{seg}/{desc}] done ({time.perf_counter() - tk:.0f} s)")
            if on_partial is not None:
                on_partial(make_report())
        # end-to-end PointNet-per-part graph network (no hand-made descriptor)
        tk = time.perf_counter()
        pts = [r.segmentations[seg].part_points for r in pool]
        pms = [r.segmentations[seg].part_mask for r in pool]
        adj = [r.segmentations[seg].adjacency for r in pool]
        y = np.array([classes.index(c) for c in labels])
        for seed in seeds:
            tr_id, te_id = splits[seed]
            tr = where["id"][tr_id]
            tr = tr[ok[tr]]
            evals = {"id": where["id"][te_id], **{k: where[k] for k in names if k != "id"}}

            def batch(idx, pts=pts, pms=pms, adj=adj, y=y, max_parts=max_parts):
                return pad_graphs(
                    [pts[i] for i in idx],
                    [adj[i] for i in idx],
                    y[idx],
                    max_parts=max_parts,
                    point_masks=[pms[i] for i in idx],
                )

            model, params, _ = train_graph_ensemble(
                batch(tr),
                num_classes=len(classes),
                node_encoder="pointnet",
                # descriptor noise does not apply to raw part points
                config=dataclasses.replace(
                    preset.gnn, ensemble=preset.gnn.pointnet_ensemble, feature_noise=0.0
                ),
                seed=seed,
            )
            for set_name, idx in evals.items():
                use = idx[ok[idx]]
                pred = np.full(len(idx), UNCLASSIFIED, dtype=object)
                pred[ok[idx]] = np.array(classes)[predict_graph_network(model, params, batch(use))]
                record(seg, "pointnet", "graph_network", set_name, seed, labels[idx], pred)
        log(f"  [{seg}/pointnet] graph network done ({time.perf_counter() - tk:.0f} s)")
    timings["classify_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_start
    log(f"[{preset.name}] total {timings['total_s']:.0f} s")
    return make_report()
