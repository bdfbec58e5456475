"""Loading meshes from files as parted objects: user files, ShapeNetCore folders, PartNet objects.

* ``load_mesh_parts``: any file trimesh reads (OBJ, PLY, STL, OFF, GLB, GLTF). A scene with several
  geometries gives one part per geometry instance (scene-graph transforms applied); an OBJ gives
  one part per ``g`` group / ``o`` object; a single mesh gives one part.
* ``load_shapenet_folder``: ShapeNetCore v1 (``<root>/<synset>/<id>/model.obj``) or v2
  (``<root>/<synset>/<id>/models/model_normalized.obj``); each model is one part (ShapeNet's OBJ
  groups are material groups, not semantic parts: use PartNet for ground-truth parts).
* ``load_partnet_object``: a PartNet object folder (``result.json`` + ``objs/*.obj``); each leaf
  of the part hierarchy is one part.

ShapeNet and PartNet are y-up; their loaders turn them z-up (``(x, y, z) -> (x, -z, y)``) and, by
default, normalise them like the generated objects (bounding box centred on x/y, min z = 0,
largest extent 1; see ``repair_jax.data.shapes``). ``load_mesh_parts`` leaves a user's geometry
as it is unless asked (``up_axis="y"``, ``normalize=True``).
"""

from __future__ import annotations

import json
import os
from collections import Counter

import numpy as np
import trimesh

from repair_jax.objects import PartedObject, normalize, validate_mesh

SHAPENET_SYNSETS = {"chair": "03001627", "table": "04379243", "mug": "03797390"}

_Y_UP_TO_Z_UP = trimesh.transformations.rotation_matrix(np.pi / 2, (1.0, 0, 0))


