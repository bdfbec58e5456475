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
      variety: the generator's variety (``"real2"``: half base objects, half the part
        granularities of real meshes, squat stools and tables on floor plates included,
        :mod:`repair_jax.data.variety`; ``"real"``, ``"base"``).
      extra_parts_p: probability that a training object gets 1-3 redundant legs (chairs,
        tables) or handles (mugs) left in place (:func:`experiments.classifier.run.
        training_extra_parts`): an unfamiliar extra part is not a reason to change the class.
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
    variety: str = "real2"
    extra_parts_p: float = 0.0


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

    Measured (``config.json``): 285 s on 2 CPU cores at load average 2 (describe 140 s for
    360 objects per class x 2 segmentations, 5 x 400 training steps 140 s); training accuracy
    99.9%, check set 12/12. ``docs/classification/results.md``: OOD 98.0%, 150-object OOD 98.7%
    (given parts), crease OOD 98.0%, real meshes 100% at sampling seed base 0 (mean 98.6% over
    5 seed bases in the generator's frame, 100% moved: ``docs/classification/
    real_mesh_seeds.txt``). The previous default (120 ``"real"`` objects per class, no
    redundant parts, no VFH blur) gave 96.7% and 85.7%. Chosen by a probe
    (``docs/classification/training_probe/README.md``).
    """
    return ClassifierPreset(
        name="default",
        per_class=360,
        segmentations=("given", "crease"),
        check_per_class=4,
        features=FeatureSettings(vfh_smoothing=1.0),
        gnn=GraphNetConfig(ensemble=5, num_steps=400, standardize="global", node_dropout=0.1),
        extra_parts_p=0.1,
    )


PRESETS = {"smoke": smoke, "default": default}


def make_preset(name: str) -> ClassifierPreset:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return PRESETS[name]()
