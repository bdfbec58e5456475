"""The object-repair experiment (seed 6.3.2): data, training, baselines, evaluation, figures.

``experiments/repair.py`` only parses flags and picks a :class:`RepairConfig`; everything it runs
is here so it can be tested and reused:

1. training data: a cached :func:`repair_jax.datasets.build_dataset` of undamaged, segmented
   objects, damaged afresh at every step by :class:`repair_jax.repair.DamageSampler`;
2. models: the part-graph model, the global baseline (one PointNet for the whole cloud) and the
   identity baseline, trained with the same loss, steps and schedule;
3. test sets built by the full protocol (damage first, then segment the damaged object) with
   ``gt`` and ``coacd`` segmentation, and an out-of-distribution set (redundant legs/handles),
   cached under the cache folder;
4. ``results.json``, ``results.md``, ``curves.png`` and ``repairs.png`` in the output folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from repair_jax import repair, train
from repair_jax import segment as segment_lib
from repair_jax.data import datasets, shapes
from repair_jax.data.damage import DamageConfig
from repair_jax.nn.part_graph import identity_poses
from repair_jax.repair.inference import build_model, load_checkpoint, predictor, save_checkpoint

FORMAT = "repair-testset-v1"


@dataclasses.dataclass(frozen=True)
class RepairConfig:
    """Everything one run of the repair experiment depends on (saved beside its results)."""

    split: str = "chairs"
    train_objects: int = 512
    train_segmentation: str = "gt"
    steps: int = 4000
    batch_size: int = 16
    learning_rate: float = 1e-3
    warmup_steps: int = 100
    loss: str = "chamfer"
    object_weight: float = 0.5
    num_points: int = 4096
    max_parts: int = 16
    points_per_part: int = 256
    adjacency: str = "full"
    feature_dim: int = 256
    backbone: tuple[int, ...] = (64, 64, 128)
    node_dim: int = 256
    graph_layers: int = 2
    hidden: tuple[int, ...] = (256, 128)
    rotation: str = "6d"
    edge_features: bool = True
    models: tuple[str, ...] = ("graph", "global", "identity")
    test_objects: int = 128
    coacd_test_objects: int = 64
    crease_test_objects: int = 64
    ood_test_objects: int = 64
    damage: DamageConfig = DamageConfig()
    # Training only: each further part is damaged too with this probability (the tests damage
    # one part); several damaged parts per object give the pose heads more to learn from.
    extra_damage: float = 0.5
    seed: int = 0
    checkpoint_every: int = 250
    workers: int | None = None

    @property
    def budgets(self) -> repair.RepairBudgets:
        return repair.RepairBudgets(
            num_points=self.num_points,
            max_parts=self.max_parts,
            points_per_part=self.points_per_part,
            adjacency=self.adjacency,
        )

    def to_json(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def model_spec(config: RepairConfig, kind: str) -> dict:
    """``{"class", "kwargs"}`` of a model kind (``"graph"``, ``"nograph"`` or ``"global"``)."""
    common = dict(
        feature_dim=config.feature_dim,
        backbone=list(config.backbone),
        hidden=list(config.hidden),
        rotation=config.rotation,
    )
    if kind in ("graph", "nograph"):
        layers = config.graph_layers if kind == "graph" else 0
        return {
            "class": "PartGraphPose",
            "kwargs": dict(
                common,
                node_dim=config.node_dim,
                graph_layers=layers,
                edge_features=config.edge_features,
            ),
        }
    if kind == "global":
        return {"class": "GlobalPose", "kwargs": dict(common, num_parts=config.max_parts)}
    raise ValueError(f"unknown model kind {kind!r} (graph, nograph, global, identity)")


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------


def training_arrays(config: RepairConfig, cache_dir, *, progress: bool = True) -> dict:
    """The stored training objects (built once, cached) as arrays for the DamageSampler."""
    b = datasets.Budgets(
        num_points=config.num_points,
        max_parts=config.max_parts,
        points_per_part=config.points_per_part,
        adjacency="full",
        merge_excess=True,
    )
    folder = datasets.build_dataset(
        config.split,
        config.train_objects,
        config.seed,
        config.train_segmentation,
        b,
        cache_dir=cache_dir,
        workers=config.workers,
        progress=progress,
    )
    arrays = datasets.load_dataset(folder)._asdict()
    arrays.update(datasets.load_dataset_extras(folder))
    return arrays


def _test_example(job) -> repair.RepairBatch:
    split, index, seed, ood, segmentation, budgets, damage = job
    label, obj_seed, extra = datasets.object_spec(split, index, seed, ood)
    obj = shapes.generate(label, obj_seed, extra_parts=extra)
    return repair.make_repair_example(
        obj, obj_seed % (2**31), budgets=budgets, segmentation=segmentation, damage=damage
    )


def _test_seed(config: RepairConfig, ood: bool) -> int:
    """Generator seed of the held-out test objects (disjoint from training)."""
    return config.seed + 1000 + (500 if ood else 0)


def test_set_filename(config: RepairConfig, segmentation: str, count: int, *, ood: bool) -> str:
    """Cache file name of a test set: a hash of every parameter its contents depend on,
    including, for automatic segmentations, their settings and
    :data:`repair_jax.segment.ALGORITHM_VERSION` (a test set built by older segmentation code is
    rebuilt, not reused)."""
    params = dict(
        format=FORMAT,
        split=config.split,
        count=count,
        seed=_test_seed(config, ood),
        ood=ood,
        segmentation=segmentation,
        budgets=dataclasses.asdict(config.budgets),
        damage=dataclasses.asdict(config.damage),
    )
    if segmentation != "gt":
        params["segmentation_config"] = datasets.segmentation_configs(config.split)
        params["segmentation_version"] = segment_lib.ALGORITHM_VERSION
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:16]
    return f"repair-test-{config.split}-{segmentation}-{key}.npz"


def test_set(
    config: RepairConfig,
    segmentation: str,
    count: int,
    *,
    ood: bool,
    cache_dir,
    progress: bool = True,
) -> repair.RepairBatch:
    """A held-out test set by the full protocol, cached by every parameter it depends on.

    Objects come from seed ``config.seed + 1000`` (disjoint from training); object ``i``'s
    damage is fixed by its own seed, so every model is scored on the same damaged objects.
    """
    seed = _test_seed(config, ood)
    path = Path(cache_dir) / test_set_filename(config, segmentation, count, ood=ood)
    if path.exists():
        with np.load(path) as data:
            return repair.RepairBatch(*(data[f] for f in repair.RepairBatch._fields))
    jobs = [
        (config.split, i, seed, ood, segmentation, config.budgets, config.damage)
        for i in range(count)
    ]
    workers = config.workers or os.cpu_count() or 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=count,
            desc=f"test set {segmentation}{' ood' if ood else ''}",
            unit="obj",
            leave=False,
        )
    examples = []
    if workers > 1 and count > 1:
        with multiprocessing.get_context("spawn").Pool(min(workers, count)) as pool:
            for ex in pool.imap(_test_example, jobs):
                examples.append(ex)
                if bar is not None:
                    bar.update(1)
    else:
        for job in jobs:
            examples.append(_test_example(job))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    batch = repair.stack(examples)
    path.parent.mkdir(parents=True, exist_ok=True)
    datasets.write_npz_deterministic(path, batch._asdict())
    return batch


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


def train_model(
    config: RepairConfig,
    kind: str,
    arrays: dict,
    workdir,
    *,
    eval_batch: repair.RepairBatch | None = None,
    progress: bool = True,
):
    """Train one model kind; resumes from ``workdir``. Returns ``(model, params, history)``."""
    spec = model_spec(config, kind)
    model = build_model(spec)
    sampler = repair.DamageSampler(
        arrays,
        config.batch_size,
        config.seed,
        config.damage,
        config.budgets,
        extra_damage=config.extra_damage,
    )
    example = sampler(0)
    params = model.init(jax.random.key(config.seed), *repair.model_inputs(example))
    opt = train.make_optimizer(
        config.learning_rate,
        schedule="warmup_cosine",
        total_steps=config.steps,
        warmup_steps=config.warmup_steps,
        clip_norm=1.0,
    )
    step = train.make_train_step(
        model, repair.repair_loss(config.loss, object_weight=config.object_weight), opt
    )
    state = train.create_train_state(params, opt)
    eval_fn = None
    if eval_batch is not None:
        apply = jax.jit(model.apply)

        def eval_fn(state):
            m = repair.evaluate(
                lambda b: apply(state.params, *repair.model_inputs(b)),
                eval_batch,
                config.batch_size,
            )
            return {k: m[k] for k in ("cd_after", "part_accuracy", "moved_success")}

    state, history = train.fit(
        train_step=step,
        state=state,
        batch_fn=sampler,
        rng=jax.random.key(config.seed),
        num_steps=config.steps,
        workdir=str(workdir),
        checkpoint_every=config.checkpoint_every,
        log_every=10,
        eval_fn=eval_fn,
        eval_every=max(config.steps // 5, 1),
        config={"repair": config.to_json(), "model": spec},
        progress=progress,
        desc=f"{config.split}/{kind}",
    )
    return model, state.params, history


# --------------------------------------------------------------------------------------------
# The whole run
# --------------------------------------------------------------------------------------------


def run(
    config: RepairConfig,
    out,
    *,
    cache_dir="cache",
    progress: bool = True,
    command: str = "",
    machine: str = "",
    checkpoint=None,
) -> dict:
    """Train every model of ``config.models``, evaluate them, write results and figures.

    ``checkpoint``: a shipped name or a checkpoint folder. The first model of ``config.models``
    (e.g. ``graph``) is then loaded from it and evaluated instead of trained; its budgets must be
    the config's. The training set is only built if some model trains.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    loaded = None
    if checkpoint is not None:
        if config.models[0] == "identity":
            raise ValueError("--checkpoint replaces the first model of --models; it is 'identity'")
        loaded = load_checkpoint(checkpoint)  # (model, params, budgets, config)
        got, want = loaded[2], config.budgets
        if (got.num_points, got.max_parts, got.points_per_part) != (
            want.num_points,
            want.max_parts,
            want.points_per_part,
        ):
            raise ValueError(
                f"checkpoint {checkpoint}: budgets {got} do not match the experiment's {want}"
            )
    trains = [
        k for k in config.models if k != "identity" and not (loaded and k == config.models[0])
    ]
    arrays = (
        training_arrays(config, Path(cache_dir) / "datasets", progress=progress) if trains else None
    )
    sets = {  # name: (segmentation, objects, out of distribution)
        "gt": ("gt", config.test_objects, False),
        "coacd": ("coacd", config.coacd_test_objects, False),
        "crease": ("crease", config.crease_test_objects, False),
        "ood_gt": ("gt", config.ood_test_objects, True),
    }
    tests = {
        name: test_set(config, seg, count, ood=ood, cache_dir=cache_dir, progress=progress)
        for name, (seg, count, ood) in sets.items()
        if count or name == "gt"
    }
    data_s = time.perf_counter() - t0
    results = {
        "config": config.to_json(),
        "machine": machine,
        "command": command,
        "data_seconds": data_s,
        "models": {},
    }
    if loaded is not None:
        results["checkpoint"] = str(checkpoint)
    predictors, histories = {}, {}
    for kind in config.models:
        t1 = time.perf_counter()
        if kind == "identity":
            predictors[kind] = lambda b: identity_poses(jnp.asarray(b.part_mask))
            train_s = 0.0
        else:
            if loaded is not None and kind == config.models[0]:
                model, params = loaded[:2]
                train_s = 0.0  # not trained here: see the checkpoint's config.json
            else:
                small_eval = repair.RepairBatch(*(f[: config.batch_size] for f in tests["gt"]))
                model, params, history = train_model(
                    config,
                    kind,
                    arrays,
                    out / f"train_{kind}",
                    eval_batch=small_eval,
                    progress=progress,
                )
                histories[kind] = history
                # The training loop's time over every (resumed) invocation, from its log.
                train_s = max(train.training_seconds(history), time.perf_counter() - t1)
            if kind == config.models[0] and loaded is None:
                results["export"] = {"spec": model_spec(config, kind)}
                _save_params(out / f"train_{kind}", model_spec(config, kind), params, config)
            for mode in ("all", "one") if kind == config.models[0] else ("all",):
                apply = jax.jit(predictor(model, mode))
                name = kind if mode == "all" else f"{kind}_one"
                predictors[name] = (lambda a, p: lambda b: a(p, *repair.model_inputs(b)))(
                    apply, params
                )
        for name in [n for n in predictors if n == kind or n == f"{kind}_one"]:
            entry = {"train_seconds": train_s}
            for test_name, batch in tests.items():
                entry[test_name] = repair.evaluate(predictors[name], batch, config.batch_size)
            results["models"][name] = entry
    results["total_seconds"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "results.md").write_text(results_markdown(results))
    if histories:
        plot_curves(histories, out / "curves.png")
    main_kind = next((k for k in config.models if k != "identity"), None)
    if main_kind is not None:
        render_repairs(predictors[main_kind], tests["gt"], out / "repairs.png")
    return results


