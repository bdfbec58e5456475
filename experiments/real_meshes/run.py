"""The real-mesh evaluation: every manifest object loaded, segmented and repaired.

Per object (:func:`evaluate_object`):

1. **loading** (:func:`experiments.real_meshes.manifest.load_entry`): cleaned, z-up,
   normalised; the ground-truth parts are the connected pieces of the welded mesh (or one part
   per file); an object of one piece has unknown parts;
2. **segmentation** (:func:`segmentation_scores`): each backend of ``config.methods`` on
   ``config.num_points`` points sampled with ``sample_surface_points`` (seed ``config.seed``):
   the adjusted Rand index against the ground-truth parts where they are known, the segment count
   always, seconds, and any error caught and recorded by name (the run goes on);
3. **repair** (:func:`repair_scores`, objects with at least two known parts): the project's test
   protocol (:func:`repair_jax.repair.make_repair_example`, ``gt`` parts, one part damaged, the
   checkpoint's budgets and damage) repaired by the class's shipped checkpoint with
   ``moved_parts="one"``, ``config.seeds`` examples in two frames: ``loaded`` (as loaded and
   normalised) and ``moved`` (a random yaw about z, scale and offset applied to the model's input,
   the predicted poses mapped back before scoring, :func:`to_moved_frame`,
   :func:`poses_to_loaded_frame`). Scored by :func:`repair_jax.repair.batch_metrics`: moved part
   placed (part Chamfer under ``repair_jax.metrics.PART_CD_THRESHOLD``), untouched parts kept,
   and the identity (no repair) for reference.

:func:`run` does every object and writes ``results.json``, ``results.md`` and the figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from experiments.real_meshes import manifest as manifest_lib
from experiments.real_meshes import report
from experiments.real_meshes.presets import RealMeshConfig
from repair_jax import geometry, objects, repair, segment
from repair_jax import parts as parts_lib
from repair_jax.data import sampling
from repair_jax.data.damage import DamageConfig
from repair_jax.metrics import PART_CD_THRESHOLD
from repair_jax.nn.part_graph import identity_poses
from repair_jax.repair import frame as frame_lib
from repair_jax.repair.loss import DAMAGE_TOL

#: The shipped checkpoint of each class.
CHECKPOINTS = {"chair": "chairs", "table": "tables", "mug": "mugs"}

#: The repair figures of a frame, from :func:`repair_jax.repair.batch_metrics`.
REPAIR_METRICS = ("moved_success", "untouched_success", "cd_before", "cd_after")


def error_text(exc: BaseException) -> str:
    """An error as ``"TypeName: message"`` (what a failure row records)."""
    return f"{type(exc).__name__}: {exc}"


# --------------------------------------------------------------------------------------------
# Segmentation
# --------------------------------------------------------------------------------------------


def segmentation_score(gt_ids: np.ndarray | None, pred_ids: np.ndarray) -> dict:
    """``{"ari", "segments"}`` of one segmentation ``pred_ids [N]``: the adjusted Rand index
    against ``gt_ids [N]`` (None when the parts are unknown: ``ari`` None) and the segment count
    (distinct ids)."""
    ari = None if gt_ids is None else float(segment.adjusted_rand_index(gt_ids, pred_ids))
    return {"ari": ari, "segments": int(np.unique(pred_ids).size)}


def segmentation_scores(obj, points, gt_ids, methods) -> tuple[dict, dict]:
    """Each backend of ``methods`` on ``points [N, 3]`` of ``obj``: ``({method: {"ari",
    "segments", "seconds", "error"}}, {method: ids [N] or None})``; an error is caught and
    recorded (``ari``/``segments`` None), never raised. ``gt_ids [N]`` or None (unknown parts).

    The backends see the object as ONE mesh (its parts concatenated, as a user's file without
    part structure would be): the parts they are scored against are not handed to them."""
    whole = objects.PartedObject(obj.label, ("object",), (obj.combined(),), obj.name)
    scores, labels = {}, {}
    for method in methods:
        start = time.perf_counter()
        try:
            ids = segment.segment(whole, points, method=method)
            row = {**segmentation_score(gt_ids, ids), "error": None}
        except Exception as e:  # a failure row, not a crash: every backend's error is recorded
            ids, row = None, {"ari": None, "segments": None, "error": error_text(e)}
        row["seconds"] = time.perf_counter() - start
        scores[method], labels[method] = row, ids
    return scores, labels


# --------------------------------------------------------------------------------------------
# The moved frame
# --------------------------------------------------------------------------------------------


def moved_frame(seed: int, config: RealMeshConfig) -> tuple[float, float, np.ndarray]:
    """``(yaw, scale, offset [3])`` of example ``seed``'s moved frame
    (:func:`repair_jax.repair.frame.random_frame` with the config's ranges)."""
    fr = frame_lib.random_frame(seed, scale_range=config.scale_range, max_offset=config.max_offset)
    return fr.yaw, fr.scale, fr.offset


def to_moved_frame(
    batch: repair.RepairBatch, yaw: float, scale: float, offset, budgets: parts_lib.Budgets
) -> repair.RepairBatch:
    """One example (no leading dim) in the frame ``x -> scale * R_z(yaw) x + offset``
    (:func:`repair_jax.repair.frame.to_frame`: the part graph rebuilt with ``budgets``)."""
    return frame_lib.to_frame(batch, frame_lib.Frame(yaw, scale, np.asarray(offset)), budgets)


def poses_to_loaded_frame(translation, quaternion, yaw: float, scale: float):
    """Poses predicted in the moved frame as poses in the loaded frame
    (:func:`repair_jax.repair.frame.poses_from_frame`; the offset cancels)."""
    return frame_lib.poses_from_frame(
        translation, quaternion, frame_lib.Frame(yaw, scale, np.zeros(3))
    )


def predict(repairer, batch):
    """The repairer's poses of a stacked batch in its own frame: by yaw hypotheses
    (:meth:`repair_jax.Repairer.predict_poses_any_frame`) for a checkpoint trained for any
    frame, else the plain model poses (then the one-motion prior)."""
    if repairer.frame == "any":
        return repairer.predict_poses_any_frame(batch)
    return repairer.predict_poses(batch)


# --------------------------------------------------------------------------------------------
# Repair
# --------------------------------------------------------------------------------------------


def checkpoint_damage(repairer) -> DamageConfig:
    """The damage the checkpoint was trained and tested with (its config), else the default."""
    damage = (repairer.config.get("repair_config") or {}).get("damage")
    return DamageConfig(**damage) if damage else DamageConfig()


#: A segment counts as moved by a repair, or by the damage, when one of its points moves
#: farther than this: the training loss's damage tolerance (normalised units, objects of
#: extent 1; the damage moves a part by 0.1 or turns it by 15 degrees at least).
MOVED_TOL = DAMAGE_TOL


def _largest_motion(points, moved, mask) -> list[int | None]:
    """Per example of ``[B, P, N, 3]`` clouds, the segment whose points moved the farthest
    (``None`` where none moved more than :data:`MOVED_TOL`)."""
    gap = np.where(mask, np.linalg.norm(np.asarray(moved) - np.asarray(points), axis=-1), 0.0)
    per_segment = gap.max(-1)
    best = per_segment.argmax(-1)
    return [int(k) if per_segment[i, k] > MOVED_TOL else None for i, k in enumerate(best)]


def attribution(batch: repair.RepairBatch, translation, quaternion) -> dict[str, list]:
    """Which segment the damage moved and which one the repair moved, per example of a stacked
    batch (``damaged_segment`` / ``moved_segment``: ``[B]`` segment indices, None for none), so
    that a miss reads as the right part placed imprecisely or another part moved."""
    mask = np.asarray(batch.point_mask & batch.part_mask[..., None])
    repaired = geometry.apply_pose_about(
        jnp.asarray(batch.points), jnp.asarray(batch.centers), translation, quaternion
    )
    return {
        "damaged_segment": _largest_motion(batch.points, batch.target, mask),
        "moved_segment": _largest_motion(batch.points, repaired, mask),
    }


def frame_scores(batch: repair.RepairBatch, translation, quaternion) -> dict[str, list]:
    """Per-example :data:`REPAIR_METRICS` of a stacked batch and its poses (``[B, P, 3]``,
    ``[B, P, 4]``), the identity's ``identity_moved_success`` (NaN where an example has no such
    parts) and the :func:`attribution`: ``{name: [B] list}``."""
    m = repair.batch_metrics(batch, translation, quaternion)
    t0, q0 = identity_poses(jnp.asarray(batch.part_mask))
    ident = repair.batch_metrics(batch, t0, q0)
    out = {k: np.asarray(m[k], np.float64).tolist() for k in REPAIR_METRICS}
    out["identity_moved_success"] = np.asarray(ident["moved_success"], np.float64).tolist()
    out.update(attribution(batch, translation, quaternion))
    return out


def repair_examples(obj, repairer, config: RealMeshConfig) -> tuple[list, list, dict]:
    """``(examples, seeds, {seed: error})``: the protocol's damaged examples of ``obj`` (one per
    seed ``config.seed + k``); a seed whose example fails is recorded, not raised."""
    damage = checkpoint_damage(repairer)
    examples, seeds, errors = [], [], {}
    for k in range(config.seeds):
        seed = config.seed + k
        try:
            ex = repair.make_repair_example(
                obj, seed, budgets=repairer.budgets, segmentation="gt", damage=damage
            )
        except Exception as e:  # recorded per seed: the other seeds still run
            errors[seed] = error_text(e)
            continue
        examples.append(ex)
        seeds.append(seed)
    return examples, seeds, errors


def repair_scores(obj, repairer, config: RealMeshConfig) -> tuple[dict, dict | None]:
    """Both frames' per-example scores of one object: ``({"seeds", "errors", "loaded":
    {metric: [S]}, "moved": {...}, "moved_frames": [...]}, figure data or None)``."""
    examples, seeds, errors = repair_examples(obj, repairer, config)
    row = {"seeds": seeds, "errors": {str(s): e for s, e in errors.items()}}
    # gt segments are the parts in order unless the budget merged some (then no names).
    real = {int(ex.part_mask.sum()) for ex in examples}
    row["segment_names"] = list(obj.part_names) if real == {obj.num_parts} else None
    if not examples:
        return row, None
    batch = repair.stack(examples)
    t, q = predict(repairer, batch)
    row["loaded"] = frame_scores(batch, t, q)
    frames = [moved_frame(s, config) for s in seeds]
    moved = repair.stack(
        [to_moved_frame(ex, *f, repairer.budgets) for ex, f in zip(examples, frames, strict=True)]
    )
    tm, qm = predict(repairer, moved)
    back = [poses_to_loaded_frame(tm[i], qm[i], f[0], f[1]) for i, f in enumerate(frames)]
    row["moved"] = frame_scores(
        batch, np.stack([b[0] for b in back]), np.stack([b[1] for b in back])
    )
    row["moved_frames"] = [
        {"yaw_deg": float(np.degrees(f[0])), "scale": f[1], "offset": f[2].tolist()} for f in frames
    ]
    figure = {"points": batch.points[0], "mask": batch.point_mask[0] & batch.part_mask[0][:, None]}
    figure["placed"] = row["loaded"]["moved_success"][0]
    figure["repaired"] = np.asarray(
        geometry.apply_pose_about(
            jnp.asarray(batch.points[0]), jnp.asarray(batch.centers[0]), t[0], q[0]
        )
    )
    return row, figure


# --------------------------------------------------------------------------------------------
# One object, the whole run
# --------------------------------------------------------------------------------------------


def _report_text(report, path: str) -> str:
    """``str(report)`` on one line, without the file path it starts with (the row names the
    object)."""
    text = str(report)
    text = text[len(path) + 2 :] if text.startswith(f"{path}: ") else text
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _load_row(entry: manifest_lib.ManifestEntry, config: RealMeshConfig):
    """``(object or None, the loading row)``; a loading error becomes the row's ``error``."""
    row = {"name": entry.name, "class": entry.label, "up_axis": entry.up_axis}
    row.update(parts_given=entry.parts, front=entry.front or None, source=entry.source or None)
    try:
        obj, reports, mode = manifest_lib.load_entry(entry, groups_parts=config.groups_parts)
    except Exception as e:  # a failure row naming the error; the other objects still run
        row.update(error=error_text(e), parts=None, known_parts=False)
        return None, row
    row.update(
        error=None,
        loader_parts=mode,
        parts=obj.num_parts,
        known_parts=obj.num_parts >= 2,
        open_parts=int(sum(not m.is_watertight for m in obj.meshes)),
        faces=int(sum(len(m.faces) for m in obj.meshes)),
        report=[_report_text(r, path) for r, path in zip(reports, entry.files, strict=True)],
        report_fields=[
            dataclasses.asdict(r) if dataclasses.is_dataclass(r) else None for r in reports
        ],
    )
    return obj, row


def evaluate_object(entry, config: RealMeshConfig, repairers: dict) -> tuple[dict, dict]:
    """Loading, segmentation and repair rows of one manifest entry, and its figure data."""
    start = time.perf_counter()
    obj, row = _load_row(entry, config)
    figure = {"name": entry.name, "label": entry.label}
    if obj is not None:
        points, ids = sampling.sample_surface_points(obj, config.num_points, config.seed)
        gt = ids if row["known_parts"] else None
        row["segmentation"], labels = segmentation_scores(obj, points, gt, config.methods)
        figure.update(cloud=points, gt_ids=ids, labels=labels)
        target = obj if row["known_parts"] else _segmented(obj, row, config)
        if target is not None:
            try:
                row["repair"], figure["repair"] = repair_scores(
                    target, repairers[entry.label], config
                )
            except Exception as e:  # e.g. the checkpoint failed to load: a failure row
                row["repair"] = {"error": error_text(e)}
    row["seconds"] = time.perf_counter() - start
    return row, figure


def _segmented(obj, row: dict, config: RealMeshConfig):
    """The parts ``config.segmented_parts`` finds on a one-piece ``obj`` when it finds two or
    more (recorded in ``row["repair_parts"]`` and ``row["segmented_parts"]``), else None."""
    if config.segmented_parts is None:
        return None
    try:
        parts = segment.segment_parts(obj, method=config.segmented_parts)
    except Exception as e:  # recorded: the object is still segmented and reported
        row["segmented_parts"] = {"error": error_text(e)}
        return None
    row["segmented_parts"] = {"error": None, "parts": parts.num_parts}
    if parts.num_parts < 2:
        return None
    row["repair_parts"] = config.segmented_parts
    return parts


class _Repairers(dict):
    """The class checkpoints (the shipped ones, or ``checkpoints``: ``{class: checkpoint}``),
    loaded on first use (``moved_parts="one"``, ``refine``, ``snap``, ``facing_prior``,
    ``one_motion``)."""

    def __init__(
        self,
        refine: int | None = None,
        snap: bool | None = None,
        checkpoints: dict | None = None,
        facing_prior: str | None = None,
        one_motion: str | None = None,
    ):
        super().__init__()
        self.refine, self.snap, self.facing_prior = refine, snap, facing_prior
        self.one_motion = one_motion
        self.checkpoints = {**CHECKPOINTS, **(checkpoints or {})}

    def __missing__(self, label: str):
        self[label] = repair.Repairer.from_pretrained(
            self.checkpoints[label],
            moved_parts="one",
            refine=self.refine,
            snap=self.snap,
            facing_prior=self.facing_prior,
            one_motion=self.one_motion,
        )
        return self[label]


def _progress_line(i: int, n: int, row: dict) -> str:
    head = f"[{i}/{n}] {row['name']} ({row['class']})"
    if row["error"]:
        return f"{head}: LOAD FAILED {row['error'][:160]}"
    parts = f"{row['parts']} parts ({row['open_parts']} open)" if row["known_parts"] else "1 piece"
    if row.get("repair_parts"):
        parts += f" ({row['segmented_parts']['parts']} {row['repair_parts']} segments repaired)"
    segs = []
    for method, s in row["segmentation"].items():
        if s["error"]:
            segs.append(f"{method} FAILED {s['error'][:80]}")
        else:
            ari = "" if s["ari"] is None else f" ARI {s['ari']:.2f}"
            segs.append(f"{method} K={s['segments']}{ari} ({s['seconds']:.1f} s)")
    line = f"{head}: {parts}; " + "; ".join(segs)
    rep = row.get("repair")
    if rep and "loaded" in rep:
        placed = [np.nansum(rep[f]["moved_success"]) for f in ("loaded", "moved")]
        line += f"; placed loaded {placed[0]:.0f}/{len(rep['seeds'])}, moved {placed[1]:.0f}"
    elif rep:
        line += f"; repair FAILED {str(rep.get('error') or rep.get('errors'))[:120]}"
    return line + f" [{row['seconds']:.1f} s]"


def _jsonable(x):
    """``x`` with NaN/inf floats as None (strict JSON) and tuples as lists."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def run(
    config: RealMeshConfig, data_dir, out, *, command: str = "", machine: str = "", progress=True
) -> dict:
    """Evaluate every entry of ``data_dir/manifest.json``; write ``results.json``,
    ``results.md`` and ``<name>.png`` per object into ``out``. Returns the results."""
    manifest_lib.check_loader()
    entries = manifest_lib.read_manifest(data_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    repairers = _Repairers(
        config.refine,
        config.snap,
        dict(config.checkpoints),
        config.facing_prior,
        config.one_motion,
    )
    rows = []
    for i, entry in enumerate(entries, 1):
        row, figure = evaluate_object(entry, config, repairers)
        rows.append(row)
        if config.figures:
            row["figure"] = report.plot_object(figure, out / f"{entry.name}.png")
        if progress:
            print(_progress_line(i, len(entries), row), flush=True)
    results = {
        "command": command,
        "machine": machine,
        "load_average_at_end": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "data": os.fspath(data_dir),
        "config": dataclasses.asdict(config),
        "part_cd_threshold": PART_CD_THRESHOLD,
        "wall_seconds": time.perf_counter() - start,
        "objects": rows,
    }
    results["summary"] = report.summarise(results)
    (out / "results.json").write_text(json.dumps(_jsonable(results), indent=1, default=str) + "\n")
    (out / "results.md").write_text(report.results_markdown(results))
    return results
