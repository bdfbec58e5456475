"""Batched pose inference: load a repair checkpoint by name or path, predict, repair objects.

A repair checkpoint is a folder::

    config.json   format version, model class and settings, budgets, the metrics it reached on
                  its fixed check set, the command that made it
    params/       the parameters, saved with orbax (StandardCheckpointer)

Checkpoints shipped with the package live in ``repair_jax/checkpoints/<name>/`` and load by name
(:func:`available_checkpoints`). ``Repairer.predict_poses`` runs the model jitted in chunks of a
fixed batch size (the last chunk padded with empty objects), so a fixed budget never recompiles.

Example::

    import repair_jax
    from repair_jax.data import shapes

    repairer = repair_jax.Repairer.from_pretrained("chairs")
    damaged = ...  # a PartedObject, a trimesh mesh, or a (points [M, 3], part_ids [M]) pair
    result = repairer.repair([damaged])[0]
    result.points_after        # [M, 3] the repaired cloud
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import trimesh

from repair_jax import geometry, objects
from repair_jax import parts as parts_lib
from repair_jax import repair as repair_lib
from repair_jax import segment as segment_lib
from repair_jax.checkpoint import CheckpointError  # noqa: F401  (raised here)
from repair_jax.data import sampling
from repair_jax.data import shapes as shapes_lib
from repair_jax.nn.part_graph import GlobalPose, PartGraphPose

FORMAT = "repair-jax-checkpoint-v1"
SHIPPED_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
_MODELS = {"PartGraphPose": PartGraphPose, "GlobalPose": GlobalPose}


def available_checkpoints() -> list[str]:
    """Names of the checkpoints shipped with the package."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "config.json").is_file())


def build_model(spec: dict):
    """The Flax module of a checkpoint's ``model`` entry ``{"class": ..., "kwargs": {...}}``."""
    cls = _MODELS.get(spec.get("class"))
    if cls is None:
        raise CheckpointError(
            f"unknown model class {spec.get('class')!r}; known: {sorted(_MODELS)}"
        )
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in spec.get("kwargs", {}).items()}
    return cls(**kwargs)


def _example_inputs(budgets: repair_lib.RepairBudgets, batch: int = 1):
    p, n = budgets.max_parts, budgets.points_per_part
    return (
        jnp.zeros((batch, p, n, 3)),
        jnp.ones((batch, p, n), bool),
        jnp.ones((batch, p), bool),
        jnp.zeros((batch, p, 3)),
        jnp.ones((batch, p, p), bool),
    )


