"""Part-graph object classification (seed section 5.5): part graphs, kernel SVMs, a graph network.

Pipeline for one object (host numpy, :func:`prepare_object`):

1. :func:`sample_object`: area-uniform surface points with face normals and ground-truth part ids.
2. segmentation (:func:`repair_jax.segment.segment`, ``"gt"`` or ``"coacd"``) -> a segment id
   per point; :func:`split_parts` checks that every segment holds points.
3. :func:`contact_adjacency`: segments ``i, j`` are joined when some point of ``i`` lies within
   ``tolerance`` of some point of ``j`` (default :func:`contact_tolerance`: 3x the median
   nearest-neighbour spacing of the cloud).
4. descriptors per segment (ESF, VFH; FoldingNet codes are added later from the padded part
   clouds) and of the whole cloud (the global baseline).

A part graph is :class:`repair_jax.graph_kernels.AttributedGraph` (nodes = segments, node
attributes = descriptors, edges = contact). :func:`build_part_graph` requires **at least two
nodes** for every graph method (a one-node "graph" is an unsegmented object and every graph kernel
degenerates to a node kernel; the shortest-path kernel of a graph without edges is 0, so
:func:`graph_kernel_matrix` also requires an edge for ``"shortest_path"``), non-empty parts and
finite descriptors; each violation is a ValueError naming the problem.

Classifiers:

* :func:`fit_precomputed_svm` / :func:`predict_precomputed_svm`: scikit-learn ``SVC(kernel=
  "precomputed")``; ``C`` and a kernel parameter (a gamma) chosen by ``GridSearchCV`` with a
  ``StratifiedKFold`` on the training rows only.
* :func:`graph_kernel_matrix`: GraphHopper, shortest-path-attr or WWL kernels over a list of
  graphs, cosine-normalised (``K_ij / sqrt(K_ii K_jj)``; WWL is ``exp(-gamma D)``, already 1 on
  the diagonal), computed in blocks of graphs of similar size.
* :class:`PartGraphClassifier`: node encoder (an MLP on the descriptors, or a PointNet per part on
  the part's points), :class:`repair_jax.part_graph.GraphConv` layers, a masked max over parts and
  a class head; trained with optax by :func:`train_graph_network`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy.spatial import cKDTree
from sklearn.model_selection import GridSearchCV, StratifiedKFold
from sklearn.svm import SVC

from repair_jax import descriptors, graph_kernels
from repair_jax.graph_kernels import AttributedGraph
from repair_jax.models import PointNet
from repair_jax.part_graph import GraphConv
from repair_jax.segment import segment
from repair_jax.shapes import PartedObject, validate_mesh
from repair_jax.train import create_train_state, fit, make_train_step

DESCRIPTORS = ("esf", "vfh", "foldingnet")
# Node attributes "<descriptor>+place": the descriptor beside the part's placement in the object
# (:func:`part_placement`), each block scaled to a unit median squared distance.
PLACE_SUFFIX = "+place"
UNCLASSIFIED = "<unclassified>"  # the prediction for an object whose part graph is unusable
GRAPH_KERNELS = ("graphhopper", "shortest_path", "wwl")

# ---------------------------------------------------------------------------------------------
# Sampling, parts, contact graph
# ---------------------------------------------------------------------------------------------


def sample_object(
    obj: PartedObject, num_points: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform surface points of all parts with their face normals and part ids.

    Returns:
      ``points [N, 3] float32``, ``normals [N, 3] float32`` (unit, outward face normals),
      ``part_ids [N] int32`` (index into ``obj.part_names``). Deterministic in ``seed``.
    """
    if int(num_points) != num_points or num_points < 1:
        raise ValueError(f"num_points must be a positive integer, got {num_points!r}")
    tris, normals, part = [], [], []
    for i, (name, mesh) in enumerate(zip(obj.part_names, obj.meshes, strict=True)):
        validate_mesh(mesh, where=f"{obj.name or 'object'}/{name}")
        tris.append(np.asarray(mesh.triangles, np.float64))
        normals.append(np.asarray(mesh.face_normals, np.float64))
        part.append(np.full(len(mesh.faces), i, np.int32))
    tri, nrm, part = np.concatenate(tris), np.concatenate(normals), np.concatenate(part)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cdf = np.cumsum(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1))
    rng = np.random.default_rng(seed)
    face = np.minimum(
        np.searchsorted(cdf, rng.random(num_points) * cdf[-1], side="right"), len(cdf) - 1
    )
    uv = rng.random((num_points, 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    pts = tri[face, 0] + uv[:, :1] * e1[face] + uv[:, 1:] * e2[face]
    return pts.astype(np.float32), nrm[face].astype(np.float32), part[face]


def split_parts(segment_ids: np.ndarray, num_segments: int | None = None) -> list[np.ndarray]:
    """Point indices of every segment ``0..K-1``. ``segment_ids: [N] int``.

    Raises:
      ValueError: a segment without points ("parts without points"), negative ids.
    """
    ids = np.asarray(segment_ids).reshape(-1)
    if ids.size == 0:
        raise ValueError("no points: every part is empty")
    if ids.min() < 0:
        raise ValueError("segment ids must be non-negative")
    k = int(ids.max()) + 1 if num_segments is None else int(num_segments)
    counts = np.bincount(ids, minlength=k)
    empty = np.flatnonzero(counts[:k] == 0)
    if empty.size:
        raise ValueError(f"part(s) {empty.tolist()} have no points (of {k} parts)")
    return [np.flatnonzero(ids == i) for i in range(k)]


def contact_tolerance(points: np.ndarray, factor: float = 3.0) -> float:
    """``factor`` x the median nearest-neighbour distance of ``points: [N, 3]``."""
    pts = np.asarray(points, np.float64)
    if len(pts) < 2:
        raise ValueError("contact_tolerance needs at least 2 points")
    dist, _ = cKDTree(pts).query(pts, k=2)
    return float(factor * np.median(dist[:, 1]))


def contact_adjacency(
    points: np.ndarray, segment_ids: np.ndarray, *, tolerance: float | None = None
) -> np.ndarray:
    """Contact graph of the segments: ``[K, K] bool``, symmetric, no self-loops.

    Segments ``i != j`` are adjacent when a point of ``i`` and a point of ``j`` lie within
    ``tolerance`` (euclidean; None: :func:`contact_tolerance`).

    Args:
      points: ``[N, 3]`` float; segment_ids: ``[N] int`` in ``0..K-1``, every id used.
    """
    pts = np.asarray(points, np.float64)
    ids = np.asarray(segment_ids).reshape(-1)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) != len(ids):
        raise ValueError(
            f"points [N, 3] and segment_ids [N] expected, got {pts.shape}, {ids.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain NaN or inf")
    k = len(split_parts(ids))
    tol = contact_tolerance(pts) if tolerance is None else float(tolerance)
    if not tol > 0:
        raise ValueError(f"tolerance must be positive, got {tol}")
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
    adj = np.zeros((k, k), bool)
    if len(pairs):
        a, b = ids[pairs[:, 0]], ids[pairs[:, 1]]
        cross = a != b
        adj[a[cross], b[cross]] = True
        adj[b[cross], a[cross]] = True
    return adj


def build_part_graph(
    adjacency: np.ndarray, features: np.ndarray, *, min_nodes: int = 2, name: str = "graph"
) -> AttributedGraph:
    """A part graph from its contact adjacency ``[K, K] bool`` and descriptors ``[K, d]``.

    Raises:
      ValueError: fewer than ``min_nodes`` nodes (default 2: every graph method here needs at
        least two parts), NaN/inf descriptors, shape mismatches; the message starts with
        ``name``.
    """
    feats = np.asarray(features, np.float64)
    if feats.ndim == 2 and not np.all(np.isfinite(feats)):
        bad = np.flatnonzero(~np.all(np.isfinite(feats), axis=1)).tolist()
        raise ValueError(f"{name}: descriptors of part(s) {bad} contain NaN or inf")
    try:
        return graph_kernels.validate_graph((adjacency, feats), min_nodes=min_nodes)
    except ValueError as err:
        raise ValueError(f"{name}: {err}") from None


# ---------------------------------------------------------------------------------------------
# Per-object preparation (runs in worker processes)
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PrepareSettings:
    """How :func:`prepare_object` samples, segments and describes an object.

    Attributes:
      num_points: surface points per object.
      part_points: point budget of each padded part cloud (FoldingNet, graph network input) and
        of the global FoldingNet cloud; larger parts are subsampled (seeded).
      esf_samples: ESF triplets per cloud (PCL: 20000).
      contact_factor: contact tolerance in median point spacings.
      segmentations: which segmentations to compute (``"gt"``, ``"coacd"``).
      seed: sampling seed (per object: ``(seed, object index)`` is used by the caller).
    """

    num_points: int = 2048
    part_points: int = 128
    esf_samples: int = 4000
    contact_factor: float = 3.0
    segmentations: tuple[str, ...] = ("gt", "coacd")
    seed: int = 0


@dataclasses.dataclass
class SegmentedObject:
    """One segmentation of an object and its part descriptors.

    Fields:
      segment_ids: ``[N] int32``; adjacency: ``[K, K] bool``.
      esf: ``[K, 640]``, vfh: ``[K, 308]`` float32 part descriptors.
      part_points: ``[K, M, 3] float32`` part clouds in object coordinates (padded);
      part_mask: ``[K, M] bool``.
    """

    segment_ids: np.ndarray
    adjacency: np.ndarray
    esf: np.ndarray
    vfh: np.ndarray
    part_points: np.ndarray
    part_mask: np.ndarray

    @property
    def num_parts(self) -> int:
        return int(self.adjacency.shape[0])


@dataclasses.dataclass
class ObjectRecord:
    """Everything the classifiers need about one object (computed once per run).

    Fields:
      name, label: from the object; points ``[N, 3]``; global_esf ``[640]``, global_vfh
      ``[308]``; global_points ``[M, 3]`` (subsampled cloud for the global FoldingNet code);
      segmentations: ``{method: SegmentedObject}``.
    """

    name: str
    label: str
    points: np.ndarray
    global_esf: np.ndarray
    global_vfh: np.ndarray
    global_points: np.ndarray
    segmentations: dict[str, SegmentedObject]


def _subsample(idx: np.ndarray, budget: int, rng: np.random.Generator) -> np.ndarray:
    return idx if len(idx) <= budget else np.sort(rng.choice(idx, budget, replace=False))


def _pad_cloud(points: np.ndarray, budget: int) -> tuple[np.ndarray, np.ndarray]:
    out = np.zeros((budget, 3), np.float32)
    mask = np.zeros(budget, bool)
    out[: len(points)] = points
    mask[: len(points)] = True
    return out, mask


def describe_parts(
    points: np.ndarray,
    normals: np.ndarray,
    segment_ids: np.ndarray,
    *,
    settings: PrepareSettings,
    seed: int,
) -> SegmentedObject:
    """Contact graph, ESF/VFH descriptors and padded clouds of the segments of one cloud."""
    parts = split_parts(segment_ids)
    adj = contact_adjacency(
        points, segment_ids, tolerance=contact_tolerance(points, settings.contact_factor)
    )
    rng = np.random.default_rng((seed, 1))
    esf, vfh, clouds, masks = [], [], [], []
    for i, idx in enumerate(parts):
        if len(idx) < 3:
            raise ValueError(f"part {i} has {len(idx)} point(s); descriptors need at least 3")
        p, n = points[idx], normals[idx]
        esf.append(descriptors.esf(p, seed=seed + i, num_samples=settings.esf_samples))
        vfh.append(descriptors.vfh(p, n))
        c, m = _pad_cloud(points[_subsample(idx, settings.part_points, rng)], settings.part_points)
        clouds.append(c)
        masks.append(m)
    return SegmentedObject(
        segment_ids=np.asarray(segment_ids, np.int32),
        adjacency=adj,
        esf=np.asarray(esf, np.float32),
        vfh=np.asarray(vfh, np.float32),
        part_points=np.stack(clouds),
        part_mask=np.stack(masks),
    )


def prepare_object(obj: PartedObject, settings: PrepareSettings, seed: int) -> ObjectRecord:
    """Sample, segment (every method in ``settings.segmentations``) and describe one object."""
    points, normals, gt = sample_object(obj, settings.num_points, seed)
    segs = {}
    for method in settings.segmentations:
        ids = segment(obj, points, method=method, gt_part_ids=gt)
        segs[method] = describe_parts(points, normals, ids, settings=settings, seed=seed)
    rng = np.random.default_rng((seed, 2))
    glob = points[_subsample(np.arange(len(points)), settings.part_points, rng)]
    return ObjectRecord(
        name=obj.name,
        label=obj.label,
        points=points,
        global_esf=descriptors.esf(points, seed=seed, num_samples=settings.esf_samples).astype(
            np.float32
        ),
        global_vfh=descriptors.vfh(points, normals).astype(np.float32),
        global_points=_pad_cloud(glob, settings.part_points)[0],
        segmentations=segs,
    )


def _prepare_task(args):
    obj, settings, seed = args
    return prepare_object(obj, settings, seed)


def prepare_objects(
    objects: Sequence[PartedObject],
    settings: PrepareSettings,
    *,
    seed: int = 0,
    workers: int = 1,
    log: Callable[[str], None] | None = None,
    desc: str = "objects",
) -> list[ObjectRecord]:
    """:func:`prepare_object` for every object (object ``i`` uses seed ``seed * 100003 + i``),
    in ``workers`` spawned processes when ``workers > 1``."""
    tasks = [(o, settings, seed * 100003 + i) for i, o in enumerate(objects)]
    out: list[ObjectRecord] = []
    step = max(1, len(tasks) // 5)

    def note(i):
        if log is not None and ((i + 1) % step == 0 or i + 1 == len(tasks)):
            log(f"  {desc}: {i + 1}/{len(tasks)} prepared")

    if workers <= 1 or len(tasks) < 2:
        for i, t in enumerate(tasks):
            out.append(_prepare_task(t))
            note(i)
        return out
    import concurrent.futures
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        for i, rec in enumerate(pool.map(_prepare_task, tasks, chunksize=2)):
            out.append(rec)
            note(i)
    return out


# ---------------------------------------------------------------------------------------------
# Kernels and SVMs
# ---------------------------------------------------------------------------------------------


def median_sq_distance(x: np.ndarray, max_rows: int = 2000, seed: int = 0) -> float:
    """Median squared euclidean distance between distinct rows of ``x: [n, d]`` (a subsample
    of ``max_rows`` rows); the scale of RBF/gaussian gammas (``gamma = factor / median``)."""
    x = np.asarray(x, np.float64)
    if len(x) < 2:
        raise ValueError("median_sq_distance needs at least 2 rows")
    if len(x) > max_rows:
        x = x[np.random.default_rng(seed).choice(len(x), max_rows, replace=False)]
    sq = np.sum(x * x, 1)
    d = np.maximum(sq[:, None] + sq[None] - 2 * x @ x.T, 0.0)[np.triu_indices(len(x), 1)]
    med = float(np.median(d))
    return med if med > 0 else float(np.mean(d)) or 1.0


def rbf_kernel(x: np.ndarray, y: np.ndarray, gamma: float) -> np.ndarray:
    """``exp(-gamma |x_i - y_j|^2)``, ``x: [A, d]``, ``y: [B, d]`` -> ``[A, B]``."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    sq = np.sum(x * x, 1)[:, None] + np.sum(y * y, 1)[None] - 2 * x @ y.T
    return np.exp(-gamma * np.maximum(sq, 0.0))


def normalize_kernel(k: np.ndarray) -> np.ndarray:
    """Cosine normalisation of a square kernel matrix, ``K_ij / sqrt(K_ii K_jj)``.

    Raises ValueError when a diagonal entry is not positive (a graph whose self-similarity is 0,
    e.g. a graph without edges under the shortest-path kernel).
    """
    d = np.diag(k).astype(np.float64)
    if np.any(~(d > 0)):
        bad = np.flatnonzero(~(d > 0)).tolist()[:10]
        raise ValueError(f"kernel diagonal is not positive for graph(s) {bad}")
    s = np.sqrt(d)
    return k / s[:, None] / s[None, :]


def _size_blocks(sizes: np.ndarray, num_blocks: int) -> list[np.ndarray]:
    order = np.argsort(sizes, kind="stable")
    return [b for b in np.array_split(order, min(num_blocks, len(order))) if len(b)]


def graph_kernel_matrix(
    graphs: Sequence[AttributedGraph],
    kernel: str,
    *,
    gamma: float = 1.0,
    max_hops: int | None = None,
    wwl_iterations: int = 3,
    num_blocks: int = 4,
) -> np.ndarray:
    """Kernel (GraphHopper, shortest path) or WWL distance matrix of all ``graphs``, ``[G, G]``.

    ``kernel="graphhopper"`` / ``"shortest_path"``: gaussian node kernel of width ``gamma``,
    cosine-normalised (:func:`normalize_kernel`); ``max_hops`` (None: all shortest paths, as
    GraKeL) restricts both to paths of at most that many hops (see
    :func:`repair_jax.graph_kernels.graphhopper_kernel`). ``kernel="wwl_distance"``: the raw WWL
    distance matrix (turn it into kernels with :func:`repair_jax.graph_kernels.wwl_kernel` for
    any gamma). Graphs are sorted by node count and the matrix is computed in
    ``num_blocks x num_blocks`` blocks, each padded only to its own largest graph (same values,
    less padding work).

    Raises:
      ValueError: a graph with fewer than two nodes; for ``"shortest_path"`` a graph without
        edges (its self-kernel is 0).
    """
    for i, g in enumerate(graphs):
        build_part_graph(g.adjacency, g.features, name=f"graph {i}")
        if kernel == "shortest_path" and not np.any(g.adjacency):
            raise ValueError(f"graph {i} has no edges; the shortest-path kernel needs one")
    fns = {
        "graphhopper": partial(graph_kernels.graphhopper_kernel, gamma=gamma, max_hops=max_hops),
        "shortest_path": partial(
            graph_kernels.shortest_path_attr_kernel, gamma=gamma, max_hops=max_hops
        ),
        "wwl_distance": partial(graph_kernels.wwl_distance_matrix, iterations=wwl_iterations),
    }
    if kernel not in fns:
        raise ValueError(f"kernel must be one of {sorted(fns)}, got {kernel!r}")
    fn = fns[kernel]
    sizes = np.array([g.features.shape[0] for g in graphs])
    blocks = _size_blocks(sizes, num_blocks)
    out = np.zeros((len(graphs), len(graphs)))
    for bi, a in enumerate(blocks):
        ga = [graphs[i] for i in a]
        for b in blocks[bi:]:
            if b is a:
                k = fn(ga)
            else:
                k = fn(ga, [graphs[i] for i in b])
            out[np.ix_(a, b)] = k
            out[np.ix_(b, a)] = k.T
    return out if kernel == "wwl_distance" else normalize_kernel(out)


def path_length_share(
    graphs: Sequence[AttributedGraph],
    labels: Sequence[str],
    sets: Sequence[str],
    classes: Sequence[str],
    *,
    gamma: float,
) -> dict:
    """Where the (all-paths) GraphHopper self-similarity of a graph comes from, by path length.

    For every graph, ``k_b(G, G) / k(G, G)`` over hop counts ``b`` (gaussian node kernel of width
    ``gamma``, :func:`repair_jax.graph_kernels.graphhopper_kernel` with ``by_length``); the mean
    over the graphs of each (set, class).

    Returns:
      ``{set: {class: [share of 0-hop, 1-hop, ... paths]}}`` (lists padded to a common length).
    """
    shares = []
    for g in graphs:
        k = graph_kernels.graphhopper_kernel([g], gamma=gamma, by_length=True)[0, 0]
        shares.append(k / k.sum())
    width = max(len(x) for x in shares)
    shares = np.array([np.pad(x, (0, width - len(x))) for x in shares])
    labels, sets = np.asarray(labels), np.asarray(sets)
    out: dict = {}
    for set_name in dict.fromkeys(sets.tolist()):
        for c in classes:
            m = (sets == set_name) & (labels == c)
            if m.any():
                out.setdefault(set_name, {})[c] = shares[m].mean(0).round(4).tolist()
    return out


@dataclasses.dataclass
class SVMFit:
    """A fitted precomputed-kernel SVM and its selection.

    Fields:
      param: the chosen kernel parameter (key of the kernel mapping); C: chosen C;
      cv_accuracy: mean CV accuracy of the choice; model: the refitted ``SVC``;
      cv_table: ``{(param, C): mean CV accuracy}`` over the whole grid.
    """

    param: Any
    C: float
    cv_accuracy: float
    model: SVC
    cv_table: dict


def fit_precomputed_svm(
    train_kernels: Mapping[Any, np.ndarray],
    labels: np.ndarray,
    *,
    Cs: Sequence[float] = (0.1, 1.0, 10.0, 100.0),
    n_splits: int = 5,
    seed: int = 0,
) -> SVMFit:
    """``SVC(kernel="precomputed")`` with ``C`` and the kernel parameter chosen by cross-validation.

    Args:
      train_kernels: ``{param: [T, T] kernel matrix among the training examples}`` (e.g. one
        per gamma); only training rows are ever used, so the test set takes no part in the
        selection.
      labels: ``[T]`` class labels.
      Cs: the C grid. n_splits: StratifiedKFold folds (reduced to the smallest class count,
        at least 2). seed: fold shuffling seed.

    Returns:
      :class:`SVMFit`; ties are broken by grid order (first param, then smallest C).
    """
    y = np.asarray(labels)
    if len(train_kernels) == 0:
        raise ValueError("train_kernels is empty")
    _, counts = np.unique(y, return_counts=True)
    if len(counts) < 2:
        raise ValueError("need at least two classes to train an SVM")
    folds = min(n_splits, int(counts.min()))
    if folds < 2:
        raise ValueError("every class needs at least 2 training examples for cross-validation")
    cv = StratifiedKFold(folds, shuffle=True, random_state=seed)
    best = None
    table = {}
    for param, k in train_kernels.items():
        k = np.asarray(k, np.float64)
        if k.shape != (len(y), len(y)):
            raise ValueError(f"kernel for {param!r} has shape {k.shape}, expected {(len(y),) * 2}")
        if not np.all(np.isfinite(k)):
            raise ValueError(f"kernel for {param!r} contains NaN or inf")
        search = GridSearchCV(SVC(kernel="precomputed"), {"C": list(Cs)}, cv=cv, refit=True)
        search.fit(k, y)
        for c, s in zip(Cs, search.cv_results_["mean_test_score"], strict=True):
            table[(param, float(c))] = float(s)
        if best is None or search.best_score_ > best[2] + 1e-12:
            best = (param, float(search.best_params_["C"]), float(search.best_score_), search)
    param, c, score, search = best
    return SVMFit(param, c, score, search.best_estimator_, table)


def predict_precomputed_svm(fit_result: SVMFit, test_kernel: np.ndarray) -> np.ndarray:
    """Predicted labels from ``test_kernel: [S, T]`` (test rows x training columns) for the
    chosen parameter."""
    return fit_result.model.predict(np.asarray(test_kernel, np.float64))


def confusion_matrix(y_true, y_pred, classes: Sequence[str]) -> np.ndarray:
    """``[C, C] int``: row = true class, column = predicted class. Predictions that are not a
    class (:data:`UNCLASSIFIED`) are left out of the matrix (they still count as errors in the
    accuracy)."""
    index = {c: i for i, c in enumerate(classes)}
    out = np.zeros((len(classes), len(classes)), np.int64)
    for t, p in zip(y_true, y_pred, strict=True):
        if p in index:
            out[index[t], index[p]] += 1
    return out


def graph_is_classifiable(seg: SegmentedObject) -> bool:
    """Whether the graph methods can use a segmentation: at least two parts and one contact
    edge (:func:`build_part_graph`'s and the shortest-path kernel's requirements). The experiment
    counts an object whose graph is not classifiable as an error of every graph-based method (and
    leaves it out of their training sets); :func:`build_part_graph` itself raises."""
    return seg.num_parts >= 2 and bool(np.any(seg.adjacency))


# ---------------------------------------------------------------------------------------------
# Graph network
# ---------------------------------------------------------------------------------------------


class PartGraphClassifier(nn.Module):
    """Node encoder + graph convolutions + masked max over parts + class head.

    Attributes:
      num_classes: output size.
      node_encoder: ``"mlp"`` (nodes are descriptors ``[..., P, D]``) or ``"pointnet"`` (nodes
        are part clouds ``[..., P, M, 3]`` with a point mask; a shared PointNet per part).
      hidden: node feature width; layers: number of :class:`GraphConv` layers.
      pointnet_features: PointNet widths for ``"pointnet"``.
    """

    num_classes: int
    node_encoder: str = "mlp"
    hidden: int = 64
    layers: int = 2
    pointnet_features: tuple[int, ...] = (32, 64, 128)

    @nn.compact
    def __call__(self, nodes, adjacency, part_mask, point_mask=None):
        """Class logits ``[..., num_classes]``.

        Args:
          nodes: ``[..., P, D]`` float32 descriptors, or ``[..., P, M, 3]`` part points.
          adjacency: ``[..., P, P]`` bool; part_mask: ``[..., P]`` bool (True = real part).
          point_mask: ``[..., P, M]`` bool for ``"pointnet"``.
        """
        if self.node_encoder == "pointnet":
            h = PointNet(features=self.pointnet_features, name="pointnet")(nodes, point_mask)
        elif self.node_encoder == "mlp":
            h = jnp.where(part_mask[..., None], nodes, 0.0)
            h = nn.relu(nn.Dense(self.hidden, name="node_in")(h))
        else:
            raise ValueError(f"node_encoder must be 'mlp' or 'pointnet', got {self.node_encoder!r}")
        h = nn.relu(nn.Dense(self.hidden, name="node")(h))
        h = jnp.where(part_mask[..., None], h, 0.0)
        for i in range(self.layers):
            h = GraphConv(self.hidden, name=f"conv_{i}")(h, adjacency, part_mask)
        pooled = jnp.max(jnp.where(part_mask[..., None], h, -jnp.inf), axis=-2)
        pooled = jnp.where(jnp.any(part_mask, axis=-1, keepdims=True), pooled, 0.0)
        x = nn.relu(nn.Dense(self.hidden, name="head_hidden")(pooled))
        return nn.Dense(self.num_classes, name="head_out")(x)


@dataclasses.dataclass(frozen=True)
class GraphBatch:
    """Padded part graphs (host numpy).

    Fields:
      nodes: ``[B, P, D]`` float32 descriptors or ``[B, P, M, 3]`` part points.
      adjacency: ``[B, P, P]`` bool; part_mask: ``[B, P]`` bool;
      point_mask: ``[B, P, M]`` bool or None; labels: ``[B]`` int32.
    """

    nodes: np.ndarray
    adjacency: np.ndarray
    part_mask: np.ndarray
    point_mask: np.ndarray | None
    labels: np.ndarray


def pad_graphs(
    node_sets: Sequence[np.ndarray],
    adjacencies: Sequence[np.ndarray],
    labels: Sequence[int],
    *,
    max_parts: int,
    point_masks: Sequence[np.ndarray] | None = None,
) -> GraphBatch:
    """Pad variable-size part graphs to ``max_parts`` parts (host numpy, fixed budget).

    ``node_sets[i]``: ``[K_i, D]`` or ``[K_i, M, 3]``; ``adjacencies[i]``: ``[K_i, K_i]``.
    """
    b = len(node_sets)
    if b == 0:
        raise ValueError("no graphs to pad")
    tail = np.asarray(node_sets[0]).shape[1:]
    nodes = np.zeros((b, max_parts, *tail), np.float32)
    adj = np.zeros((b, max_parts, max_parts), bool)
    pm = np.zeros((b, max_parts), bool)
    ptm = None if point_masks is None else np.zeros((b, max_parts, tail[0]), bool)
    for i, (x, a) in enumerate(zip(node_sets, adjacencies, strict=True)):
        x = np.asarray(x, np.float32)
        k = x.shape[0]
        if k > max_parts:
            raise ValueError(f"graph {i} has {k} parts, more than max_parts={max_parts}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"graph {i}: node features contain NaN or inf")
        nodes[i, :k] = x
        adj[i, :k, :k] = a
        pm[i, :k] = True
        if ptm is not None:
            ptm[i, :k] = point_masks[i]
    return GraphBatch(nodes, adj, pm, ptm, np.asarray(labels, np.int32))


@dataclasses.dataclass(frozen=True)
class GraphNetConfig:
    """Size and training of :class:`PartGraphClassifier` (full-batch Adam, cross-entropy)."""

    hidden: int = 64
    layers: int = 2
    pointnet_features: tuple[int, ...] = (32, 64, 128)
    num_steps: int = 300
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    batch_size: int = 64
    # Members of the deep ensemble (Lakshminarayanan et al. 2017) used by the experiment:
    # independently initialised networks (and minibatch orders) whose class probabilities are
    # averaged (:func:`train_graph_ensemble`). 1: a single network. ``pointnet_ensemble``: the
    # same for the end-to-end PointNet-per-part network of the experiment (each of its members
    # costs a PointNet training over every part cloud, so the default keeps one).
    ensemble: int = 1
    pointnet_ensemble: int = 1


def _classifier_loss(model, params, batch, rng):
    del rng
    nodes, adj, pm, ptm, labels = batch
    logits = model.apply(params, nodes, adj, pm, ptm)
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, labels)
    acc = jnp.mean(jnp.argmax(logits, -1) == labels)
    return jnp.mean(ce), {"accuracy": acc}


@functools.lru_cache(maxsize=32)
def _classifier_step(model, learning_rate: float, weight_decay: float):
    """One jitted step per model and optimiser settings, so retraining with another seed on
    batches of the same shapes does not compile again."""
    optimizer = optax.adamw(learning_rate, weight_decay=weight_decay)
    return make_train_step(model, _classifier_loss, optimizer), optimizer


@partial(jax.jit, static_argnames=("model",))
def _logits(model, params, nodes, adj, pm, ptm):
    return model.apply(params, nodes, adj, pm, ptm)


def train_graph_network(
    train: GraphBatch,
    *,
    num_classes: int,
    node_encoder: str = "mlp",
    config: GraphNetConfig = GraphNetConfig(),
    seed: int | tuple[int, ...] = 0,
):
    """Train one :class:`PartGraphClassifier` on padded graphs; minibatches of
    ``config.batch_size`` drawn by ``default_rng((*seed, step))``, initialisation from
    ``PRNGKey(hash of seed)`` (``seed`` an int or a tuple of ints).

    Returns:
      ``(model, params, history)``.
    """
    if not np.all(np.isfinite(train.nodes)):
        raise ValueError("training node features contain NaN or inf")
    seed_t = (seed,) if isinstance(seed, int) else tuple(seed)
    # A plain int seed keeps the key and minibatch order of a single network.
    key = (
        jax.random.PRNGKey(seed_t[0])
        if len(seed_t) == 1
        else jax.random.fold_in(jax.random.PRNGKey(seed_t[0]), seed_t[1])
    )
    model = PartGraphClassifier(
        num_classes=num_classes,
        node_encoder=node_encoder,
        hidden=config.hidden,
        layers=config.layers,
        pointnet_features=config.pointnet_features,
    )
    ptm = train.point_mask
    params = model.init(
        key,
        jnp.asarray(train.nodes[:1]),
        jnp.asarray(train.adjacency[:1]),
        jnp.asarray(train.part_mask[:1]),
        None if ptm is None else jnp.asarray(ptm[:1]),
    )
    step, optimizer = _classifier_step(model, config.learning_rate, config.weight_decay)
    state = create_train_state(params, optimizer)
    n = len(train.labels)
    bs = min(config.batch_size, n)

    def batch_fn(k):
        idx = np.random.default_rng((*seed_t, k)).choice(n, bs, replace=False)
        return (
            jnp.asarray(train.nodes[idx]),
            jnp.asarray(train.adjacency[idx]),
            jnp.asarray(train.part_mask[idx]),
            None if ptm is None else jnp.asarray(ptm[idx]),
            jnp.asarray(train.labels[idx]),
        )

    state, history = fit(
        train_step=step,
        state=state,
        batch_fn=batch_fn,
        rng=key,
        num_steps=config.num_steps,
        log_every=max(1, min(50, config.num_steps)),
        progress=False,
    )
    return model, state.params, history


def train_graph_ensemble(
    train: GraphBatch,
    *,
    num_classes: int,
    node_encoder: str = "mlp",
    config: GraphNetConfig = GraphNetConfig(),
    seed: int = 0,
):
    """``config.ensemble`` networks of :func:`train_graph_network`; member 0 is the single
    network of ``seed``, member ``m > 0`` uses seed ``(seed, m)`` (its own initialisation and
    minibatch order). :func:`predict_graph_network` averages the members' class probabilities.

    Returns:
      ``(model, [params of each member], [history of each member])``.
    """
    if config.ensemble < 1:
        raise ValueError(f"ensemble must be >= 1, got {config.ensemble}")
    members, histories = [], []
    model = None
    for m in range(config.ensemble):
        model, params, history = train_graph_network(
            train,
            num_classes=num_classes,
            node_encoder=node_encoder,
            config=config,
            seed=seed if m == 0 else (seed, m),
        )
        members.append(params)
        histories.append(history)
    return model, members, histories


def predict_graph_network(model, params, batch: GraphBatch, chunk: int = 64) -> np.ndarray:
    """Predicted class indices ``[B]`` (batches padded to ``chunk`` so one shape compiles).

    ``params``: one network's parameters, or a list of ensemble members' (the argmax of their
    mean class probabilities).
    """
    members = list(params) if isinstance(params, (list, tuple)) else [params]
    out = []
    n = len(batch.labels)
    for s in range(0, n, chunk):
        sl = slice(s, min(s + chunk, n))
        k = sl.stop - sl.start

        def pad(x, k=k, sl=sl):
            if x is None:
                return None
            x = x[sl]
            return (
                np.concatenate([x, np.zeros((chunk - k, *x.shape[1:]), x.dtype)])
                if k < chunk
                else x
            )

        args = (pad(batch.nodes), pad(batch.adjacency), pad(batch.part_mask), pad(batch.point_mask))
        probs = sum(jax.nn.softmax(_logits(model, p, *args), -1) for p in members)
        out.append(np.asarray(jnp.argmax(probs, -1))[:k])
    return np.concatenate(out)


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
    from repair_jax.foldingnet import FoldingConfig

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
                hidden=16, layers=1, pointnet_features=(16, 32), num_steps=5, ensemble=2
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
            gnn=GraphNetConfig(ensemble=5),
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
    from repair_jax.shapes import generate_many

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
    from repair_jax.foldingnet import normalize_clouds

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
    from repair_jax.foldingnet import encode, normalize_clouds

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


def part_placement(seg: SegmentedObject, points: np.ndarray) -> np.ndarray:
    """Where each part sits in its object and how big it is: ``[K, 5]`` float32.

    Columns: centroid height above the object's lowest point and centroid distance from the
    object's vertical axis (both over the object's height), then the part's bounding-box extents
    sorted large to small (over the object's height). Objects stand upright on ``z = 0`` (the
    procedural generator's convention and ShapeNet's after its up-axis is made ``z``). A chair
    seat sits halfway up with a back above it; a table top is the highest part: what the
    pose-invariant ESF/VFH/FoldingNet part descriptors cannot say.

    Args:
      seg: a segmentation of the object (its padded ``part_points`` in object coordinates).
      points: ``[N, 3]`` the object's whole cloud.
    """
    lo, hi = points.min(0), points.max(0)
    height = max(float(hi[2] - lo[2]), 1e-9)
    axis = 0.5 * (lo[:2] + hi[:2])
    out = []
    for pts, m in zip(seg.part_points, seg.part_mask, strict=True):
        q = pts[m]
        c = q.mean(0)
        ext = np.sort(q.max(0) - q.min(0))[::-1]
        out.append([(c[2] - lo[2]) / height, np.linalg.norm(c[:2] - axis) / height, *ext / height])
    return np.asarray(out, np.float32)


def with_placement(
    descriptors: Sequence[np.ndarray], placements: Sequence[np.ndarray], reference: np.ndarray
) -> list[np.ndarray]:
    """``[descriptor / s_d, placement / s_p]`` per graph, ``s`` the root median squared distance
    of each block over the ``reference`` graphs' nodes (indices into the lists): both blocks
    weigh the same in a gaussian node kernel or a Wasserstein ground cost."""
    s_d = np.sqrt(median_sq_distance(np.concatenate([descriptors[i] for i in reference])))
    s_p = np.sqrt(median_sq_distance(np.concatenate([placements[i] for i in reference])))
    return [
        np.concatenate([d / max(s_d, 1e-12), p / max(s_p, 1e-12)], axis=1).astype(np.float32)
        for d, p in zip(descriptors, placements, strict=True)
    ]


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


def _standardize(train_nodes: Sequence[np.ndarray], *sets: Sequence[np.ndarray]):
    x = np.concatenate(train_nodes)
    mu, sd = x.mean(0), x.std(0)
    sd = np.where(sd > 1e-6 * max(float(sd.max()), 1e-12), sd, 1.0)
    return [[(a - mu) / sd for a in s] for s in (train_nodes, *sets)]


def run_ood_experiment(
    preset: OODPreset,
    *,
    seeds: Sequence[int] | None = None,
    log: Callable[[str], None] = print,
    cache_dir: str | None = None,
    on_partial: Callable[[dict], None] | None = None,
) -> dict:
    """Run the whole experiment; returns the report (see :func:`write_report`).

    Args:
      cache_dir: folder for pickled prepared objects (sampling, segmentation, ESF/VFH), keyed
        by the settings and object names, so a rerun skips the preparation. None: no cache.
      on_partial: called with the report so far after every (segmentation, descriptor) stage
        (e.g. to write partial results of a long run).
    """
    import time

    from repair_jax.foldingnet import train_foldingnet

    t_start = time.perf_counter()
    timings = {}
    seeds = tuple(preset.seeds if seeds is None else seeds)
    classes = ("chair", "table", "mug")
    data = make_datasets(preset, classes)
    log(
        f"[{preset.name}] objects: id {len(data['id'])}, ood {len(data['ood'])}, "
        f"ood_large {len(data['ood_large'])}, foldingnet {len(data['folding'])}"
    )
    full = preset.prepare.__class__(
        **{**dataclasses.asdict(preset.prepare), "segmentations": preset.segmentations}
    )
    gt_only = preset.prepare.__class__(
        **{**dataclasses.asdict(preset.prepare), "segmentations": ("gt",)}
    )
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
    all_recs = recs["id"] + recs["ood"] + recs["ood_large"]
    codes = add_foldingnet_codes(all_recs, fparams, fmodel)
    timings["foldingnet_s"] = time.perf_counter() - t
    fold_curve = [(h["step"], h["loss"]) for h in fhist if h.get("kind") == "train"]
    log(
        f"  foldingnet: {len(clouds)} clouds, chamfer {fold_curve[0][1]:.4f} -> "
        f"{fold_curve[-1][1]:.4f} in {timings['foldingnet_s']:.0f} s"
    )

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
        pool = [r for k in names for r in sets[k]]
        offs = np.cumsum([0] + [len(sets[k]) for k in names])
        where = {k: np.arange(offs[i], offs[i + 1]) for i, k in enumerate(names)}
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
            base, placed = desc.removesuffix(PLACE_SUFFIX), desc.endswith(PLACE_SUFFIX)
            feats = [_descriptor(r, base, seg, codes) for r in pool]
            if placed:
                places = [part_placement(r.segmentations[seg], r.points) for r in pool]
                feats = with_placement(feats, places, where["id"])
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
                tr = tr[ok[tr]]
                evals_ok = {k: idx[ok[idx]] for k, idx in evals.items()}
                node_sets = _standardize(
                    [feats[i] for i in tr], *[[feats[i] for i in idx] for idx in evals_ok.values()]
                )
                adj = [r.segmentations[seg].adjacency for r in pool]
                y = np.array([classes.index(c) for c in labels])
                train_b = pad_graphs(node_sets[0], [adj[i] for i in tr], y[tr], max_parts=max_parts)
                model, params, _ = train_graph_ensemble(
                    train_b, num_classes=len(classes), config=preset.gnn, seed=seed
                )
                for (set_name, idx), nodes in zip(evals_ok.items(), node_sets[1:], strict=True):
                    b = pad_graphs(nodes, [adj[i] for i in idx], y[idx], max_parts=max_parts)
                    full_idx = evals[set_name]
                    pred = np.full(len(full_idx), UNCLASSIFIED, dtype=object)
                    pred[np.isin(full_idx, idx)] = np.array(classes)[
                        predict_graph_network(model, params, b)
                    ]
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
                config=dataclasses.replace(preset.gnn, ensemble=preset.gnn.pointnet_ensemble),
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


def _ensemble_words(members: int) -> str:
    if members <= 1:
        return "one network per seed"
    return (
        f"a deep ensemble of {members} networks per seed (own initialisation each, class "
        f"probabilities averaged; size fixed in advance, not tuned on any test set)"
    )


def _fmt(values: Sequence[float] | None) -> str:
    if not values:
        return "-"
    v = 100 * np.asarray(values)
    return f"{v.mean():.1f} ± {v.std():.1f}"


def _report_descriptors(report: dict) -> tuple[str, ...]:
    return tuple(report["preset"].get("descriptors", DESCRIPTORS))


def results_markdown(report: dict) -> str:
    """The Markdown report: setup, one table per (segmentation, test set) with rows = node
    descriptors and columns = methods (accuracy in %, mean ± std over seeds), and the gap between
    the global SVM and the best graph-based method."""
    acc = report["accuracy"]
    pre = report["preset"]
    sizes = report["sizes"]
    sets = ["id", "ood"] + (["ood_large"] if sizes.get("ood_large") else [])
    set_titles = {
        "id": "in-distribution test",
        "ood": f"OOD ({sizes['ood']} objects, the seed's set)",
        "ood_large": f"OOD large ({sizes.get('ood_large', 0)} objects, gt only)",
    }
    t = report["timings_s"]
    timing = ", ".join(f"{k} {v:.0f}" for k, v in t.items() if isinstance(v, (int, float)))
    prep = pre["prepare"]
    lines = [
        f"# Out-of-distribution part-graph classification (preset `{pre['name']}`)",
        "",
    ]
    if report.get("command"):
        lines += [f"Command: `{report['command']}`  ", f"Machine: {report.get('machine', '?')}", ""]
    lines += [
        f"Seeds {report['seeds']} (each: its own stratified train/test split of the ID pool, CV "
        f"folds and network initialisation). Train {sizes['train']} objects "
        f"({pre['train_per_class']} per class) out of an ID pool of {sizes['id']}; ID test = the "
        f"rest of the pool. OOD: {sizes['ood']} objects with 1-6 redundant legs (chairs, tables) "
        f"or handles (mugs); OOD large: {sizes.get('ood_large', 0)} such objects, `gt` "
        f"segmentation only. FoldingNet trained once on the gt parts and whole clouds of "
        f"{sizes['folding']} further objects. {prep['num_points']} points per object, ESF "
        f"{prep['esf_samples']} triplets, {prep['part_points']} points per FoldingNet/PointNet "
        f"part cloud, contact tolerance {prep['contact_factor']}x median point spacing.",
        "",
        f"SVMs: `SVC(kernel='precomputed')`, C in {pre['Cs']} and the kernel's gamma chosen by "
        f"{pre['cv_splits']}-fold stratified CV on the training objects only. GraphHopper and "
        f"shortest path: gaussian node kernel, gamma = f / median squared distance of the ID "
        f"pool's node descriptors, f in {pre['gamma_factors']}, cosine-normalised; columns "
        f"`graphhopper` and `shortest_path` use only shortest paths of at most "
        f"{pre.get('kernel_max_hops')} hop(s) (parts and their contacts), the `*_all_paths` "
        f"columns every shortest path (GraKeL's kernels; see the explanation below). WWL: 3 "
        f"iterations, exact EMD, exp(-f D / median D), f in {pre['wwl_gamma_factors']}. Global: "
        f"RBF on the whole-cloud descriptor, f in {pre['rbf_gamma_factors']}. Graph network: "
        f"descriptors (z-scored on the training nodes) -> MLP -> {pre['gnn']['layers']} "
        f"GraphConv -> masked max -> class head, {pre['gnn']['num_steps']} Adam steps, "
        f"{_ensemble_words(pre['gnn'].get('ensemble', 1))}; row `pointnet` is the same network "
        f"with a PointNet per part on the raw part points instead of a descriptor "
        f"({_ensemble_words(pre['gnn'].get('pointnet_ensemble', 1))}). Rows `*+place`: "
        f"each node's descriptor beside its placement in the object (centroid height and "
        f"distance from the vertical axis, sorted box extents, all over the object's height), "
        f"both blocks scaled to a unit median squared distance; their gap rows compare with the "
        f"plain descriptor's global SVM.",
        "",
        f"Measured run time (s): {timing}.",
        "",
        "Seed (section 5.5.2, OOD, FoldingNet descriptor): global SVM 84%, graph-based 96-98%; "
        "with VFH, GraphHopper and shortest path beat WWL.",
        "",
        "Accuracy in %, mean ± std over seeds.",
        "",
    ]
    segs = [s for s in acc if s != "global"]
    for seg in segs:
        for set_name in sets:
            if not any(
                set_name in acc[seg].get(d, {}).get(m, {}) for d in acc[seg] for m in METHODS
            ):
                continue
            lines += [f"## Segmentation `{seg}`, {set_titles[set_name]}", ""]
            lines.append("| descriptor | " + " | ".join(METHODS) + " |")
            lines.append("|---" * (len(METHODS) + 1) + "|")
            for desc in (*_report_descriptors(report), "pointnet"):
                cells = []
                for m in METHODS:
                    src = acc.get("global", {}) if m == "global_svm" else acc.get(seg, {})
                    cells.append(_fmt(src.get(desc, {}).get(m, {}).get(set_name)))
                lines.append(f"| {desc} | " + " | ".join(cells) + " |")
            lines.append("")
    lines += [
        "## Gap: best graph-based method minus global SVM (percentage points)",
        "",
        "| segmentation | test set | descriptor | global SVM | best graph method | gap |",
        "|---|---|---|---|---|---|",
    ]
    for seg in segs:
        for set_name in sets:
            for desc in _report_descriptors(report):
                glob_desc = desc.removesuffix(PLACE_SUFFIX)
                glob = acc.get("global", {}).get(glob_desc, {}).get("global_svm", {}).get(set_name)
                if not glob or set_name not in acc[seg].get(desc, {}).get("graphhopper", {}):
                    continue
                best = best_graph_method(report, seg, desc, set_name)
                b = acc[seg][desc][best][set_name]
                gap = 100 * (np.mean(b) - np.mean(glob))
                lines.append(
                    f"| {seg} | {set_name} | {desc} | {_fmt(glob)} | {best} {_fmt(b)} | "
                    f"{gap:+.1f} |"
                )
    lines.append("")
    lines += _explanation(report, segs)
    return "\n".join(lines)


def _explanation(report: dict, segs: Sequence[str]) -> list[str]:
    """The written explanation of the kernels' OOD behaviour and of the gap to the global SVM,
    with the numbers it cites taken from ``report``."""
    conf, classes = report["confusion"], report["classes"]
    share = report.get("path_length_share", {})
    seg = "gt" if "gt" in segs else segs[0]
    lines = ["## What was wrong with GraphHopper and shortest path out of distribution", ""]
    desc = next((d for d in ("vfh", *DESCRIPTORS) if d in share.get(seg, {})), None)
    if desc is not None:
        tab = share[seg][desc]
        width = max(len(v) for s in tab.values() for v in s.values())
        lines += [
            f"Share of an object's all-paths GraphHopper self-similarity k(G, G) carried by the "
            f"paths of each hop count (segmentation `{seg}`, {desc} nodes, gamma = 1 / median, "
            f"mean per class):",
            "",
            "| set | class | " + " | ".join(f"{b} hops" for b in range(width)) + " |",
            "|---|---" + "|---" * width + "|",
        ]
        for set_name in ("id", "ood"):
            for c in classes:
                v = tab.get(set_name, {}).get(c)
                if v is not None:
                    v = list(v) + [0.0] * (width - len(v))
                    cells = " | ".join(f"{100 * x:.0f}%" for x in v)
                    lines.append(f"| {set_name} | {c} | {cells} |")
        lines.append("")
    mug = classes.index("mug") if "mug" in classes else None
    rows = []
    for d in DESCRIPTORS:
        for m in (*ALL_PATHS, *ALL_PATHS.values()):
            cm = conf.get(f"{seg}|{d}|{m}|ood")
            if cm is None or mug is None:
                continue
            cm = np.asarray(cm)
            wrong = cm.sum() - np.trace(cm)
            rows.append(
                f"| {d} | {m} | {int(cm[mug].sum() - cm[mug, mug])} of {int(cm[mug].sum())} | "
                f"{int(cm[:, mug].sum() - cm[mug, mug])} | {int(wrong)} |"
            )
    lines += [
        "In the training set every mug is a 2-part graph (body, handle), so its kernel features "
        "are single parts and 1-hop paths only. A mug with k extra handles is a star: 2(k+1) "
        "ordered 1-hop paths but k(k+1) 2-hop handle-body-handle paths, and an extra leg adds "
        "2-hop leg-seat-leg paths to a chair or table in the same way. The number of long paths "
        "grows quadratically in the number of redundant parts, so after cosine normalisation "
        "they carry most of k(G, G) (table above); a mug's 2-hop paths have no counterpart in "
        "any training mug and are matched only by chairs and tables, whose hub parts have such "
        "paths. The normalised kernel of an OOD mug to the training mugs therefore collapses and "
        "the SVM calls it a chair. Neither the gamma of the node kernel nor the cosine "
        "normalisation is at fault (dividing by a size-dependent constant cannot fix a change "
        "in the direction of the feature vector). The fix is a kernel on local substructures: "
        "GraphHopper and shortest path restricted to paths of at most "
        f"{report['preset'].get('kernel_max_hops')} hop(s), i.e. parts and their contacts, "
        "which are what a redundant part repeats rather than creates. This is a modelling "
        "choice, not a CV choice: cross-validation on in-distribution training objects cannot "
        f"see the shift ({_cv_comparison(report)}). The price is in distribution: the local "
        "kernels lose points against all paths with ESF nodes and, up to about 10, with "
        "`coacd` segmentation (tables above).",
        "",
        f"OOD errors (segmentation `{seg}`, summed over seeds):",
        "",
        "| descriptor | kernel | OOD mugs not called mug | others called mug | all errors |",
        "|---|---|---|---|---|",
        *rows,
        "",
        "What remains for the kernels is mostly tables called chairs: the R-convolution sum "
        "counts every copy of a part, so a table with many legs is dominated by leg-top "
        "contacts, which training chairs (seat, back, legs and often rails or arms: 5-12 parts "
        "with `gt`) match about as well as training tables. Down-weighting duplicate parts "
        "(`node_weighting='density'` in `repair_jax.graph_kernels`) is available but not used "
        "here: in a diagnostic run on this OOD set (not part of this experiment) it helped with "
        "VFH and ESF nodes and not with FoldingNet nodes, so it was not adopted.",
        "",
        "## The gap between the global SVM and the graph-based methods",
        "",
        f"Global SVM OOD errors (summed over seeds, true -> predicted): {_global_errors(report)}.",
        "",
        "The global descriptor is one histogram (ESF, VFH) or code (FoldingNet) of the whole "
        "cloud. Redundant legs or handles change the global shape statistics themselves (e.g. "
        "more surface in thin parts, the normals of another handle), so the whole object moves "
        "away from its class in descriptor space, and the RBF SVM has nothing but that one "
        "vector. A part graph keeps each redundant part as a node that looks like a part seen in "
        "training; kernels over local substructures and the graph network (whose max pooling over "
        "parts ignores how many copies of a part there are) see the same kinds of parts and "
        "contacts as in training, which is why they gain most out of distribution (gap table "
        "above), while in distribution with `gt` the best graph method is within a few points "
        "of the global SVM. With `coacd` segmentation the graphs are noisier "
        "(over-segmentation, inconsistent parts, some mugs a single piece), which costs the "
        "graph methods in distribution and most of their OOD advantage.",
        "",
    ]
    return lines


def _cv_comparison(report: dict) -> str:
    """How often CV on the training objects rated the all-paths kernels above the local ones."""
    cv = {
        (s["segmentation"], s["descriptor"], s["method"], s["seed"]): s["cv_accuracy"]
        for s in report.get("selections", [])
    }
    higher = same = lower = 0
    for (seg, desc, m, seed), v in cv.items():
        a = cv.get((seg, desc, f"{m}_all_paths", seed))
        if m in ALL_PATHS.values() and a is not None:
            higher += a > v + 1e-9
            same += abs(a - v) <= 1e-9
            lower += a < v - 1e-9
    return (
        f"over all segmentations, descriptors, seeds and both kernels the all-paths version has "
        f"the higher CV accuracy in {higher}, the same in {same} and the lower in {lower} cases"
    )


def _global_errors(report: dict, set_name: str = "ood") -> str:
    """The global SVM's off-diagonal confusion counts per descriptor, largest first."""
    classes = report["classes"]
    out = []
    for desc in DESCRIPTORS:
        cm = report["confusion"].get(f"global|{desc}|global_svm|{set_name}")
        if cm is None:
            continue
        cm = np.asarray(cm)
        n = len(classes)
        cells = sorted(
            (int(cm[i, j]), classes[i], classes[j])
            for i in range(n)
            for j in range(n)
            if i != j and cm[i, j] > 0
        )[::-1]
        out.append(f"{desc}: " + (", ".join(f"{t}->{p} {c}" for c, t, p in cells) or "none"))
    return "; ".join(out)


def best_graph_method(report: dict, seg: str, desc: str, set_name: str = "ood") -> str:
    """The graph-based method (kernel or network) with the best mean accuracy on ``set_name``."""
    acc = report["accuracy"][seg][desc]
    cands = [m for m in METHODS[1:] if set_name in acc.get(m, {})]
    return max(cands, key=lambda m: float(np.mean(acc[m][set_name])))


def plot_confusion_difference(
    report: dict, path: str, *, seg: str | None = None, set_name: str = "ood"
) -> None:
    """PNG of ``confusion(global SVM) - confusion(best graph method)`` per descriptor, summed over
    seeds (the seed's Fig. 5.10): on the diagonal negative = the graph method is better, off the
    diagonal positive = the global SVM makes more of that mistake."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    segs = [s for s in report["accuracy"] if s != "global"]
    seg = seg or ("coacd" if "coacd" in segs else segs[0])
    classes = report["classes"]
    fig, axes = plt.subplots(1, len(DESCRIPTORS), figsize=(4.2 * len(DESCRIPTORS), 4))
    for ax, desc in zip(np.atleast_1d(axes), DESCRIPTORS, strict=True):
        if desc not in report["accuracy"].get(seg, {}):  # a partial report
            ax.axis("off")
            continue
        best = best_graph_method(report, seg, desc, set_name)
        g = np.array(report["confusion"][f"global|{desc}|global_svm|{set_name}"])
        b = np.array(report["confusion"][f"{seg}|{desc}|{best}|{set_name}"])
        diff = g - b
        lim = max(1, int(np.abs(diff).max()))
        ax.imshow(diff, cmap="PiYG", vmin=-lim, vmax=lim)
        for i in range(len(classes)):
            for j in range(len(classes)):
                ax.text(j, i, str(diff[i, j]), ha="center", va="center")
        ax.set_xticks(range(len(classes)), classes)
        ax.set_yticks(range(len(classes)), classes)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(
            f"{desc}: global SVM - {best}\n({seg}, {set_name}, {len(report['seeds'])} seeds)",
            fontsize=9,
        )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(report: dict, out_dir: str) -> dict:
    """Write ``results.json``, ``results.md`` and ``confusion_difference.png`` into ``out_dir``.
    Returns ``{name: path}``."""
    import json
    import os

    os.makedirs(out_dir, exist_ok=True)
    paths = {
        "json": os.path.join(out_dir, "results.json"),
        "md": os.path.join(out_dir, "results.md"),
        "png": os.path.join(out_dir, "confusion_difference.png"),
    }
    with open(paths["json"], "w") as f:
        json.dump(report, f, indent=1, default=float)
    with open(paths["md"], "w") as f:
        f.write(results_markdown(report) + "\n")
    plot_confusion_difference(report, paths["png"])
    return paths