def _save_params(workdir: Path, spec: dict, params, config: RepairConfig) -> None:
    """Keep the final parameters as a repair checkpoint beside the training folder."""
    path = workdir.parent / f"checkpoint_{workdir.name.removeprefix('train_')}"
    if path.exists():
        import shutil

        shutil.rmtree(path)
    save_checkpoint(
        path,
        model_spec=spec,
        params=params,
        budgets=config.budgets,
        extra={"repair_config": config.to_json()},
    )


_METRIC_COLUMNS = [
    ("cd_before", "CD before", "{:.4f}"),
    ("cd_after", "CD after", "{:.4f}"),
    ("part_accuracy", "part acc.", "{:.1%}"),
    ("shape_success", "shape succ.", "{:.1%}"),
    ("moved_success", "moved part succ.", "{:.1%}"),
    ("untouched_success", "untouched ok", "{:.1%}"),
    ("untouched_displacement", "untouched disp.", "{:.4f}"),
    ("rotation_error_deg", "rot. err (deg)", "{:.1f}"),
    ("translation_error", "trans. err", "{:.4f}"),
    ("detected", "moved part detected", "{:.1%}"),
]


def results_markdown(results: dict) -> str:
    """The Markdown table of a run's results."""
    cfg = results["config"]
    lines = [
        f"# Object repair: {cfg['split']}",
        "",
        f"Command: `{results.get('command') or 'python -m experiments.repair'}`  ",
        f"Machine: {results['machine']}  ",
        (
            f"Evaluated checkpoint `{results['checkpoint']}` as `{cfg['models'][0]}` (not trained "
            f"in this run: its config.json says how it was trained); budgets {cfg['max_parts']} "
            f"parts x {cfg['points_per_part']} points. "
            if results.get("checkpoint")
            else f"Training: {cfg['steps']} steps x batch {cfg['batch_size']}, {cfg['loss']} "
            f"loss, {cfg['train_objects']} stored objects ({cfg['train_segmentation']} "
            f"segmentation) damaged afresh every step; budgets {cfg['max_parts']} parts x "
            f"{cfg['points_per_part']} points. "
        )
        + f"Total {results['total_seconds'] / 60:.1f} min.",
        "",
        "CD: Chamfer distance of the whole object to the undamaged one (squared NN, mean each "
        "way, summed). A part is placed when its own CD is below 0.01 (DGL part accuracy).",
        "Rows `*_one`: the same model with only its largest predicted rigid motion applied "
        '(`moved_parts="one"`, the prior that one part was damaged); every other segment '
        "is left where it is.",
        "",
    ]
    header = "| model | test set | objects | " + " | ".join(c[1] for c in _METRIC_COLUMNS) + " |"
    lines += [header, "|" + " --- |" * (3 + len(_METRIC_COLUMNS))]
    for kind, entry in results["models"].items():
        for name, m in entry.items():
            if not isinstance(m, dict):
                continue
            cells = [fmt.format(m[key]) for key, _, fmt in _METRIC_COLUMNS]
            lines.append(f"| {kind} | {name} | {m['count']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Training time per model (s): "
        + ", ".join(f"{k} {v['train_seconds']:.0f}" for k, v in results["models"].items()),
        "",
    ]
    return "\n".join(lines)


