"""The methods of the OOD classification experiment (seed section 5.5), over one segmentation's
pool of test objects: :func:`make_pool` and :func:`node_features` (section 4 of
:mod:`experiments.ood_classification.run`'s data path), then :func:`descriptor_kernels` ->
:func:`run_svms` (global SVM and graph kernels), :func:`run_descriptor_network` and
:func:`run_pointnet_network` (graph networks), each recording into a :class:`Tally`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from experiments.ood_classification.presets import (
    ALL_PATHS,
    CLASSES,
    SVM_METHODS,
    OODPreset,
)
from repair_jax.classify import (
    PLACE_SUFFIX,
    UNCLASSIFIED,
    GraphNetConfig,
    ObjectRecord,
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
    rbf_kernel,
    train_graph_ensemble,
    with_placement,
)
from repair_jax.classify.wwl import wwl_kernel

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
