"""The ``manifest.json`` of a real-mesh folder: reading and checking it, and loading its objects.

A manifest is a JSON list with one entry per object::

    [{"name": "my_chair", "file": "my_chair/chair.obj", "class": "chair", "up_axis": "y",
      "parts": "none", "source": "where it came from", "front": "+z"},
     {"name": "my_table", "files": ["table/top.obj", "table/leg1.obj", ...], "class": "table",
      "up_axis": "z", "parts": "files"}]

Fields:
  name: unique, names the object in every table and figure.
  file: the mesh file, relative to the manifest's folder (or absolute). Not for ``"files"``.
  files: for ``parts: "files"`` only: one file per part (a non-empty list).
  class: ``chair``, ``table`` or ``mug`` (the checkpoint the object is repaired with).
  up_axis: ``x``, ``y`` or ``z``: the file axis that points up (turned to the library's z-up).
  parts: how the ground-truth parts are given: ``groups`` (the file's OBJ groups/objects),
    ``files`` (one file per part), ``components`` or ``none`` (not given: the connected pieces of
    the position-welded mesh are taken as the parts).
  source: optional, free text (reported).
  front: optional, the file axis the object's front faces (``+x``, ``-y``, ...); reported only,
    nothing assumes it.

:func:`read_manifest` checks every entry and raises one :class:`ManifestError` that lists every
problem, each naming the entry and the field. :func:`load_entry` loads one entry with
``repair_jax.data.meshio.load_mesh_parts`` (cleaned, turned z-up, normalised).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
from pathlib import Path

import trimesh

from repair_jax import objects
from repair_jax.data import meshio

CLASSES = ("chair", "table", "mug")
UP_AXES = ("x", "y", "z")
PART_SOURCES = ("groups", "files", "components", "none")
FRONTS = ("+x", "-x", "+y", "-y", "+z", "-z")
_KNOWN_FIELDS = {"name", "file", "files", "class", "up_axis", "parts", "source", "front"}

#: The loader's ``parts=`` for each manifest ``parts`` value other than ``"files"``; ``"groups"``
#: is the run's ``groups_parts`` setting (``"components"`` by default: on the development set the
#: group structure adds nothing over the connected pieces).
LOADER_PARTS = {"none": "components", "components": "components"}


class ManifestError(ValueError):
    """A manifest that cannot be used; the message lists every problem (entry and field)."""


@dataclasses.dataclass(frozen=True)
class ManifestEntry:
    """One checked manifest entry (paths resolved against the manifest's folder).

    Attributes:
      name: the object's name.
      label: its class (``chair``, ``table``, ``mug``).
      up_axis: ``x``, ``y`` or ``z``.
      parts: ``groups``, ``files``, ``components`` or ``none``.
      files: the mesh file (one) or, for ``parts="files"``, one file per part.
      source: free text or ``""``.
      front: ``+x`` ... ``-z`` or ``""`` when not given.
    """

    name: str
    label: str
    up_axis: str
    parts: str
    files: tuple[str, ...]
    source: str = ""
    front: str = ""


def _choice(entry: dict, field: str, allowed, problems: list[str], where: str) -> str:
    value = entry.get(field)
    if value is None:
        problems.append(f"{where}: field {field!r} is missing (one of {', '.join(allowed)})")
        return ""
    if value not in allowed:
        problems.append(
            f"{where}: field {field!r}: {value!r} is not one of {', '.join(map(repr, allowed))}"
        )
        return ""
    return value


def _files(entry: dict, root: Path, parts: str, problems: list[str], where: str) -> list[str]:
    """The entry's mesh files, resolved, each checked to exist."""
    field = "files" if parts == "files" else "file"
    value = entry.get(field)
    if parts == "files":
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            problems.append(f"{where}: field 'files' must be a non-empty list of file names")
            return []
        names = value
    else:
        if not isinstance(value, str) or not value:
            problems.append(f"{where}: field 'file' must be a file name, got {value!r}")
            return []
        names = [value]
    resolved = [str(root / n) for n in names]
    for name, path in zip(names, resolved, strict=True):
        if not os.path.isfile(path):
            problems.append(f"{where}: field {field!r}: {name!r}: no such file ({path})")
    return resolved


def _entry(raw, index: int, root: Path, problems: list[str]) -> ManifestEntry | None:
    """One entry checked (its problems appended), or None if it is not an object at all."""
    if not isinstance(raw, dict):
        problems.append(f"entry {index}: must be a JSON object, got {type(raw).__name__}")
        return None
    name = raw.get("name")
    where = f"entry {index} ({name!r})" if isinstance(name, str) and name else f"entry {index}"
    if not isinstance(name, str) or not name:
        problems.append(f"{where}: field 'name' must be a non-empty string, got {name!r}")
    label = _choice(raw, "class", CLASSES, problems, where)
    up_axis = _choice(raw, "up_axis", UP_AXES, problems, where)
    parts = _choice(raw, "parts", PART_SOURCES, problems, where)
    files = _files(raw, root, parts, problems, where)
    front = raw.get("front", "")
    if front and front not in FRONTS:
        problems.append(f"{where}: field 'front': {front!r} is not one of {', '.join(FRONTS)}")
    unknown = sorted(set(raw) - _KNOWN_FIELDS)
    if unknown:
        problems.append(f"{where}: unknown field(s) {unknown}; known: {sorted(_KNOWN_FIELDS)}")
    source = raw.get("source", "")
    return ManifestEntry(str(name), label, up_axis, parts, tuple(files), str(source), front)


def read_manifest(data_dir) -> list[ManifestEntry]:
    """The checked entries of ``data_dir/manifest.json``.

    Raises:
      ManifestError: no manifest, not JSON, not a non-empty list, or entries with problems
        (every problem listed, each naming the entry and the field: a missing file, an unknown
        class, a bad up axis, a repeated name, ...).
    """
    root = Path(data_dir)
    path = root / "manifest.json"
    if not path.is_file():
        raise ManifestError(f"{path}: no such file (a real-mesh folder needs a manifest.json)")
    try:
        raw = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ManifestError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(raw, list) or not raw:
        raise ManifestError(f"{path}: must be a non-empty JSON list of entries")
    problems: list[str] = []
    entries = [_entry(item, i, root, problems) for i, item in enumerate(raw)]
    names = [e.name for e in entries if e is not None]
    for name in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"name {name!r} is used by {names.count(name)} entries")
    if problems:
        raise ManifestError(f"{path}: {len(problems)} problem(s):\n  " + "\n  ".join(problems))
    return [e for e in entries if e is not None]


