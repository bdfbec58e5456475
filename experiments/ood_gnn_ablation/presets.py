"""Presets of the graph-network ablation: the OOD experiment's presets
(:mod:`experiments.ood_classification.presets`, same objects, splits and seeds) and the variants
trained over its graph network.

:data:`REFERENCE` is the network the variants change (per-dimension z-scores, mean aggregation,
no augmentation: the experiment's network before the ablation); :data:`VARIANTS` are the fields
each variant replaces in it.
"""

from __future__ import annotations

from experiments.ood_classification import presets as ood_presets
from experiments.ood_classification.presets import OODPreset

REFERENCE = {"standardize": "dim", "aggregate": "mean", "node_dropout": 0.0, "feature_noise": 0.0}
VARIANTS = {
    "baseline": {},
    "max aggregation": {"aggregate": "max"},
    "DropNode 0.2": {"node_dropout": 0.2},
    "noise 0.3": {"feature_noise": 0.3},
    "noise 1.0": {"feature_noise": 1.0},
    "global scale": {"standardize": "global"},
    "global scale + noise 0.3": {"standardize": "global", "feature_noise": 0.3},
    "global scale + noise 1.0": {"standardize": "global", "feature_noise": 1.0},
}


def smoke() -> OODPreset:
    """The OOD smoke preset (plumbing; tests and refactor comparisons).

        python -m experiments.ood_gnn_ablation --preset smoke --out /tmp/gnn_ablation

    Under 2 minutes on 2 CPU cores with the OOD smoke run's preparation cached (``--cache``):
    8 variants x 4 descriptor rows x 1 seed of a 5-step network; accuracies are multiples of
    1/6 (ID test, OOD) and say nothing about the variants.
    """
    return ood_presets.smoke()


def default() -> OODPreset:
    """The ablation behind ``docs/ood_classification/gnn_ablation/results.md``.

        python -m experiments.ood_gnn_ablation --preset default --cache cache/ood \\
            --out docs/ood_classification/gnn_ablation

    1787 s on 2 CPU cores with the OOD default run's preparation cached. Expect the highest
    mean OOD accuracy over the five descriptor rows for ``global scale`` (96.0% against the
    reference's 95.3%; on the 150-object OOD set 93.3% against 91.6%), the variant the OOD
    experiment's ``default`` preset adopted. ``--node-distances`` shows why: the 95th
    percentile of OOD parts' distance to the nearest training part over that of ID test parts
    is 1.73 with z-scores and 1.04 with one scale on VFH nodes.
    """
    return ood_presets.default()


PRESETS = {"smoke": smoke, "default": default}


def make_preset(name: str) -> OODPreset:
    """The preset called ``name`` (:data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name]()
