"""Train the shipped classifier on procedural objects in random frames, record its check set.

1. :func:`training_specs`: ``per_class`` objects per class (``preset.variety``);
2. :func:`describe_tasks`: each object once per segmentation, in a random frame
   (:func:`experiments.real_meshes.run.moved_frame`, the real-mesh evaluation's), described by
   the library's one data path (:func:`repair_jax.classify.part_features.prepare_input`,
   :func:`~repair_jax.classify.part_features.object_graph`);
3. :func:`repair_jax.classify.classifier.fit_classifier`;
4. :func:`check_set_metrics`: the fixed check set's predictions (recorded in ``config.json``
   and reproduced by ``tests/classify/test_classifier.py``).
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from experiments.classifier.presets import CLASSES, ClassifierPreset
from experiments.real_meshes.presets import RealMeshConfig
from experiments.real_meshes.run import moved_frame
from repair_jax.classify.classifier import Classifier, fit_classifier, save_classifier
from repair_jax.classify.part_features import moved_object, object_graph, prepare_input
from repair_jax.data.shapes import generate, generate_many, object_seed
from repair_jax.machine import machine_description
from repair_jax.parallel import process_map


def training_specs(preset: ClassifierPreset) -> list[tuple[str, int, int]]:
    """``(label, generator seed, extra parts)`` of the training objects: object ``i`` of class
    ``c`` is ``generate_many(c, per_class, 5000 + class index, variety=preset.variety)[i]``
    (generated in the worker processes), with 1-3 redundant legs or handles
    (:func:`training_extra_parts`) with probability ``preset.extra_parts_p``."""
    return [
        (c, s, training_extra_parts(s, preset.extra_parts_p))
        for ci, c in enumerate(CLASSES)
        for s in (object_seed(5000 + ci, i) for i in range(preset.per_class))
    ]


def training_extra_parts(seed: int, p: float) -> int:
    """Redundant parts of the training object of generator seed ``seed``: 1-3 with probability
    ``p`` (stream ``default_rng([seed, 77])``), else 0."""
    if p <= 0:
        return 0
    rng = np.random.default_rng([int(seed), 77])
    return int(rng.integers(1, 4)) if rng.random() < p else 0


def check_objects(per_class: int) -> list:
    """The fixed check set: ``per_class`` OOD objects per class (seeds ``9000 + class``)."""
    return [
        o for ci, c in enumerate(CLASSES) for o in generate_many(c, per_class, 9000 + ci, ood=True)
    ]


def _describe_task(task):
    (label, seed, extra, variety), segmentation, frame_seed, settings = task
    obj = generate(label, seed, extra_parts=extra, variety=variety)
    yaw, scale, offset = moved_frame(frame_seed, RealMeshConfig())
    prep = prepare_input(
        moved_object(obj, yaw, scale, offset),
        settings,
        frame_seed,
        segmentation=segmentation,
        what=obj.name,
    )
    return object_graph(prep, settings)


def describe_tasks(preset: ClassifierPreset, specs: list) -> tuple[list, list, list]:
    """``(node sets, adjacencies, labels)``: every object once per segmentation (task ``j`` in
    random frame ``j + 100000 * seed``)."""
    tasks, labels = [], []
    for label, seed, extra in specs:
        for seg in preset.segmentations:
            spec = (label, seed, extra, preset.variety)
            tasks.append((spec, seg, len(tasks) + 100000 * preset.seed, preset.features))
            labels.append(label)
    graphs = list(process_map(_describe_task, tasks, workers=preset.workers))
    return [g[0] for g in graphs], [g[1] for g in graphs], labels


def check_set_metrics(classifier: Classifier, per_class: int) -> tuple[dict, tuple]:
    """Accuracy and every object's probabilities on :func:`check_objects` (generator frame,
    object ``i`` sampled with seed ``i`` as ``predict(objects, seed=0)`` does), and the check
    set's raw part graphs ``(node_sets, adjacencies)`` (frozen into the checkpoint)."""
    objs = check_objects(per_class)
    graphs = [
        object_graph(prepare_input(o, classifier.settings, i), classifier.settings)
        for i, o in enumerate(objs)
    ]
    nodes, adjs = [g[0] for g in graphs], [g[1] for g in graphs]
    probs = classifier.predict_graphs(nodes, adjs).mean(1)
    labels = [o.label for o in objs]
    predicted = [classifier.classes[k] for k in probs.argmax(-1)]
    metrics = {
        "per_class": per_class,
        "names": [o.name for o in objs],
        "labels": labels,
        "predicted": predicted,
        "probabilities": probs.round(7).tolist(),
        "accuracy": float(np.mean(np.array(predicted) == np.array(labels))),
    }
    return metrics, (nodes, adjs)


def train_and_save(preset: ClassifierPreset, out: str, *, log=print) -> dict:
    t0 = time.perf_counter()
    nodes, adjs, labels = describe_tasks(preset, training_specs(preset))
    t_prep = time.perf_counter() - t0
    log(f"[{preset.name}] {len(nodes)} training graphs described in {t_prep:.0f} s")
    t1 = time.perf_counter()
    clf = fit_classifier(
        nodes,
        adjs,
        labels,
        classes=CLASSES,
        settings=preset.features,
        config=preset.gnn,
        seed=preset.seed,
    )
    t_train = time.perf_counter() - t1
    probs = clf.predict_graphs(nodes, adjs).mean(1)
    train_acc = float(np.mean(np.array(CLASSES)[probs.argmax(-1)] == np.array(labels)))
    log(
        f"  trained {clf.ensemble_size} members in {t_train:.0f} s; "
        f"training accuracy {train_acc:.3f}"
    )
    check, check_graphs = check_set_metrics(clf, preset.check_per_class)
    log(f"  check set accuracy {check['accuracy']:.3f}")
    metrics = {"train_accuracy": train_acc, "train_graphs": len(nodes), "check_set": check}
    extra = {
        "command": "python -m experiments.classifier " + " ".join(sys.argv[1:]),
        "preset": dataclasses.asdict(preset),
        "timings_s": {"describe": t_prep, "train": t_train, "total": time.perf_counter() - t0},
        "machine": machine_description(),
    }
    save_classifier(out, clf, metrics=metrics, extra=extra, check_graphs=check_graphs)
    log(f"  saved {out}")
    return metrics