def plot_curves(histories: dict, path) -> None:
    """Training loss and held-out metrics per model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for kind, hist in histories.items():
        tr = [r for r in hist if r.get("kind") == "train"]
        ev = [r for r in hist if r.get("kind") == "eval"]
        axes[0].plot([r["step"] for r in tr], [r["loss"] for r in tr], label=kind)
        if ev:
            axes[1].plot([r["step"] for r in ev], [r["cd_after"] for r in ev], "o-", label=kind)
            axes[2].plot(
                [r["step"] for r in ev], [r["moved_success"] for r in ev], "o-", label=kind
            )
    for ax, title in zip(
        axes, ("train loss", "held-out CD after repair", "held-out moved-part success"), strict=True
    ):
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.legend()
    axes[0].set_yscale("log")
    axes[1].set_yscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def render_repairs(predict_fn, batch: repair.RepairBatch, path, count: int = 4) -> None:
    """Before / after / undamaged scatter renders of the first test objects, coloured by part."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from repair_jax import geometry

    count = min(count, batch.points.shape[0])
    sub = repair.RepairBatch(*(f[:count] for f in batch))
    t, q = predict_fn(sub)
    repaired = np.asarray(geometry.apply_pose_about(sub.points, sub.centers, t, q))
    fig = plt.figure(figsize=(9, 3 * count))
    cmap = plt.get_cmap("tab20")
    for i in range(count):
        mask = sub.point_mask[i] & sub.part_mask[i][:, None]
        colours = cmap(np.broadcast_to(np.arange(mask.shape[0])[:, None], mask.shape)[mask] % 20)
        for j, (pts, title) in enumerate(
            ((sub.points[i], "damaged"), (repaired[i], "repaired"), (sub.target[i], "undamaged"))
        ):
            ax = fig.add_subplot(count, 3, 3 * i + j + 1, projection="3d")
            p = pts[mask]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1, c=colours)
            ax.set_title(title, fontsize=9)
            ax.set_axis_off()
            lim = np.abs(sub.target[i][mask]).max()
            ax.set_xlim(-lim, lim)
            ax.set_ylim(-lim, lim)
            ax.set_zlim(0, 2 * lim)
    fig.tight_layout()
    fig.savefig(path, dpi=70)
    plt.close(fig)
