"""Classify a user's object by its parts: a shipped graph-network ensemble behind one call.

Example::

    import repair_jax

    classifier = repair_jax.Classifier.from_pretrained()      # the shipped default model
    results = classifier.predict([mesh, parted_object, (points, part_ids)])
    results[0].label, results[0].probabilities, results[0].unsure

Objects become frame-invariant part graphs by :mod:`repair_jax.classify.part_features` (the one
data path of training, evaluation and inference: sampling, segmentation, VFH and placement per
segment, the contact graph). Prediction: nodes are standardised with the training statistics
stored in the checkpoint, padded to ``max_parts`` and classified by every ensemble member at once
(the members' params stacked on a leading axis, ``jax.vmap``), in jitted chunks of
``batch_size`` objects (the last one padded with empty graphs): one compilation per
``(max_parts, batch_size)`` budget (``Classifier.compilations`` counts them). A chunk goes to the
network as soon as its graphs are ready, and the host prepares the next one meanwhile;
``predict(objects, pool=...)`` prepares the objects in a pool (a persistent process pool uses
the second core: :func:`repair_jax.classify.part_features.prepared_graph` per object), with the
same bits as in this process.

``unsure`` (:data:`UNSURE_RULE`): the ensemble's mean probability of the predicted class is
below ``unsure_below`` (0.8 by default), or the members' own argmaxes disagree, or the object has
a single segment (no part graph to judge).

Checkpoint (:data:`FORMAT`): a folder with ``config.json`` (model settings, classes, feature
settings, budgets, metrics on the fixed check set, the command that made it, ``params_sha256``),
``params/`` (orbax: ``{"members": stacked ensemble params, "normalizer": {"mean", "scale"}}``) and
``check_set.npz`` (the check set's part graphs, frozen: the tests replay them). Shipped
checkpoints live in ``repair_jax/classifier_checkpoints/<name>/``; errors are
:class:`repair_jax.checkpoint.CheckpointError`.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import trimesh

from repair_jax import objects as objects_lib
from repair_jax import parts as parts_lib
from repair_jax.checkpoint import (
    CheckpointError,
    _sha256,
    params_checksums,
    resolve_folder,
    verify_params,
)
from repair_jax.classify import descriptors
from repair_jax.classify.graph_network import GraphNetConfig, pad_graphs, train_graph_ensemble
from repair_jax.classify.part_features import (
    FeatureSettings,
    GraphTask,
    prepared_graph,
)
from repair_jax.nn.classifier import PartGraphClassifier

FORMAT = "repair-jax-classifier-v1"
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "classifier_checkpoints"
DEFAULT_CHECKPOINT = "parts_vfh"
UNSURE_RULE = (
    "unsure when the ensemble's mean probability of the predicted class is below unsure_below, "
    "or the members' argmaxes disagree, or the object has a single segment"
)


class ClassifierResult(NamedTuple):
    """The classification of one object.

    Fields:
      label: the predicted class name.
      probabilities: ``{class: probability}``, the ensemble's mean (sums to 1).
      segments: ``[N] int32`` the segment of every point used (``points``).
      points: ``[N, 3] float32`` the points the segments refer to (in the input's frame).
      unsure: see :data:`UNSURE_RULE`.
      member_labels: each ensemble member's own predicted class.
    """

    label: str
    probabilities: dict
    segments: np.ndarray
    points: np.ndarray
    unsure: bool
    member_labels: tuple


# ---------------------------------------------------------------------------------------------
# The classifier
# ---------------------------------------------------------------------------------------------


def _stack(members: Sequence) -> dict:
    """Ensemble members' params stacked on a new leading axis ``[M, ...]``."""
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(a) for a in x]), *members)