def save_checkpoint(
    path,
    *,
    model_spec: dict,
    params,
    budgets: repair_lib.RepairBudgets,
    metrics: dict | None = None,
    extra: dict | None = None,
) -> Path:
    """Write a repair checkpoint folder (refuses to overwrite an existing one)."""
    path = Path(path).absolute()
    if path.exists():
        raise FileExistsError(f"{path} exists; remove it or choose another path")
    path.mkdir(parents=True)
    with ocp.StandardCheckpointer() as checkpointer:  # closed: no background threads left
        checkpointer.save(path / "params", params)
        checkpointer.wait_until_finished()
    config = {
        "format": FORMAT,
        "model": model_spec,
        "budgets": dataclasses.asdict(budgets),
        "metrics": metrics or {},
        **(extra or {}),
    }
    (path / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    return path


def resolve_checkpoint(name_or_path: str | os.PathLike) -> Path:
    """A shipped checkpoint's folder by name, or the given folder."""
    p = Path(name_or_path)
    if (p / "config.json").is_file():
        return p.absolute()
    shipped = SHIPPED_DIR / str(name_or_path)
    if (shipped / "config.json").is_file():
        return shipped
    raise CheckpointError(
        f"no repair checkpoint at {str(name_or_path)!r} (a folder with config.json) and no shipped "
        f"checkpoint of that name; shipped: {available_checkpoints()}"
    )


def load_checkpoint(name_or_path) -> tuple[Any, Any, repair_lib.RepairBudgets, dict]:
    """``(model, params, budgets, config)`` of a checkpoint; clear errors for bad ones."""
    path = resolve_checkpoint(name_or_path)
    try:
        config = json.loads((path / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path / 'config.json'}: unreadable ({e})") from None
    if config.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: format {config.get('format')!r}, this code reads {FORMAT!r}"
        )
    try:
        budgets = repair_lib.RepairBudgets(**config["budgets"])
    except (KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: bad budgets in config.json ({e})") from None
    model = build_model(config.get("model", {}))
    abstract = jax.eval_shape(lambda: model.init(jax.random.key(0), *_example_inputs(budgets)))
    try:
        with ocp.StandardCheckpointer() as checkpointer:
            params = checkpointer.restore(path / "params", abstract)
    except Exception as e:  # orbax raises many kinds: give one message naming the folder
        first = (str(e).strip().splitlines() or [""])[0][:300]
        raise CheckpointError(
            f"{path / 'params'}: cannot restore parameters for {config['model'].get('class')} "
            f"({type(e).__name__}: {first}); the checkpoint is corrupt or does not match the model"
        ) from None
    leaves = jax.tree_util.tree_leaves(params)
    if not all(bool(jnp.all(jnp.isfinite(x))) for x in leaves):
        raise CheckpointError(f"{path / 'params'}: parameters contain NaN or inf")
    return model, params, budgets, config


def predictor(model, moved_parts: str = "all"):
    """``f(params, points, point_mask, part_mask, centers, adjacency) -> (t, q)``: the model's
    poses, with ``moved_parts="one"`` reduced to the largest rigid motion
    (:func:`repair_jax.repair.keep_one_motion`). Pure; jit it."""
    if moved_parts == "all":
        return model.apply
    if moved_parts != "one":
        raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")

    def one(params, points, point_mask, part_mask, centers, adjacency):
        t, q = model.apply(params, points, point_mask, part_mask, centers, adjacency)
        return repair_lib.keep_one_motion(points, point_mask, part_mask, centers, t, q)

    return one


class RepairResult(NamedTuple):
    """The repair of one object.

    Fields:
      points_before: ``[M, 3] float32`` the input cloud.
      points_after: ``[M, 3] float32`` the cloud with every segment's predicted pose applied.
      part_ids: ``[M] int32`` the segment of every point.
      translations: ``[K, 3] float32`` per segment (about its centre).
      quaternions: ``[K, 4] float32`` per segment, ``(w, x, y, z)``.
      centers: ``[K, 3] float32`` the centre each pose acts about.
      mesh: the repaired mesh (parts moved) when a mesh or parted object came in, else None.
    """

    points_before: np.ndarray
    points_after: np.ndarray
    part_ids: np.ndarray
    translations: np.ndarray
    quaternions: np.ndarray
    centers: np.ndarray
    mesh: trimesh.Trimesh | None


class Repairer:
    """A trained part pose model with its budgets, for batched inference.

    Args:
      model: a Flax module with the :class:`~repair_jax.part_graph.PartGraphPose` call signature.
      params: its parameters.
      budgets: the fixed tensor sizes it was trained with.
      batch_size: objects per jitted call (inputs are chunked and the last chunk padded).
      config: the checkpoint's config (for reference).
      moved_parts: ``"all"`` applies every segment's predicted pose; ``"one"`` keeps only the
        largest predicted rigid motion (:func:`repair_jax.repair.keep_one_motion`): the
        task's prior that one part was moved or turned. It leaves intact parts exactly where
        they are, which matters most on automatic segments and unfamiliar objects (see
        ``docs/repair/``).
    """

    def __init__(
        self,
        model,
        params,
        budgets: repair_lib.RepairBudgets,
        *,
        batch_size: int = 8,
        config: dict | None = None,
        moved_parts: str = "all",
    ):
        if moved_parts not in ("all", "one"):
            raise ValueError(f"moved_parts must be 'all' or 'one', got {moved_parts!r}")
        self.model, self.params, self.budgets = model, params, budgets
        self.batch_size = int(batch_size)
        self.config = config or {}
        self.moved_parts = moved_parts
        self._apply = jax.jit(predictor(model, moved_parts))

    @classmethod
    def from_pretrained(
        cls, name_or_path, *, batch_size: int = 8, moved_parts: str = "all"
    ) -> Repairer:
        """Load a shipped checkpoint by name (``"chairs"``, ``"tables"``, ``"mugs"``) or a path."""
        model, params, budgets, config = load_checkpoint(name_or_path)
        return cls(
            model, params, budgets, batch_size=batch_size, config=config, moved_parts=moved_parts
        )

    def predict_poses(self, batch) -> tuple[np.ndarray, np.ndarray]:
        """Poses for a batch of padded objects.

        Args:
          batch: a :class:`~repair_jax.repair.RepairBatch` or
            :class:`~repair_jax.parts.PartBatch` with a leading ``[B]`` and this repairer's
            budgets (``points [B, P, N, 3]``, ``point_mask``, ``part_mask``, ``centers``,
            ``adjacency``).

        Returns:
          ``translations [B, P, 3]``, ``quaternions [B, P, 4]`` (numpy); identity for padding.
        """
        p, n = self.budgets.max_parts, self.budgets.points_per_part
        points = np.asarray(batch.points, np.float32)
        if points.ndim != 4 or points.shape[1:] != (p, n, 3):
            raise ValueError(
                f"predict_poses: points must be [B, {p}, {n}, 3] (this checkpoint's budgets), "
                f"got {points.shape}"
            )
        point_mask = np.asarray(batch.point_mask, bool)
        part_mask = np.asarray(batch.part_mask, bool)
        if not np.all(np.isfinite(points[point_mask])):
            raise ValueError("predict_poses: points contain NaN or inf")
        fields = [
            points,
            point_mask,
            part_mask,
            np.asarray(batch.centers, np.float32),
            np.asarray(batch.adjacency, bool),
        ]
        ts, qs = [], []
        for chunk, real in parts_lib.chunks(fields, self.batch_size):
            t, q = self._apply(self.params, *chunk)
            ts.append(np.asarray(t)[:real])
            qs.append(np.asarray(q)[:real])
        return np.concatenate(ts), np.concatenate(qs)

    def _prepare(self, obj, seed: int, segmentation: str):
        """``(points [M, 3], segment ids [M], meshes or None)`` of one input object."""
        b = self.budgets
        if isinstance(obj, objects.PartedObject):
            points, gt_ids = sampling.sample_surface_points(obj, b.num_points, seed)
            if segmentation == "gt":
                return points, gt_ids, obj
            return points, segment_lib.segment(obj, points, method="coacd"), obj
        if isinstance(obj, trimesh.Trimesh):
            parted = objects.PartedObject("object", ("object",), (obj,), name="mesh")
            points, _ = sampling.sample_surface_points(parted, b.num_points, seed)
            return points, segment_lib.segment(obj, points, method="coacd"), parted
        if isinstance(obj, tuple | list) and len(obj) == 2:
            points, ids = (np.asarray(x) for x in obj)
            if points.ndim != 2 or points.shape[-1] != 3 or ids.shape != points.shape[:1]:
                raise ValueError(
                    f"repair: a cloud must be (points [M, 3], part_ids [M]); got {points.shape} "
                    f"and {ids.shape}"
                )
            if not np.all(np.isfinite(points)):
                raise ValueError("repair: the point cloud contains NaN or inf")
            return points.astype(np.float32), ids, None
        raise TypeError(
            f"repair: expected a PartedObject, a trimesh.Trimesh or (points, part_ids), got "
            f"{type(obj).__name__}"
        )

    def repair(self, objects, *, segmentation: str = "gt", seed: int = 0) -> list[RepairResult]:
        """Segment, pad, predict in jitted batches and apply the poses.

        Args:
          objects: a list of ``PartedObject`` (parts known: ``segmentation="gt"`` uses them,
            ``"coacd"`` segments their union), ``trimesh.Trimesh`` (always CoACD), or
            ``(points [M, 3], part_ids [M])`` clouds already segmented.
          segmentation: for parted objects, ``"gt"`` or ``"coacd"``.
          seed: seed of the surface sampling and resampling.

        Returns:
          One :class:`RepairResult` per object, in order.
        """
        b = self.budgets
        prepared, batches = [], []
        for i, obj in enumerate(objects):
            points, ids, parted = self._prepare(obj, seed + i, segmentation)
            if np.unique(ids).size < 2:
                raise ValueError(f"repair: object {i} has one segment only; nothing to repair")
            pb = parts_lib.pad_parts(
                points,
                ids,
                max_parts=b.max_parts,
                points_per_part=b.points_per_part,
                seed=seed + i,
                adjacency="full",
                merge_excess=False,
            )
            adj = repair_lib._adjacency(pb.points, pb.point_mask, pb.part_mask, b)
            batches.append(pb._replace(adjacency=adj))
            _, contiguous = np.unique(ids, return_inverse=True)
            prepared.append((points, contiguous.astype(np.int32), parted))
        stacked = parts_lib.stack_batches(batches)
        t_all, q_all = self.predict_poses(stacked)
        results = []
        for i, (points, seg, parted) in enumerate(prepared):
            k = int(stacked.num_parts[i])
            t, q, c = t_all[i, :k], q_all[i, :k], np.asarray(stacked.centers[i, :k])
            after = _apply_per_point(points, seg, c, t, q)
            mesh = None
            if parted is not None:
                mesh = _repair_mesh(
                    parted,
                    points,
                    seg,
                    c,
                    t,
                    q,
                    gt=segmentation == "gt" and len(parted.meshes) == k,
                )
            results.append(RepairResult(points, after.astype(np.float32), seg, t, q, c, mesh))
        return results


def _apply_per_point(points, seg, centers, t, q) -> np.ndarray:
    """Apply segment ``seg[i]``'s pose to point ``i``. Host-side numpy."""
    r = np.asarray(geometry.quat_to_matrix(jnp.asarray(q)))  # [K, 3, 3]
    local = points - centers[seg]
    return np.einsum("mij,mj->mi", r[seg], local) + centers[seg] + t[seg]


def _pose_matrix(center, t, q) -> np.ndarray:
    r = np.asarray(geometry.quat_to_matrix(jnp.asarray(q)), np.float64)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = center + t - r @ center
    return m


def _repair_mesh(parted, points, seg, centers, t, q, *, gt: bool) -> trimesh.Trimesh:
    """Move mesh pieces by their segment's pose: whole parts for ``gt``, else faces assigned to
    the segment of their nearest sampled point."""
    if gt:
        moved = [
            m.copy().apply_transform(_pose_matrix(centers[k], t[k], q[k]))
            for k, m in enumerate(parted.meshes)
        ]
        return trimesh.util.concatenate(moved)
    from scipy.spatial import cKDTree

    mesh = parted.combined()
    _, nearest = cKDTree(points).query(mesh.triangles_center)
    face_seg = seg[nearest]
    pieces = []
    for k in np.unique(face_seg):
        sub = mesh.submesh([np.flatnonzero(face_seg == k)], append=True)
        pieces.append(sub.apply_transform(_pose_matrix(centers[k], t[k], q[k])))
    return trimesh.util.concatenate(pieces)


# --------------------------------------------------------------------------------------------
# Shipped checkpoints
# --------------------------------------------------------------------------------------------

#: The fixed check set of a shipped checkpoint: these objects (class, seed) damaged by the
#: default protocol with ``gt`` segmentation. Its metrics are stored in ``config.json`` and
#: re-measured by the tests, so a checkpoint cannot silently stop matching the code.
CHECK_SEEDS = (9001, 9002, 9003, 9004)


def check_set(label: str, budgets: repair_lib.RepairBudgets) -> repair_lib.RepairBatch:
    """The fixed check objects of a class as a stacked :class:`~repair_jax.repair.RepairBatch`."""
    examples = [
        repair_lib.make_repair_example(shapes_lib.generate(label, s), s, budgets=budgets)
        for s in CHECK_SEEDS
    ]
    return repair_lib.stack(examples)


def check_metrics(repairer: Repairer, label: str) -> dict[str, float]:
    """Mean repair metrics of ``repairer`` on the check set of ``label``."""
    batch = check_set(label, repairer.budgets)
    t, q = repairer.predict_poses(batch)
    m = repair_lib._metrics(
        batch.points, batch.target, batch.point_mask, batch.part_mask, batch.centers, t, q
    )
    return {k: repair_lib._nanmean(np.asarray(v)) for k, v in m.items()}


def ship_checkpoint(source, name: str, label: str, *, note: str = "") -> Path:
    """Copy a trained checkpoint into the package as ``name``, recording its check metrics."""
    import shutil

    dest = SHIPPED_DIR / name
    if dest.exists():
        raise FileExistsError(f"{dest} exists; remove it first to replace the shipped checkpoint")
    shutil.copytree(resolve_checkpoint(source), dest)
    repairer = Repairer.from_pretrained(dest)
    config = json.loads((dest / "config.json").read_text())
    config["check"] = {
        "label": label,
        "seeds": list(CHECK_SEEDS),
        "metrics": check_metrics(repairer, label),
    }
    if note:
        config["note"] = note
    (dest / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    return dest
