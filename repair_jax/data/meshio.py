"""Loading meshes from files as parted objects: user files, ShapeNetCore folders, PartNet objects.

* ``load_mesh_parts``: OBJ (read by ``repair_jax.data.obj``, which keeps ``g``/``o`` group
  occurrences), PLY, STL, OFF, GLB, GLTF (read by trimesh; a scene gives one group per geometry
  instance, scene-graph transforms applied). Parts come from the groups, from the connected pieces
  of the welded mesh, or both (``parts=``), and the triangles are cleaned on the way
  (``repair_jax.data.cleaning``; ``return_report=True`` says what was repaired).
* ``load_shapenet_folder``: ShapeNetCore v1 (``<root>/<synset>/<id>/model.obj``) or v2
  (``<root>/<synset>/<id>/models/model_normalized.obj``); each model is one part (ShapeNet's OBJ
  groups are material groups, not semantic parts: use PartNet for ground-truth parts).
* ``load_partnet_object``: a PartNet object folder (``result.json`` + ``objs/*.obj``); each leaf
  of the part hierarchy is one part.

All three read and clean through the same path. ShapeNet and PartNet are y-up; their loaders turn
them z-up (``(x, y, z) -> (x, -z, y)``) and, by default, normalise them like the generated objects
(bounding box centred on x/y, min z = 0, largest extent 1; see ``repair_jax.objects.normalize``).
``load_mesh_parts`` leaves a user's geometry where it is unless asked (``up_axis=``,
``normalize=True``).
"""

from __future__ import annotations

import json
import os
from collections import Counter

import numpy as np
import trimesh

from repair_jax.data import cleaning
from repair_jax.data.cleaning import LoadReport, MeshSoup
from repair_jax.data.obj import read_obj
from repair_jax.objects import (
    UP_AXES,
    PartedObject,
    normalize,
    rotated,
    up_axis_matrix,
    validate_mesh,
)

SHAPENET_SYNSETS = {"chair": "03001627", "table": "04379243", "mug": "03797390"}
PART_MODES = ("groups", "components", "group_components")


def _trimesh_items(path: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, vertices [V, 3], faces [F, 3]) per triangle geometry trimesh reads from the file,
    scene-graph transforms applied."""
    try:
        loaded = trimesh.load(path, force=None, process=False)
    except Exception as exc:  # trimesh raises many types for unreadable input
        raise ValueError(f"{path}: not a readable mesh file ({type(exc).__name__}: {exc})") from exc
    if isinstance(loaded, trimesh.Trimesh):
        return [(os.path.splitext(os.path.basename(path))[0], loaded.vertices, loaded.faces)]
    items = []
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            transform, geom_name = loaded.graph[node]
            geom = loaded.geometry[geom_name]
            if isinstance(geom, trimesh.Trimesh):
                vertices = trimesh.transform_points(geom.vertices, transform)
                items.append((str(node), vertices, geom.faces))
    if not items:
        raise ValueError(
            f"{path}: not a mesh: the file has no triangle geometry (trimesh loaded "
            f"{type(loaded).__name__})"
        )
    return items


def _soup_from_trimesh(path: str) -> MeshSoup:
    """A non-OBJ file's triangles, one group per geometry (instance)."""
    items = _trimesh_items(path)
    offsets = np.cumsum([0] + [len(v) for _, v, _ in items])
    faces = [np.asarray(f, dtype=np.int64).reshape(-1, 3) for _, _, f in items]
    return MeshSoup(
        vertices=np.concatenate([np.asarray(v, dtype=np.float64) for _, v, _ in items]),
        faces=np.concatenate([f + o for f, o in zip(faces, offsets, strict=False)]),
        face_group=np.concatenate(
            [np.full(len(f), i, dtype=np.int64) for i, f in enumerate(faces)]
        ),
        group_names=tuple(name for name, _, _ in items),
        group_aliases=tuple((name,) for name, _, _ in items),
    )


