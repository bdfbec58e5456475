"""Part-graph object classification (seed section 5.5): part graphs, kernel SVMs, a graph network.

The data path, one module per step:

* :mod:`~repair_jax.classify.graphs`: an object -> sampled, segmented and described
  (:func:`prepare_object`, :func:`prepare_objects`): a :class:`ObjectRecord` with one
  :class:`SegmentedObject` (contact graph, ESF/VFH part descriptors, padded part clouds) per
  segmentation; :func:`build_part_graph`, :func:`part_placement`, :func:`with_placement`.
* :mod:`~repair_jax.classify.descriptors`: ESF and VFH (PCL's).
* :mod:`~repair_jax.classify.kernels`: GraphHopper and shortest-path-attr graph kernels;
  :mod:`~repair_jax.classify.wwl`: Wasserstein Weisfeiler-Lehman.
* :mod:`~repair_jax.classify.svm`: kernel matrices over part graphs (:func:`graph_kernel_matrix`)
  and precomputed-kernel SVMs chosen by cross-validation on the training rows.
* :mod:`~repair_jax.classify.graph_network`: :func:`pad_graphs`, training (one network or a deep
  ensemble) and prediction of :class:`repair_jax.nn.classifier.PartGraphClassifier`.

Every public name is re-exported here (``from repair_jax import classify;
classify.prepare_object(...)``).
"""

from repair_jax.classify import descriptors, kernels, wwl
from repair_jax.classify.graph_network import (
    GraphBatch,
    GraphNetConfig,
    augment_graphs,
    pad_graphs,
    predict_graph_network,
    train_graph_ensemble,
    train_graph_network,
)
from repair_jax.classify.graphs import (
    DESCRIPTORS,
    PLACE_SUFFIX,
    ObjectRecord,
    PrepareSettings,
    SegmentedObject,
    build_part_graph,
    contact_adjacency,
    describe_parts,
    graph_is_classifiable,
    part_placement,
    prepare_object,
    prepare_objects,
    split_parts,
    with_placement,
)
from repair_jax.classify.kernels import AttributedGraph, median_sq_distance, rbf_kernel
from repair_jax.classify.svm import (
    GRAPH_KERNELS,
    UNCLASSIFIED,
    SVMFit,
    confusion_matrix,
    fit_precomputed_svm,
    graph_kernel_matrix,
    normalize_kernel,
    path_length_share,
    predict_precomputed_svm,
)
from repair_jax.nn.classifier import PartGraphClassifier

__all__ = [
    "DESCRIPTORS",
    "GRAPH_KERNELS",
    "PLACE_SUFFIX",
    "UNCLASSIFIED",
    "AttributedGraph",
    "GraphBatch",
    "GraphNetConfig",
    "ObjectRecord",
    "PartGraphClassifier",
    "PrepareSettings",
    "SVMFit",
    "SegmentedObject",
    "augment_graphs",
    "build_part_graph",
    "confusion_matrix",
    "contact_adjacency",
    "describe_parts",
    "descriptors",
    "fit_precomputed_svm",
    "graph_is_classifiable",
    "graph_kernel_matrix",
    "kernels",
    "median_sq_distance",
    "normalize_kernel",
    "pad_graphs",
    "part_placement",
    "path_length_share",
    "predict_graph_network",
    "predict_precomputed_svm",
    "prepare_object",
    "prepare_objects",
    "rbf_kernel",
    "split_parts",
    "train_graph_ensemble",
    "train_graph_network",
    "with_placement",
    "wwl",
]