def _read(path) -> list[tuple[str, trimesh.Trimesh]]:
    """(name, mesh) for every triangle geometry in the file, transforms applied."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    kwargs = {}
    if path.lower().endswith(".obj"):
        kwargs = dict(
            split_groups=True, split_objects=True, group_material=False, skip_materials=True
        )
    try:
        loaded = trimesh.load(path, force=None, process=False, **kwargs)
    except Exception as exc:  # trimesh raises many types for unreadable input
        raise ValueError(f"{path}: not a readable mesh file ({type(exc).__name__}: {exc})") from exc
    if isinstance(loaded, trimesh.Trimesh):
        items = [(os.path.splitext(os.path.basename(path))[0], loaded)]
    elif isinstance(loaded, trimesh.Scene):
        items = []
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry[geom_name]
            if isinstance(geom, trimesh.Trimesh):
                mesh = geom.copy()
                mesh.apply_transform(transform)
                items.append((str(node), mesh))
    else:
        items = []
    if not items:
        raise ValueError(
            f"{path}: not a mesh: the file has no triangle geometry (trimesh loaded "
            f"{type(loaded).__name__})"
        )
    for name, mesh in items:
        # Loaded unprocessed so that NaN vertices are reported, not silently dropped.
        validate_mesh(mesh, where=f"{path} (part {name!r})")
        mesh.process()  # merge duplicate vertices (STL, GLB store them per face)
    return items


def _unique_names(names) -> tuple[str, ...]:
    """Names repeated in ``names`` get ``_0, _1, ...`` suffixes in order; unique ones stay."""
    counts = Counter(names)
    seen = Counter()
    out = []
    for n in names:
        if counts[n] > 1:
            out.append(f"{n}_{seen[n]}")
            seen[n] += 1
        else:
            out.append(n)
    return tuple(out)


def _orient(obj: PartedObject, up_axis: str, do_normalize: bool) -> PartedObject:
    if up_axis not in ("y", "z"):
        raise ValueError(f"{obj.name}: up_axis must be 'y' or 'z', got {up_axis!r}")
    if up_axis == "y":
        meshes = tuple(m.copy().apply_transform(_Y_UP_TO_Z_UP) for m in obj.meshes)
        obj = PartedObject(obj.label, obj.part_names, meshes, obj.name)
    return normalize(obj) if do_normalize else obj


def load_mesh_parts(
    path, *, label: str = "", up_axis: str = "z", normalize: bool = False
) -> PartedObject:
    """A mesh file as a PartedObject (one part per scene geometry / OBJ group, or one part).

    Args:
      path: an OBJ, PLY, STL, OFF, GLB or GLTF file.
      label: the object's class, stored as is.
      up_axis: ``"z"`` (kept) or ``"y"`` (rotated to z-up).
      normalize: centre on x/y, put on z = 0, scale the largest extent to 1.
    Raises:
      FileNotFoundError: no such file.
      ValueError: trimesh cannot read it, it holds no triangle geometry, or a part is empty, has
        non-finite vertices or zero area (the message names the file and the part).
    """
    items = _read(path)
    names = _unique_names([n for n, _ in items])
    obj = PartedObject(label, names, tuple(m for _, m in items), os.fspath(path))
    return _orient(obj, up_axis, normalize)


def _shapenet_label(synset_or_label: str) -> tuple[str, str]:
    if synset_or_label in SHAPENET_SYNSETS:
        return SHAPENET_SYNSETS[synset_or_label], synset_or_label
    for label, synset in SHAPENET_SYNSETS.items():
        if synset == synset_or_label:
            return synset, label
    return synset_or_label, synset_or_label


def load_shapenet_folder(
    root,
    *,
    synset_or_label: str,
    limit: int | None = None,
    normalize: bool = True,
    skip_errors: bool = False,
) -> list[PartedObject]:
    """Models of one ShapeNetCore category, sorted by model id, each as a one-part object.

    Args:
      root: the ShapeNetCore folder (holding ``<synset>/`` folders), v1 or v2 layout.
      synset_or_label: ``"chair" | "table" | "mug"`` or a synset id such as ``"03001627"``.
      limit: load at most this many models.
      normalize: put each model in the generator convention (z-up is always applied).
      skip_errors: skip models that fail to load instead of raising.
    Returns:
      objects labelled ``"chair"`` etc. (or the synset id for other categories), named by path.
    """
    synset, label = _shapenet_label(synset_or_label)
    folder = os.path.join(os.fspath(root), synset)
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"{folder}: no ShapeNet category folder for {synset_or_label!r}")
    if limit is not None and limit < 0:
        raise ValueError(f"limit must be non-negative, got {limit}")
    out = []
    for model_id in sorted(os.listdir(folder)):
        if limit is not None and len(out) >= limit:
            break
        candidates = [
            os.path.join(folder, model_id, "models", "model_normalized.obj"),
            os.path.join(folder, model_id, "model.obj"),
        ]
        path = next((p for p in candidates if os.path.isfile(p)), None)
        if path is None:
            continue
        try:
            items = _read(path)
        except ValueError:
            if skip_errors:
                continue
            raise
        mesh = trimesh.util.concatenate([m for _, m in items])
        obj = PartedObject(label, ("object",), (mesh,), path)
        out.append(_orient(obj, "y", normalize))
    return out


def _partnet_leaves(node: dict, where: str) -> list[dict]:
    if not isinstance(node, dict) or "name" not in node:
        raise ValueError(f"{where}: a result.json node without a 'name': {str(node)[:80]}")
    children = node.get("children") or []
    if not children:
        return [node]
    return [leaf for child in children for leaf in _partnet_leaves(child, where)]


def load_partnet_object(obj_dir, *, normalize: bool = True) -> PartedObject:
    """A PartNet object: each leaf node of ``result.json`` is a part, the concatenation of the
    meshes ``objs/<stem>.obj`` listed in its ``"objs"``.

    The label is ``meta.json``'s ``model_cat`` when present, else the root node's name, in lower
    case. Repeated leaf names get ``_0, _1, ...`` suffixes (``leg_0``, ``leg_1``).
    """
    obj_dir = os.fspath(obj_dir)
    result_path = os.path.join(obj_dir, "result.json")
    if not os.path.isfile(result_path):
        raise FileNotFoundError(f"{result_path}: no PartNet result.json")
    try:
        with open(result_path) as f:
            tree = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{result_path}: not valid JSON ({exc})") from exc
    roots = tree if isinstance(tree, list) else [tree]
    if not roots:
        raise ValueError(f"{result_path}: empty hierarchy")
    names, meshes = [], []
    for leaf in (lf for root in roots for lf in _partnet_leaves(root, result_path)):
        stems = leaf.get("objs") or []
        if not stems:
            continue
        pieces = []
        for stem in stems:
            pieces += [m for _, m in _read(os.path.join(obj_dir, "objs", f"{stem}.obj"))]
        names.append(str(leaf["name"]))
        meshes.append(trimesh.util.concatenate(pieces))
    if not meshes:
        raise ValueError(f"{result_path}: no leaf part lists any obj file")
    label = str(roots[0]["name"])
    meta_path = os.path.join(obj_dir, "meta.json")
    if os.path.isfile(meta_path):
        with open(meta_path) as f:
            label = str(json.load(f).get("model_cat", label))
    obj = PartedObject(label.lower(), _unique_names(names), tuple(meshes), obj_dir)
    return _orient(obj, "y", normalize)