def _read_soup(path) -> tuple[str, MeshSoup]:
    """(path, the file's triangles): OBJ through ``read_obj``, other formats through trimesh."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such file")
    soup = read_obj(path) if path.lower().endswith(".obj") else _soup_from_trimesh(path)
    if len(soup.faces) == 0:
        raise ValueError(
            f"{path}: not a mesh: the file has no faces ({len(soup.vertices)} vertices)"
        )
    bad = ~np.all(np.isfinite(soup.vertices[soup.faces]), axis=(1, 2))
    if bad.any():
        group = soup.group_names[int(soup.face_group[np.argmax(bad)])]
        used = soup.vertices[np.unique(soup.faces[bad])]
        count = int(np.sum(~np.all(np.isfinite(used), axis=1)))
        raise ValueError(f"{path} (part {group!r}): {count} vertices are not finite (NaN or inf)")
    return path, soup


def _unique_names(names) -> tuple[str, ...]:
    """Names repeated in ``names`` get ``_0, _1, ...`` suffixes in order; unique ones stay. A
    suffixed name that is already taken gets a further ``_`` (``leg_0`` and ``leg, leg``)."""
    counts = Counter(names)
    seen = Counter()
    out = []
    for n in names:
        if counts[n] > 1:
            seen[n] += 1
            n = f"{n}_{seen[n] - 1}"
        while n in out:
            n += "_"
        out.append(n)
    return tuple(out)


def _pieces(index: np.ndarray, welded: np.ndarray) -> list[np.ndarray]:
    """The connected pieces of the faces ``index`` of ``welded [F, 3]``, as face indices."""
    return [index[p] for p in cleaning.face_components(welded[index])]


def _partition(soup: MeshSoup, welded: np.ndarray, keep: np.ndarray, mode: str):
    """``([(name, face indices)], empty group names, [(group, pieces)])`` of the kept faces."""
    kept = np.flatnonzero(keep)
    if mode == "whole":
        return [("object", kept)], [], []
    if mode == "components":
        return [(f"piece_{k}", p) for k, p in enumerate(_pieces(kept, welded))], [], []
    parts, empty, split = [], [], []
    groups = soup.face_group[kept]
    for g, name in enumerate(soup.group_names):
        index = kept[groups == g]
        if len(index) == 0:
            if soup.group_aliases[g]:  # an implicit, unnamed group is no news
                empty.append(name)
            continue
        pieces = [index] if mode == "groups" else _pieces(index, welded)
        if len(pieces) > 1:
            split.append((name, len(pieces)))
            parts += [(f"{name}_{k}", p) for k, p in enumerate(pieces)]
        else:
            parts.append((name, index))
    return parts, empty, split


def _part_mesh(vertices: np.ndarray, faces: np.ndarray, clean: bool):
    """A part's trimesh (its own vertices only) and ``(duplicates, internal, flipped, rewound)``."""
    stats = (0, 0, 0, False)
    if clean:
        faces, duplicates, internal = cleaning.drop_repeated_faces(faces)
        faces, flipped, rewound = cleaning.orient_closed_pieces(vertices, faces)
        stats = (duplicates, internal, flipped, rewound)
    used, local = np.unique(faces, return_inverse=True)
    mesh = trimesh.Trimesh(vertices[used], local.reshape(-1, 3), process=False)
    return mesh, stats


def _load(path, mode: str, clean: bool):
    """``(part names, part meshes, LoadReport)`` of a file (see ``load_mesh_parts``)."""
    path, soup = _read_soup(path)
    welded_vertices, welded = cleaning.weld_vertices(soup.vertices, soup.faces)
    vertices, faces = (welded_vertices, welded) if clean else (soup.vertices, soup.faces)
    drop, slivers = cleaning.degenerate_to_drop(vertices, faces) if clean else (None, 0)
    keep = ~drop if clean else np.ones(len(faces), bool)
    parts, empty, split = _partition(soup, welded, keep, mode)
    names, meshes, stats = [], [], []
    for name, index in parts:
        mesh, part_stats = _part_mesh(vertices, faces[index], clean)
        if not clean:
            validate_mesh(mesh, where=f"{path} (part {name!r})")
        elif len(mesh.faces) == 0:
            empty.append(name)
            continue
        names.append(name)
        meshes.append(mesh)
        stats.append(part_stats + cleaning.edge_defects(np.asarray(mesh.faces)))
    if not meshes:
        raise ValueError(
            f"{path}: not a mesh: zero surface area ({int(np.sum(~keep))} of {len(faces)} faces "
            "are degenerate)"
        )
    names = _unique_names(names)
    report = LoadReport(
        path=path,
        parts=mode,
        part_names=names,
        vertices_merged=len(soup.vertices) - len(welded_vertices) if clean else 0,
        degenerate_faces=int(np.sum(~keep)),
        duplicate_faces=sum(s[0] for s in stats),
        internal_faces=sum(s[1] for s in stats),
        flipped=tuple((n, s[2]) for n, s in zip(names, stats, strict=True) if s[2]),
        rewound=tuple(n for n, s in zip(names, stats, strict=True) if s[3]),
        empty_groups=tuple(empty),
        multi_name_groups=tuple(
            f"{a[0]} (also {', '.join(a[1:])})" for a in soup.group_aliases if len(a) > 1
        ),
        split_groups=tuple(split),
        open_parts=tuple((n, s[4]) for n, s in zip(names, stats, strict=True) if s[4]),
        nonmanifold_parts=tuple((n, s[5]) for n, s in zip(names, stats, strict=True) if s[5]),
        notes=soup.notes
        + (
            (f"{slivers} zero-area faces kept: dropping them would open the surface",)
            if slivers
            else ()
        ),
    )
    return names, tuple(meshes), report