class Classifier:
    """A part-graph network ensemble with its feature settings and budgets.

    Args:
      model: a :class:`PartGraphClassifier` (``node_encoder="mlp"``).
      members: ensemble params stacked on a leading axis ``[M, ...]`` (:func:`_stack`).
      normalizer: ``{"mean": [D], "scale": [D]}`` float32, node standardisation.
      classes: class names, in the model's output order.
      settings: :class:`FeatureSettings`.
      batch_size: objects per jitted call (an integer >= 1).
      unsure_below: the probability threshold of :data:`UNSURE_RULE`.
      config: the checkpoint's config (for reference).
    """

    def __init__(
        self,
        model,
        members,
        normalizer,
        classes: Sequence[str],
        settings: FeatureSettings = FeatureSettings(),
        *,
        batch_size: int = 16,
        unsure_below: float = 0.8,
        config: dict | None = None,
    ):
        ok = isinstance(batch_size, int | np.integer) and not isinstance(batch_size, bool)
        if not ok or batch_size < 1:
            raise ValueError(f"Classifier: batch_size must be an integer >= 1, got {batch_size!r}")
        if not 0.0 <= unsure_below <= 1.0:
            raise ValueError(f"Classifier: unsure_below must be in [0, 1], got {unsure_below}")
        self.model = model
        self.members = jax.tree_util.tree_map(jnp.asarray, members)
        self.normalizer = {k: np.asarray(v, np.float32) for k, v in normalizer.items()}
        self.classes = tuple(classes)
        self.settings = settings
        self.batch_size = int(batch_size)
        self.unsure_below = float(unsure_below)
        self.config = config or {}
        self.compilations = 0  # traces of the jitted apply (one per budget)
        self._apply = jax.jit(self._member_probabilities)

    @property
    def ensemble_size(self) -> int:
        return int(jax.tree_util.tree_leaves(self.members)[0].shape[0])

    @classmethod
    def from_pretrained(
        cls, name: str | os.PathLike | None = None, *, batch_size: int = 16, **kwargs
    ) -> Classifier:
        """Load a shipped classifier by name (None: :data:`DEFAULT_CHECKPOINT`) or a folder.

        Raises :class:`~repair_jax.checkpoint.CheckpointError` for a missing, corrupt or changed
        checkpoint (naming the file)."""
        return load_classifier(
            DEFAULT_CHECKPOINT if name is None else name, batch_size=batch_size, **kwargs
        )

    def _member_probabilities(self, members, nodes, adjacency, part_mask):
        """``[M, B, C]`` class probabilities of every member (traced once per budget)."""
        self.compilations += 1

        def one(params):
            return jax.nn.softmax(self.model.apply(params, nodes, adjacency, part_mask), -1)

        return jax.vmap(one)(members)

    def standardize(self, nodes: np.ndarray) -> np.ndarray:
        """Node features ``[K, D]`` standardised by the checkpoint's normaliser."""
        return (np.asarray(nodes, np.float32) - self.normalizer["mean"]) / self.normalizer["scale"]

    def _dispatch(self, node_sets, adjacencies):
        """``([batch_size, M, C] probabilities, still computing, real)`` of at most
        ``batch_size`` raw part graphs: standardised, padded and handed to the jitted apply,
        which returns at once (asynchronous dispatch) while the host goes on."""
        nodes = [self.standardize(x) for x in node_sets]
        batch = pad_graphs(
            nodes, adjacencies, np.zeros(len(nodes), np.int32), max_parts=self.settings.max_parts
        )
        fields = [batch.nodes, batch.adjacency, batch.part_mask]
        (nodes, adj, pm), real = next(parts_lib.chunks(fields, self.batch_size))  # one chunk
        return self._apply(self.members, nodes, adj, pm), real

    def _probabilities(self, graphs) -> np.ndarray:
        """``[B, M, C] float32`` of an iterable of ``(nodes [K, D], adjacency [K, K])``: every
        ``batch_size`` graphs go to the network as soon as they are there, so the network of one
        chunk runs while the host prepares the next."""
        pending, nodes, adjs = [], [], []
        for x, a in graphs:
            nodes.append(x)
            adjs.append(a)
            if len(nodes) == self.batch_size:
                pending.append(self._dispatch(nodes, adjs))
                nodes, adjs = [], []
        if nodes:
            pending.append(self._dispatch(nodes, adjs))
        if not pending:
            raise ValueError("no graphs to classify")
        return np.concatenate([np.asarray(p).transpose(1, 0, 2)[:real] for p, real in pending])

    def predict_graphs(self, node_sets, adjacencies) -> np.ndarray:
        """Members' class probabilities ``[B, M, C] float32`` of raw part graphs
        (``node_sets[i]: [K_i, D]`` from :func:`object_graph`, ``adjacencies[i]: [K_i, K_i]``),
        in jitted chunks of ``batch_size``."""
        return self._probabilities(zip(node_sets, adjacencies, strict=True))

    def predict(
        self,
        objects,
        *,
        seed: int = 0,
        segmentation: str = "auto",
        up_axis: str = "z",
        pool=None,
    ) -> list[ClassifierResult]:
        """Classify a list of objects (any position, scale and turn about the up axis).

        Args:
          objects: a non-empty list of ``trimesh.Trimesh``, ``PartedObject`` or
            ``(points [N, 3], part_ids [N])`` clouds (a bare pair must be in a list).
          seed: object ``i`` is sampled with ``seed + i``.
          segmentation: see :func:`prepare_input`.
          up_axis: the inputs' up axis (:func:`repair_jax.objects.up_axis_matrix`); results'
            points are in the inputs' frame.
          pool: None (prepare the objects in this process), or anything with
            ``map(fn, items)`` that returns ``fn(item)`` in order: a persistent process pool,
            a ``concurrent.futures`` executor. It runs :func:`prepared_graph` of one
            :class:`GraphTask` per object; the results are the same bits either way
            (``tests/classify/test_classifier_speed_equivalence.py``).

        Returns:
          One :class:`ClassifierResult` per object, in order.
        """
        matrix = objects_lib.up_axis_matrix(up_axis)  # an unknown axis: ValueError, no work
        rotation = None if up_axis == "z" else matrix
        tasks = [
            GraphTask(obj, self.settings, seed + i, segmentation, rotation, _describe(i, obj))
            for i, obj in enumerate(_checked_list(objects))
        ]
        prepared = []

        def graphs():
            for graph in (pool.map if pool is not None else map)(prepared_graph, tasks):
                prepared.append(graph)
                yield graph.nodes, graph.adjacency

        probs = self._probabilities(graphs())
        return [
            self._result(member_probs, graph.segment_ids, graph.input_points)
            for graph, member_probs in zip(prepared, probs, strict=True)
        ]

    def _result(self, member_probs: np.ndarray, segments, points) -> ClassifierResult:
        mean = member_probs.mean(0)
        top = int(np.argmax(mean))
        votes = np.argmax(member_probs, -1)
        single = int(segments.max()) == 0
        unsure = bool(mean[top] < self.unsure_below or np.any(votes != top) or single)
        return ClassifierResult(
            label=self.classes[top],
            probabilities={c: float(p) for c, p in zip(self.classes, mean, strict=True)},
            segments=segments,
            points=np.asarray(points, np.float32),
            unsure=unsure,
            member_labels=tuple(self.classes[v] for v in votes),
        )


