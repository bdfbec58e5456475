"""Presets of the out-of-distribution classification experiment (seed section 5.5), as code.

:func:`make_preset` gives ``"smoke"`` or ``"default"``; each preset's docstring (below, in
:func:`smoke` and :func:`default`) says the command, its time on 2 CPU cores and the result to
expect. :data:`METHODS` are the table columns every run fills.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from repair_jax.classify import DESCRIPTORS, PLACE_SUFFIX, GraphNetConfig, PrepareSettings
from repair_jax.nn.foldingnet import FoldingConfig

CLASSES = ("chair", "table", "mug")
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
# The SVM columns in the order they are fitted (and recorded) for every seed.
SVM_METHODS = ("global_svm", "graphhopper", "shortest_path", "wwl", *ALL_PATHS)


@dataclasses.dataclass(frozen=True)
class OODPreset:
    """Sizes of one run of :func:`experiments.ood_classification.run.run_ood_experiment`.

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
        any of them with ``+place`` (:func:`repair_jax.classify.part_placement` beside the
        descriptor; the global SVM and the all-paths kernels are not rerun for those rows).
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


def smoke() -> OODPreset:
    """The plumbing check (tests, the before/after comparison of a refactor).

        python -m experiments.ood_classification --preset smoke --out /tmp/ood_smoke

    About 80 s on 2 CPU cores (5 s preparation, 14 s FoldingNet, 60 s classification), 90 s
    with the imports. 15 ID objects (9 train), 6 OOD objects, ``gt`` only, one seed, tiny
    networks: its accuracies are multiples of 1/6 and say nothing about the methods (e.g. the
    ``vfh+place`` kernels get 6/6 OOD, the 5-step graph network 4/6).
    """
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


def default() -> OODPreset:
    """The run behind ``docs/ood_classification/results.md``.

        python -m experiments.ood_classification --preset default \\
            --out docs/ood_classification --cache cache/ood

    751 s on 2 CPU cores with the preparation cached (10 s FoldingNet, 736 s classification),
    about 1225 s (20.5 min) from nothing. 3 seeds, 60 training objects, the seed's 50-object OOD
    set and a 150-object one, ``gt`` and ``coacd``. Expect on ``gt`` OOD (mean over seeds):
    global SVM 78.0 / 91.3 / 90.7% (esf / vfh / foldingnet), the graph network 86.0 / 96.0 /
    100% and 98.0 / 100% with ``vfh+place`` / ``foldingnet+place``, GraphHopper with placement
    99.3 / 100%; all-paths kernels 51-63% (the report explains why).
    """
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


PRESETS = {"smoke": smoke, "default": default}


def make_preset(name: str) -> OODPreset:
    """The preset called ``name`` (:data:`PRESETS`: ``"smoke"``, ``"default"``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected 'smoke' or 'default'")
    return PRESETS[name]()