def _to_z_up(obj: PartedObject, up_axis: str, do_normalize: bool) -> PartedObject:
    if up_axis != "z":  # the one up-axis convention (Repairer.repair(up_axis=) uses it too)
        obj = rotated(obj, up_axis_matrix(up_axis))
    return normalize(obj) if do_normalize else obj


def _check_choice(path, what: str, value: str, choices) -> None:
    if value not in choices:
        raise ValueError(f"{os.fspath(path)}: {what} must be one of {choices}, got {value!r}")


def load_mesh_parts(
    path,
    *,
    label: str = "",
    up_axis: str = "z",
    normalize: bool = False,
    parts: str = "groups",
    clean: bool = True,
    return_report: bool = False,
) -> PartedObject | tuple[PartedObject, LoadReport]:
    """A mesh file as a PartedObject, cleaned, with its parts taken from groups or geometry.

    Args:
      path: an OBJ (read by ``repair_jax.data.obj``), PLY, STL, OFF, GLB or GLTF file.
      label: the object's class, stored as is.
      up_axis: the file's up axis, ``"x" | "y" | "z"``; turned to z-up (``y``: ``(x, y, z) ->
        (x, -z, y)``; ``x``: ``(x, y, z) -> (-z, y, x)``).
      normalize: centre on x/y, put on z = 0, scale the largest extent to 1 (no rotation).
      parts: ``"groups"``: one part per OBJ ``g``/``o`` occurrence or scene geometry (a file
        without groups is one part named after it); ``"components"``: one part per connected
        piece of the whole welded mesh (``piece_0, ...``, in file order), groups ignored;
        ``"group_components"``: each group split into its pieces (``<group>_0, ...``).
      clean: weld vertices by position, drop degenerate, repeated and internal faces, orient
        closed pieces outwards, drop parts left empty (``repair_jax.data.cleaning``). ``False``
        keeps the triangles as read (groups without faces are still dropped).
      return_report: also return the ``LoadReport`` (``print(report)`` for a summary).
    Returns:
      the object (named by ``path``), or ``(object, report)``.
    Raises:
      FileNotFoundError: no such file.
      ValueError: unreadable file, no faces, non-finite vertices, only degenerate faces (or, with
        ``clean=False``, a part of zero area); the message names the file and the part.
    """
    _check_choice(path, "up_axis", up_axis, UP_AXES)
    _check_choice(path, "parts", parts, PART_MODES)
    names, meshes, report = _load(path, parts, clean)
    obj = _to_z_up(PartedObject(label, names, meshes, os.fspath(path)), up_axis, normalize)
    return (obj, report) if return_report else obj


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
            _, meshes, _ = _load(path, "whole", clean=True)
        except ValueError:
            if skip_errors:
                continue
            raise
        obj = PartedObject(label, ("object",), meshes, path)
        out.append(_to_z_up(obj, "y", normalize))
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
            pieces += _load(os.path.join(obj_dir, "objs", f"{stem}.obj"), "whole", clean=True)[1]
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
    return _to_z_up(obj, "y", normalize)