def _checked_list(items) -> list:
    if isinstance(items, np.ndarray | jax.Array | trimesh.Trimesh | objects_lib.PartedObject) or (
        isinstance(items, tuple | list)
        and len(items) == 2
        and all(isinstance(x, np.ndarray | jax.Array) for x in items)
    ):
        raise ValueError(
            "predict: objects must be a list of objects; got a single object or a bare "
            "(points, part_ids) cloud. Pass a list: predict([obj])"
        )
    items = list(items)
    if not items:
        raise ValueError("predict: no objects (an empty list)")
    return items


def _describe(i: int, obj) -> str:
    name = getattr(obj, "name", None)
    return f"object {i} ({name!r})" if isinstance(name, str) and name else f"object {i}"


# ---------------------------------------------------------------------------------------------
# Training, saving, loading
# ---------------------------------------------------------------------------------------------


def fit_normalizer(node_sets: Sequence[np.ndarray]) -> dict:
    """``{"mean": [D], "scale": [D]}``: the training nodes' mean; the VFH block and the placement
    block each divided by one scale (the root mean per-dimension variance of the block), so both
    keep their own geometry and weigh alike (the experiment's ``+place`` rows, ``"global"``)."""
    x = np.concatenate(node_sets).astype(np.float64)
    scale = np.empty(x.shape[1])
    for block in (slice(0, descriptors.VFH_DIM), slice(descriptors.VFH_DIM, None)):
        scale[block] = max(float(np.sqrt(np.mean(x[:, block].var(0)))), 1e-12)
    return {"mean": x.mean(0).astype(np.float32), "scale": scale.astype(np.float32)}


