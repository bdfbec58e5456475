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
from sklearn.model_selection import GridSearchCV, StratifiedKFold
from sklearn.svm import SVC

from repair_jax import parts as parts_lib
from repair_jax.classify import descriptors
from repair_jax.classify import kernels as graph_kernels
from repair_jax.classify.kernels import AttributedGraph
from repair_jax.nn.part_graph import GraphConv
from repair_jax.nn.pointnet import PointNet
from repair_jax.objects import PartedObject, validate_mesh
from repair_jax.segment import segment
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


def contact_adjacency(
    points: np.ndarray, segment_ids: np.ndarray, *, tolerance: float | None = None
) -> np.ndarray:
    """Contact graph of the segments: :func:`repair_jax.parts.part_adjacency` over the ``K``
    segments of ``segment_ids: [N]`` (``0..K-1``, every id used), ``points: [N, 3]``;
    ``tolerance`` None: :func:`repair_jax.parts.contact_tolerance`. ``[K, K] bool``."""
    ids = np.asarray(segment_ids).reshape(-1)
    return parts_lib.part_adjacency(
        points, ids, contact_tol=tolerance, num_parts=len(split_parts(ids))
    )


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
        points, segment_ids, tolerance=parts_lib.contact_tolerance(points, settings.contact_factor)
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
      aggregate: neighbour aggregation of the :class:`GraphConv` layers (``"mean"``, ``"max"``).
    """

    num_classes: int
    node_encoder: str = "mlp"
    hidden: int = 64
    layers: int = 2
    pointnet_features: tuple[int, ...] = (32, 64, 128)
    aggregate: str = "mean"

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
            h = GraphConv(self.hidden, aggregate=self.aggregate, name=f"conv_{i}")(
                h, adjacency, part_mask
            )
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
    aggregate: str = "mean"
    # Training augmentation (host side, per minibatch): each real part is dropped with this
    # probability (graphs keep at least 2 parts), and gaussian noise of this std is added to
    # the (standardised) node descriptors.
    node_dropout: float = 0.0
    feature_noise: float = 0.0
    # How callers that standardise descriptor nodes on the training nodes do it
    # (:func:`repair_jax.ood_experiment.standardize_nodes`): "dim" z-scores every dimension,
    # "global" keeps the descriptor's geometry (one scale).
    standardize: str = "dim"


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


def augment_graphs(
    nodes: np.ndarray,
    part_mask: np.ndarray,
    rng: np.random.Generator,
    *,
    node_dropout: float = 0.0,
    feature_noise: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Training augmentation of padded graphs (host numpy): ``(nodes, part_mask)``.

    Each real part is dropped (masked out) with probability ``node_dropout``; a graph that
    would keep fewer than 2 parts keeps all of them. Gaussian noise of std ``feature_noise`` is
    added to the real parts' node features (``nodes: [B, P, D]``, standardised descriptors;
    padded rows stay zero). With both 0 the inputs come back unchanged and ``rng`` is not used.
    """
    if not (0.0 <= node_dropout < 1.0) or feature_noise < 0:
        raise ValueError(
            f"need 0 <= node_dropout < 1 and feature_noise >= 0, got {node_dropout}, "
            f"{feature_noise}"
        )
    if node_dropout > 0:
        keep = part_mask & (rng.random(part_mask.shape) >= node_dropout)
        part_mask = np.where((keep.sum(-1) >= 2)[:, None], keep, part_mask)
    if feature_noise > 0:
        if nodes.ndim != 3:
            raise ValueError(f"feature_noise needs descriptor nodes [B, P, D], got {nodes.shape}")
        noise = rng.normal(0.0, feature_noise, nodes.shape).astype(np.float32)
        nodes = nodes + noise * part_mask[..., None]
    return nodes, part_mask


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
    ``PRNGKey(seed[0])`` with the further ints folded in (``seed`` an int or a tuple of ints).

    Returns:
      ``(model, params, history)``.
    """
    if not np.all(np.isfinite(train.nodes)):
        raise ValueError("training node features contain NaN or inf")
    seed_t = (seed,) if isinstance(seed, int) else tuple(seed)
    # PRNGKey(seed[0]) with the rest folded in: a plain int seed keeps a single network's key.
    key = jax.random.PRNGKey(seed_t[0])
    for extra in seed_t[1:]:
        key = jax.random.fold_in(key, extra)
    model = PartGraphClassifier(
        num_classes=num_classes,
        node_encoder=node_encoder,
        hidden=config.hidden,
        layers=config.layers,
        pointnet_features=config.pointnet_features,
        aggregate=config.aggregate,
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
        rng = np.random.default_rng((*seed_t, k))
        idx = rng.choice(n, bs, replace=False)
        nodes, pm = augment_graphs(
            train.nodes[idx],
            train.part_mask[idx],
            rng,
            node_dropout=config.node_dropout,
            feature_noise=config.feature_noise,
        )
        return (
            jnp.asarray(nodes),
            jnp.asarray(train.adjacency[idx]),
            jnp.asarray(pm),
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
