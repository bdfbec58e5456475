"""The object-repair experiment (seed 6.3.2): data, training, baselines, evaluation, figures.

``experiments/repair/cli.py`` only parses flags and picks a preset
(:mod:`experiments.repair.presets`); the report is :mod:`experiments.repair.report`, the
training objects and test sets :mod:`experiments.repair.data`. What runs:

1. training data: a cached :func:`repair_jax.data.datasets.build_dataset` of undamaged, segmented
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
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from experiments.repair.data import test_seed, test_sets, training_arrays
from experiments.repair.report import plot_curves, render_repairs, results_markdown
from repair_jax import parallel, repair, train
from repair_jax.checkpoint import build_model, load_checkpoint, save_checkpoint
from repair_jax.data.damage import DamageConfig
from repair_jax.nn.part_graph import identity_poses
from repair_jax.parts import Budgets
from repair_jax.repair import frame as frame_lib
from repair_jax.repair.choices import DEFAULT_UP_HYPOTHESES
from repair_jax.repair.evaluate import resolve_one_motion, so3_one_motion
from repair_jax.repair.facing import resolve_facing_prior, resolve_snap
from repair_jax.repair.inference import predictor
from repair_jax.repair.refine import refined_predictor, resolve_passes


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
    # Any frame (repair_jax.repair.frame): None trains in the generator's frame; a number J puts
    # every training example in the bounding-box frame of its damaged cloud at a yaw within
    # +-J degrees (J = 180 / yaw_hypotheses covers the hypotheses' spacing).
    frame_jitter_deg: float | None = None
    # Test-time yaw hypotheses of the "*_anyframe" rows (every test object given at a random
    # yaw, scale and offset) and of the "gt_so3" row (also tilted uniformly in SO(3), after
    # each tilt of Repairer(frame="so3")'s up hypotheses); 0: no such rows.
    yaw_hypotheses: int = 0
    # Evaluation of the main model: refinement passes (repair_jax.repair.refine.refine_poses:
    # apply the repair, predict again, compose) in every row; None: as repair_jax.Repairer
    # (an evaluated checkpoint's inference.refine, else DEFAULT_REFINE_PASSES), resolved in
    # run() and recorded so; 0: one model pass (every figure recorded before refinement).
    refine: int | None = None
    # Any-frame rows of the main model: also try the yaws of the minimum-area rectangle of what
    # the chosen repair leaves in place (repair_jax.repair.frame.predict_any_frame's snap);
    # None: as repair_jax.Repairer (the checkpoint's inference.snap, else False), resolved in
    # run() and recorded so.
    snap: bool | None = None
    # Any-frame rows of the main model: how the yaw hypotheses are compared
    # (repair_jax.repair.frame.SCORES); None: as repair_jax.Repairer (the checkpoint's
    # inference.score, else "motion"), resolved in run() and recorded so.
    score: str | None = None
    # Any-frame rows of the main model: a facing read off the geometry that rules hypotheses out
    # (repair_jax.repair.facing.FACING_PRIORS); None: as repair_jax.Repairer (the checkpoint's
    # inference.facing_prior, else "none"), resolved in run() and recorded so.
    facing_prior: str | None = None
    # The main model's poses as they are ("own") or relative to the common motion of the
    # segments the one-motion prior drops ("relative", repair_jax.repair.evaluate.ONE_MOTIONS);
    # None: as repair_jax.Repairer (the checkpoint's inference.one_motion, else "own"), resolved
    # in run() and recorded so.
    one_motion: str | None = None
    # Start from this checkpoint's parameters (a shipped name or a folder) instead of a random
    # initialisation: a fine-tune. Its model must be the config's.
    init_checkpoint: str | None = None
    # Generator variety of the training objects (repair_jax.data.shapes.generate).
    variety: str = "base"
    # Training objects with redundant parts (the OOD variants' extra legs or handles), left in
    # place unless drawn as the damaged part: a redundant part is not damage.
    ood_train_objects: int = 0
    # Training objects segmented by CoACD (``segment.config_for``), not ``train_segmentation``:
    # the segments a user's automatic segmentation gives, which are not the generators' parts.
    coacd_train_objects: int = 0
    # Training only: a folder of your meshes (experiments.repair.data.mesh_training_arrays).
    train_meshes: str | None = None
    # Training only: the share of examples damaged only slightly (repair_jax.repair.sampler's
    # FINE_DAMAGE, 0-15 degrees and 0-0.075), what a refinement pass shows the model.
    fine_damage: float = 0.0
    # Training only: a damaged segment's loss weighs 1 + this (repair_jax.repair.repair_loss).
    damaged_weight: float = 0.0
    # Training only: repair_jax.repair.repair_loss(either_reading_deg=); 0: off.
    either_reading_deg: float = 0.0
    # The part graph's per-part PointNet over at most this many real parts of a batch, packed
    # (repair_jax.nn.part_graph.PartGraphPose(part_budget=)); None: over every padded slot.
    part_budget: int | None = None
    # How the part graph's layers pool their neighbours' messages (PartGraphPose(aggregate=)):
    # "mean" (the shipped checkpoints) or "max".
    graph_aggregate: str = "mean"
    # A fine-tune from scratch in one command: with no init_checkpoint, the main model first
    # trains this many steps as the default preset trains it (the generator's frame, the base
    # variety, no redundant parts, the default learning rate and warm-up; ``train_<kind>_base/``,
    # resumed like the rest) and then fine-tunes from there with this config; 0: no such stage.
    base_steps: int = 0

    @property
    def budgets(self) -> Budgets:
        """The test protocol's and the checkpoints' budgets (``merge_excess`` True, as the
        protocol always merged)."""
        return Budgets(
            num_points=self.num_points,
            max_parts=self.max_parts,
            points_per_part=self.points_per_part,
            adjacency=self.adjacency,
        )

    def to_json(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def _non_default_graph_kwargs(config: RepairConfig) -> dict:
    """The part graph's settings that differ from the model's defaults; a spec names them only
    then, so the specs (and checkpoints) of runs that leave them alone stay as they were."""
    out = {}
    if config.part_budget:
        out["part_budget"] = config.part_budget
    if config.graph_aggregate != "mean":
        out["aggregate"] = config.graph_aggregate
    return out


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
                **_non_default_graph_kwargs(config),
            ),
        }
    if kind == "global":
        return {"class": "GlobalPose", "kwargs": dict(common, num_parts=config.max_parts)}
    raise ValueError(f"unknown model kind {kind!r} (graph, nograph, global, identity)")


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
    mesh: jax.sharding.Mesh | None = None,
    init_params=None,
):
    """Train one model kind; resumes from ``workdir``. Returns ``(model, params, history)``.

    ``init_params``: start from these parameters (else ``config.init_checkpoint``'s, else a
    random initialisation).

    ``mesh``: a data mesh (:func:`repair_jax.parallel.data_mesh`) to train on, data-parallel
    (:func:`repair_jax.train.fit`); each process then builds only its rows
    (:func:`repair_jax.parallel.process_rows`) of every global batch of ``config.batch_size``,
    the rows of the one-process batch. Default: the mesh over every device under
    ``jax.distributed`` with several processes (``workdir`` a folder they share), else None
    (one device). With a mesh, evaluation runs on this process's device on a host copy of the
    parameters and ``params`` come back as numpy arrays (the same in every process).
    """
    if mesh is None and jax.process_count() > 1:
        mesh = parallel.data_mesh()
    spec = model_spec(config, kind)
    model = build_model(spec)
    sampler = repair.DamageSampler(
        arrays,
        config.batch_size,
        config.seed,
        config.damage,
        config.budgets,
        extra_damage=config.extra_damage,
        frame_jitter_deg=config.frame_jitter_deg,
        fine_damage=config.fine_damage,
    )
    if init_params is not None:
        params = init_params
    elif config.init_checkpoint:
        params = _init_params(config.init_checkpoint, spec)
    else:
        params = model.init(jax.random.key(config.seed), *repair.model_inputs(sampler(0)))
    opt = train.make_optimizer(
        config.learning_rate,
        schedule="warmup_cosine",
        total_steps=config.steps,
        warmup_steps=config.warmup_steps,
        clip_norm=1.0,
    )
    step = train.make_train_step(
        model,
        repair.repair_loss(
            config.loss,
            object_weight=config.object_weight,
            damaged_weight=config.damaged_weight,
            either_reading_deg=config.either_reading_deg,
        ),
        opt,
    )
    state = train.create_train_state(params, opt)
    eval_fn = None
    if eval_batch is not None:
        apply = jax.jit(model.apply)

        def eval_fn(state):
            params = state.params if mesh is None else jax.device_get(state.params)
            m = repair.evaluate(
                lambda b: apply(params, *repair.model_inputs(b)),
                eval_batch,
                config.batch_size,
            )
            return {k: m[k] for k in ("cd_after", "part_accuracy", "moved_success")}

    state, history = train.fit(
        train_step=step,
        state=state,
        batch_fn=sampler if mesh is None else _process_batch_fn(sampler, mesh),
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
        mesh=mesh,
    )
    return model, (state.params if mesh is None else jax.device_get(state.params)), history


def _process_batch_fn(sampler: repair.DamageSampler, mesh: jax.sharding.Mesh):
    """``k -> `` this process's rows of the sampler's global batch ``k``."""
    rows = parallel.process_rows(sampler.batch_size, mesh)
    return lambda step: sampler(step, rows)


#: Model settings that change how a model runs and not its parameters: a fine-tune may set them
#: differently from the checkpoint it starts from.
COMPUTE_ONLY = ("part_budget",)


def _init_params(checkpoint, spec: dict):
    """The parameters of ``checkpoint`` to fine-tune; its model must be ``spec`` (but for
    :data:`COMPUTE_ONLY` settings, which change how it runs, not its parameters)."""
    loaded = load_checkpoint(checkpoint)
    got = loaded[3].get("model") or {}

    def architecture(s: dict) -> dict:
        s = json.loads(json.dumps(s))
        for key in COMPUTE_ONLY:
            s.get("kwargs", {}).pop(key, None)
        return s

    if got and architecture(got) != architecture(spec):
        raise ValueError(
            f"init_checkpoint {checkpoint}: its model {got} is not the config's model {spec}"
        )
    return loaded[1]


# --------------------------------------------------------------------------------------------
# The whole run
# --------------------------------------------------------------------------------------------


def _load_for_eval(config: RepairConfig, checkpoint):
    """``(model, params, budgets, config)`` of ``checkpoint``, checked against the experiment."""
    if config.models[0] == "identity":
        raise ValueError("--checkpoint replaces the first model of --models; it is 'identity'")
    loaded = load_checkpoint(checkpoint)
    got, want = loaded[2], config.budgets
    if (got.num_points, got.max_parts, got.points_per_part) != (
        want.num_points,
        want.max_parts,
        want.points_per_part,
    ):
        raise ValueError(
            f"checkpoint {checkpoint}: budgets {got} do not match the experiment's {want}"
        )
    return loaded


def _predict_fn(apply, params):
    return lambda batch: apply(params, *repair.model_inputs(batch))


def _model_predictors(config, kind, raw, model, params) -> dict:
    """``{name: predict_fn}`` of a trained model whose raw poses ``raw`` gives: ``kind`` and,
    for the main (first) model, ``kind_one`` (only the largest predicted motion kept), both
    refined by ``config.refine`` passes (and relative to the rest, as ``raw`` is, with
    ``config.one_motion="relative"``)."""
    if kind != config.models[0]:
        return {kind: raw}
    if config.refine:
        return {
            kind if mode == "all" else f"{kind}_one": refined_predictor(
                raw, config.budgets, passes=config.refine, moved_parts=mode
            )
            for mode in ("all", "one")
        }
    one = predictor(model, "one", relative=config.one_motion == "relative")
    return {kind: raw, f"{kind}_one": _predict_fn(jax.jit(one), params)}


def base_config(config: RepairConfig) -> RepairConfig:
    """The config of the base stage (``config.base_steps``): the default preset's training of
    the same model and objects, for ``base_steps`` steps."""
    plain = RepairConfig()
    return dataclasses.replace(
        config,
        steps=config.base_steps,
        learning_rate=plain.learning_rate,
        warmup_steps=plain.warmup_steps,
        frame_jitter_deg=None,
        variety="base",
        ood_train_objects=0,
        coacd_train_objects=0,
        train_meshes=None,
        fine_damage=0.0,
        damaged_weight=plain.damaged_weight,
        either_reading_deg=plain.either_reading_deg,
        extra_damage=plain.extra_damage,
        base_steps=0,
    )


def resolve_base_steps(config: RepairConfig) -> RepairConfig:
    """``config`` with ``base_steps`` 0 where it starts from ``init_checkpoint`` (that checkpoint
    is its base): what :func:`run` records and trains."""
    return dataclasses.replace(config, base_steps=0) if config.init_checkpoint else config


def _obtain_model(config, kind, loaded, arrays, tests, out, progress, cache_dir):
    """``(model, params, histories {name: history}, train seconds)``: loaded, or trained
    (resuming), after the base stage where ``config.base_steps`` asks for one."""
    if loaded is not None and kind == config.models[0]:
        return loaded[0], loaded[1], {}, 0.0  # not trained here: see its config.json
    t1 = time.perf_counter()
    small_eval = repair.RepairBatch(*(f[: config.batch_size] for f in tests["gt"]))
    histories, init = {}, None
    if kind == config.models[0] and config.base_steps:
        base = base_config(config)
        base_arrays = training_arrays(base, Path(cache_dir) / "datasets", progress=progress)
        _, init, histories[f"{kind}_base"] = train_model(
            base,
            kind,
            base_arrays,
            out / f"train_{kind}_base",
            eval_batch=small_eval,
            progress=progress,
        )
    model, params, histories[kind] = train_model(
        config,
        kind,
        arrays,
        out / f"train_{kind}",
        eval_batch=small_eval,
        progress=progress,
        init_params=init,
    )
    # The training loops' time over every (resumed) invocation, from their logs.
    logged = sum(train.training_seconds(h) for h in histories.values())
    return model, params, histories, max(logged, time.perf_counter() - t1)


def _evaluate_models(config, loaded, arrays, tests, out, results, progress, cache_dir, so3_rel):
    """Obtain every model of ``config.models``, evaluate it on every test set into
    ``results["models"]``; returns ``(predictors, histories)``. ``so3_rel``: the ``gt_so3`` row
    relative to the rest (as ``Repairer(frame="so3")`` unless ``one_motion="own"`` was given)."""
    predictors, histories = {}, {}
    for kind in config.models:
        if kind == "identity":
            named = {kind: lambda b: identity_poses(jnp.asarray(b.part_mask))}
            train_s = 0.0
        else:
            model, params, trained, train_s = _obtain_model(
                config, kind, loaded, arrays, tests, out, progress, cache_dir
            )
            histories.update(trained)
            if kind == config.models[0] and loaded is None:
                results["export"] = {"spec": model_spec(config, kind)}
                if jax.process_index() == 0:  # several processes: every one holds the params
                    _save_params(out / f"train_{kind}", model_spec(config, kind), params, config)
            relative = kind == config.models[0] and config.one_motion == "relative"
            raw = _predict_fn(jax.jit(predictor(model, "all", relative=relative)), params)
            named = _model_predictors(config, kind, raw, model, params)
        predictors.update(named)
        for name, predict_fn in named.items():
            entry = {"train_seconds": train_s}
            for test_name, batch in tests.items():
                entry[test_name] = repair.evaluate(predict_fn, batch, config.batch_size)
            results["models"][name] = entry
        if config.yaw_hypotheses and kind == config.models[0]:
            so3 = raw
            if so3_rel and not relative:
                so3 = _predict_fn(jax.jit(predictor(model, "all", relative=True)), params)
            _any_frame_rows(config, kind, raw, tests, results["models"], so3)  # refined per object
    return predictors, histories


#: Objects of the ``gt_so3`` row (the first of the ``gt`` test set).
SO3_OBJECTS = 32


def _any_frame_rows(config, kind, predict_fn, tests, models, so3_fn) -> None:
    """The main model's ``*_facing`` rows (the generator's facing known, position and scale
    from the observed cloud: ``Repairer(frame="facing")``), ``*_anyframe`` rows (every test
    object at a random yaw, scale and offset) and ``gt_so3`` (also tilted uniformly in SO(3),
    the up hypotheses of ``Repairer(frame="so3")``; ``so3_fn`` its raw poses there), for its
    rows ``kind`` and ``kind_one`` from one prediction each."""
    modes = {"all": kind, "one": f"{kind}_one"}
    jobs = [(f"{name}_facing", name, "facing") for name in tests]
    jobs += [(f"{name}_anyframe", name, "any") for name in tests] + [("gt_so3", "gt", "so3")]
    for row, test_name, how in jobs:
        so3 = how == "so3"
        batch = tests[test_name]
        if so3:  # 12 x K hypotheses, two passes each: the first SO3_OBJECTS objects only
            batch = repair.RepairBatch(*(f[:SO3_OBJECTS] for f in batch))
        got = frame_lib.evaluate_any_frame(
            so3_fn if so3 else predict_fn,
            batch,
            config.budgets,
            config.batch_size,
            hypotheses=1 if how == "facing" else config.yaw_hypotheses,
            seed=test_seed(config, test_name.startswith("ood")),
            so3=so3,
            moved=how != "facing",
            modes=tuple(m for m, name in modes.items() if name in models),
            refine=config.refine,
            snap=bool(config.snap),
            score=config.score,
            facing_prior=config.facing_prior,
        )
        for mode, metrics in got.items():
            models[modes[mode]][row] = metrics


def _write_outputs(config, out: Path, results, predictors, histories, tests) -> None:
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "results.md").write_text(results_markdown(results))
    if histories:
        plot_curves(histories, out / "curves.png")
    main_kind = next((k for k in config.models if k != "identity"), None)
    if main_kind is not None:
        render_repairs(predictors[main_kind], tests["gt"], out / "repairs.png")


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

    Under ``jax.distributed`` every process calls ``run`` with the same arguments and folders
    that they all see: the processes build the training set in parts
    (:func:`repair_jax.data.datasets.build_dataset`), one builds each test set while the others
    wait for it, every model trains data-parallel over all processes (:func:`train_model`),
    every process evaluates, and process 0 alone writes the output files and the checkpoint.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    loaded = None if checkpoint is None else _load_for_eval(config, checkpoint)
    recorded = loaded[3] if loaded else None
    so3_motion = so3_one_motion(config.one_motion)  # as Repairer(frame="so3")
    config = dataclasses.replace(
        resolve_base_steps(config),
        refine=resolve_passes(config.refine, recorded),
        snap=resolve_snap(config.snap, recorded),
        score=frame_lib.resolve_score(config.score, recorded),
        facing_prior=resolve_facing_prior(config.facing_prior, recorded),
        one_motion=resolve_one_motion(config.one_motion, recorded),
    )
    trains = [
        k for k in config.models if k != "identity" and not (loaded and k == config.models[0])
    ]
    arrays = (
        training_arrays(config, Path(cache_dir) / "datasets", progress=progress) if trains else None
    )
    tests = test_sets(config, cache_dir, progress=progress)
    results = {
        "config": config.to_json(),
        "machine": machine,
        "command": command,
        "data_seconds": time.perf_counter() - t0,
        "models": {},
    }
    if config.yaw_hypotheses:
        results["so3_one_motion"] = so3_motion
        results["so3_up_hypotheses"] = DEFAULT_UP_HYPOTHESES
    if loaded is not None:
        results["checkpoint"] = str(checkpoint)
    predictors, histories = _evaluate_models(
        config, loaded, arrays, tests, out, results, progress, cache_dir, so3_motion == "relative"
    )
    results["total_seconds"] = time.perf_counter() - t0
    if jax.process_index() == 0:  # several processes (jax.distributed): the same results
        _write_outputs(config, out, results, predictors, histories, tests)
    return results


def _save_params(workdir: Path, spec: dict, params, config: RepairConfig) -> None:
    """Keep the final parameters as a repair checkpoint beside the training folder, with the
    inference choices this run evaluates it with (``inference``: ``config``'s resolved
    ``refine``, ``snap``, ``score``, ``facing_prior``, ``one_motion``), so that
    ``Repairer.from_pretrained`` of it repairs as its ``results.md`` reports."""
    path = workdir.parent / f"checkpoint_{workdir.name.removeprefix('train_')}"
    if path.exists():
        import shutil

        shutil.rmtree(path)
    save_checkpoint(
        path,
        model_spec=spec,
        params=params,
        budgets=config.budgets,
        extra={"repair_config": config.to_json(), "inference": inference_choices(config)},
    )


def inference_choices(config: RepairConfig) -> dict:
    """The ``inference`` block of a checkpoint this run trains: the any-frame choices of
    ``repair_jax.Repairer`` as ``config`` records them (resolved in :func:`run`)."""
    return {
        "refine": config.refine,
        "snap": config.snap,
        "score": config.score,
        "facing_prior": config.facing_prior,
        "one_motion": config.one_motion,
    }