def fit_classifier(
    node_sets: Sequence[np.ndarray],
    adjacencies: Sequence[np.ndarray],
    labels: Sequence[str],
    *,
    classes: Sequence[str],
    settings: FeatureSettings = FeatureSettings(),
    config: GraphNetConfig = GraphNetConfig(ensemble=5),
    seed: int = 0,
    batch_size: int = 16,
) -> Classifier:
    """Train a :class:`Classifier` on raw part graphs (:func:`object_graph`) and class names:
    :func:`fit_normalizer`, then :func:`repair_jax.classify.train_graph_ensemble`."""
    classes = tuple(classes)
    unknown = sorted(set(labels) - set(classes))
    if unknown:
        raise ValueError(f"labels {unknown} are not among the classes {classes}")
    normalizer = fit_normalizer(node_sets)
    y = np.array([classes.index(c) for c in labels], np.int32)
    nodes = [
        (np.asarray(x, np.float32) - normalizer["mean"]) / normalizer["scale"] for x in node_sets
    ]
    train = pad_graphs(nodes, adjacencies, y, max_parts=settings.max_parts)
    model, members, _ = train_graph_ensemble(
        train, num_classes=len(classes), config=config, seed=seed
    )
    return Classifier(model, _stack(members), normalizer, classes, settings, batch_size=batch_size)


def _model_spec(model: PartGraphClassifier) -> dict:
    return {
        "num_classes": model.num_classes,
        "hidden": model.hidden,
        "layers": model.layers,
        "aggregate": model.aggregate,
    }


CHECK_SET_FILE = "check_set.npz"


