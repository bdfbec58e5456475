"""Presets of the shipped classifier's training, as code (:func:`make_preset`)."""

from __future__ import annotations

import dataclasses

from repair_jax.classify import GraphNetConfig
from repair_jax.classify.classifier import FeatureSettings

CLASSES = ("chair", "table", "mug")


@dataclasses.dataclass(frozen=True)
class ClassifierPreset:
    """One training run of :func:`experiments.classifier.run.train_and_save`.

    Attributes:
      per_class: procedural objects per class (generator seeds ``5000 + class index``;
        disjoint from the OOD experiment's 1000-4000 and the check set's 9000).
      variety: the generator's variety (``"real"``: half base objects, half the part
        granularities of real meshes, :mod:`repair_jax.data.variety`; ``"base"``).
      segmentations: every training object is described once per entry, each in its own random
        frame (yaw, scale 0.3-5, offset up to 20): ``"given"`` its generator parts, ``"crease"``
        the recommended backend on the object as one mesh (the granularity of a one-piece mesh).
      check_per_class: OOD objects per class (1-6 extra legs/handles, seeds ``9000 + class``) of
        the fixed check set whose predictions the checkpoint records and the tests reproduce.
      features, gnn: the part-graph settings and the network ensemble.
      workers: preparation processes.
    """

    name: str
    per_class: int
    segmentations: tuple[str, ...]
    check_per_class: int
    features: FeatureSettings
    gnn: GraphNetConfig
    seed: int = 0
    workers: int = 2
    variety: str = "real"


def smoke() -> ClassifierPreset:
    """Plumbing only: ``python -m experiments.classifier --preset smoke --out /tmp/clf_smoke``.
    18-40 s on 2 busy CPU cores (measured); its accuracies mean nothing."""
    return ClassifierPreset(
        name="smoke",
        per_class=4,
        segmentations=("given",),
        check_per_class=2,
        features=FeatureSettings(num_points=512),
        gnn=GraphNetConfig(hidden=16, layers=1, num_steps=5, ensemble=2, standardize="global"),
        workers=1,
    )


def default() -> ClassifierPreset:
    """The shipped model ``repair_jax/classifier_checkpoints/parts_vfh``::

        python -m experiments.classifier --preset default \\
            --out repair_jax/classifier_checkpoints/parts_vfh

    Measured (``config.json``): 1202 s on 2 shared CPU cores at load average 4-9 (describe 561 s,
    5 x 400 training steps 625 s; 470 s for 80 base objects per class on the same machine);
    training accuracy 100%, check set 11/12. Under the ~15 min aim only on an unloaded machine:
    ``per_class=80`` halves the describe time. ``docs/classification/results.md``: OOD 98%, real
    meshes 85.7% in both frames.
    """
    return ClassifierPreset(
        name="default",
        per_class=120,
        segmentations=("given", "crease"),
        check_per_class=4,
        features=FeatureSettings(),
        gnn=GraphNetConfig(ensemble=5, num_steps=400, standardize="global", node_dropout=0.1),
    )


PRESETS = {"smoke": smoke, "default": default}


def make_preset(name: str) -> ClassifierPreset:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name]()
