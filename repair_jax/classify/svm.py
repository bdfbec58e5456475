"""Kernel matrices over part graphs and precomputed-kernel SVMs (scikit-learn).

* :func:`graph_kernel_matrix`: GraphHopper, shortest-path-attr or WWL kernels over a list of
  graphs, cosine-normalised (``K_ij / sqrt(K_ii K_jj)``; WWL is ``exp(-gamma D)``, already 1 on
  the diagonal), computed in blocks of graphs of similar size.
* :func:`fit_precomputed_svm` / :func:`predict_precomputed_svm`: ``SVC(kernel="precomputed")``;
  ``C`` and a kernel parameter (a gamma) chosen by ``GridSearchCV`` with a ``StratifiedKFold`` on
  the training rows only.
* :func:`confusion_matrix`, :func:`path_length_share` (where a GraphHopper self-similarity comes
  from, by path length).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from repair_jax.classify import kernels as graph_kernels
from repair_jax.classify import wwl
from repair_jax.classify.graphs import build_part_graph
from repair_jax.classify.kernels import AttributedGraph

if TYPE_CHECKING:  # scikit-learn is imported where an SVM is fitted (about 2 s to import)
    from sklearn.svm import SVC

UNCLASSIFIED = "<unclassified>"  # the prediction for an object whose part graph is unusable
GRAPH_KERNELS = ("graphhopper", "shortest_path", "wwl")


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
    :func:`repair_jax.classify.kernels.graphhopper_kernel`). ``kernel="wwl_distance"``: the raw WWL
    distance matrix (turn it into kernels with :func:`repair_jax.classify.wwl.wwl_kernel` for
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
        "wwl_distance": partial(wwl.wwl_distance_matrix, iterations=wwl_iterations),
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
    ``gamma``, :func:`repair_jax.classify.kernels.graphhopper_kernel` with ``by_length``); the mean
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
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.svm import SVC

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