def check_loader() -> None:
    """``RuntimeError`` unless ``meshio.load_mesh_parts`` takes ``parts=`` and
    ``return_report=`` (the cleaning loader this experiment is written against)."""
    params = inspect.signature(meshio.load_mesh_parts).parameters
    missing = [p for p in ("parts", "return_report") if p not in params]
    if missing:
        raise RuntimeError(
            "experiments.real_meshes needs repair_jax.data.meshio.load_mesh_parts with "
            f"{' and '.join(p + '=' for p in missing)} (the cleaning loader of issue 13); "
            "this library's loader lacks them"
        )


def _load_files(entry: ManifestEntry) -> tuple[objects.PartedObject, list]:
    """A ``parts="files"`` entry: each file one part (its groups joined), normalised together."""
    meshes, names, reports = [], [], []
    for path in entry.files:
        part, report = meshio.load_mesh_parts(
            path,
            label=entry.label,
            up_axis=entry.up_axis,
            normalize=False,
            parts="groups",
            return_report=True,
        )
        meshes.append(trimesh.util.concatenate(list(part.meshes)))
        stem = Path(path).stem
        names.append(stem if stem not in names else f"{stem}_{len(names)}")
        reports.append(report)
    obj = objects.PartedObject(entry.label, tuple(names), tuple(meshes), entry.name)
    return objects.normalize(obj), reports


def load_entry(entry: ManifestEntry, *, groups_parts: str = "components"):
    """``(PartedObject, [LoadReport, ...], loader parts mode)`` of one entry: cleaned, z-up,
    normalised (``load_mesh_parts(..., normalize=True)``); named ``entry.name``.

    ``groups_parts``: the loader's ``parts=`` for a ``parts="groups"`` entry (``"groups"``,
    ``"components"`` or ``"group_components"``).
    """
    if entry.parts == "files":
        obj, reports = _load_files(entry)
        mode = "files"
    else:
        mode = groups_parts if entry.parts == "groups" else LOADER_PARTS[entry.parts]
        obj, report = meshio.load_mesh_parts(
            entry.files[0],
            label=entry.label,
            up_axis=entry.up_axis,
            normalize=True,
            parts=mode,
            return_report=True,
        )
        reports = [report]
    return dataclasses.replace(obj, name=entry.name), reports, mode