def save_classifier(
    path, classifier: Classifier, *, metrics=None, extra=None, check_graphs=None
) -> Path:
    """Write a classifier checkpoint folder (refuses to overwrite an existing one).

    ``check_graphs``: ``(node_sets, adjacencies)`` of the check set (raw :func:`object_graph`
    output), frozen into :data:`CHECK_SET_FILE` (its sha256 in ``config.json``)."""
    path = Path(path).absolute()
    if path.exists():
        raise FileExistsError(f"{path} exists; remove it or choose another path")
    path.mkdir(parents=True)
    tree = {
        "members": jax.tree_util.tree_map(np.asarray, classifier.members),
        "normalizer": classifier.normalizer,
    }
    with ocp.StandardCheckpointer() as checkpointer:
        checkpointer.save(path / "params", tree)
        checkpointer.wait_until_finished()
    config = {
        "format": FORMAT,
        "model": {"class": "PartGraphClassifier", "kwargs": _model_spec(classifier.model)},
        "ensemble": classifier.ensemble_size,
        "classes": list(classifier.classes),
        "features": dataclasses.asdict(classifier.settings),
        "budgets": {
            "max_parts": classifier.settings.max_parts,
            "num_points": classifier.settings.num_points,
            "batch_size": classifier.batch_size,
        },
        "unsure_below": classifier.unsure_below,
        "unsure_rule": UNSURE_RULE,
        "metrics": metrics or {},
        **(extra or {}),
    }
    config["params_sha256"] = params_checksums(path / "params")
    if check_graphs is not None:
        batch = pad_graphs(
            *check_graphs, np.zeros(len(check_graphs[0])), max_parts=classifier.settings.max_parts
        )
        np.savez_compressed(
            path / CHECK_SET_FILE,
            nodes=batch.nodes,
            adjacency=batch.adjacency,
            part_mask=batch.part_mask,
        )
        config["check_set_sha256"] = _sha256(path / CHECK_SET_FILE)
    (path / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    return path


def load_check_set(name_or_path) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The frozen check set's raw ``(node_sets [K_i, D], adjacencies [K_i, K_i])``, verified
    against the sha256 in ``config.json``."""
    path = resolve_classifier(name_or_path)
    config, _, _ = _read_classifier_config(path)
    file = path / CHECK_SET_FILE
    if "check_set_sha256" not in config or not file.is_file():
        raise CheckpointError(f"{path}: no frozen check set ({CHECK_SET_FILE})")
    if _sha256(file) != config["check_set_sha256"]:
        raise CheckpointError(f"{file}: sha256 differs from the one recorded in config.json")
    with np.load(file) as data:
        k = data["part_mask"].sum(1)
        nodes = [x[:n] for x, n in zip(data["nodes"], k, strict=True)]
        adjs = [a[:n, :n] for a, n in zip(data["adjacency"], k, strict=True)]
    return nodes, adjs


def available_classifiers() -> list[str]:
    """Names of the classifier checkpoints shipped with the package."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "config.json").is_file())


def resolve_classifier(name_or_path) -> Path:
    """A shipped classifier's folder by name, or the given folder."""
    return resolve_folder(
        name_or_path, SHIPPED_DIR, available_classifiers, ("classifier checkpoint", "classifier")
    )


def _read_classifier_config(path: Path) -> tuple[dict, PartGraphClassifier, FeatureSettings]:
    try:
        config = json.loads((path / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path / 'config.json'}: unreadable ({e})") from None
    if config.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: format {config.get('format')!r}, this code reads {FORMAT!r}"
        )
    try:
        model = PartGraphClassifier(node_encoder="mlp", **config["model"]["kwargs"])
        settings = FeatureSettings(**config["features"])
        if len(config["classes"]) != model.num_classes or int(config["ensemble"]) < 1:
            raise ValueError("classes do not match num_classes, or ensemble < 1")
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(
            f"{path / 'config.json'}: bad model or feature settings ({e})"
        ) from None
    return config, model, settings


def load_classifier(name_or_path, *, batch_size: int = 16, **kwargs) -> Classifier:
    """A :class:`Classifier` from a checkpoint folder or shipped name (checksums verified)."""
    path = resolve_classifier(name_or_path)
    config, model, settings = _read_classifier_config(path)
    verify_params(path, config)
    d, p, m = settings.num_features, settings.max_parts, int(config["ensemble"])

    def init():
        one = model.init(
            jax.random.key(0),
            jnp.zeros((1, p, d)),
            jnp.zeros((1, p, p), bool),
            jnp.ones((1, p), bool),
        )
        members = jax.tree_util.tree_map(lambda x: jnp.zeros((m, *x.shape), x.dtype), one)
        return {"members": members, "normalizer": {"mean": jnp.zeros(d), "scale": jnp.ones(d)}}

    abstract = jax.eval_shape(init)
    try:
        with ocp.StandardCheckpointer() as checkpointer:
            tree = checkpointer.restore(path / "params", abstract)
    except Exception as e:  # orbax raises many kinds: one message naming the folder
        first = (str(e).strip().splitlines() or [""])[0][:300]
        raise CheckpointError(
            f"{path / 'params'}: cannot restore the classifier ({type(e).__name__}: {first})"
        ) from None
    if not all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree)):
        raise CheckpointError(f"{path / 'params'}: parameters contain NaN or inf")
    kwargs.setdefault("unsure_below", float(config.get("unsure_below", 0.8)))
    return Classifier(
        model,
        tree["members"],
        tree["normalizer"],
        config["classes"],
        settings,
        batch_size=batch_size,
        config=config,
        **kwargs,
    )
