"""Checks of what :meth:`repair_jax.Repairer.repair` is given: a list of objects, each a cloud
``(points [M, 3], part_ids [M])`` or meshes; every problem a ``ValueError`` naming the object."""

from __future__ import annotations

import jax
import numpy as np


def _is_array(x) -> bool:
    return isinstance(x, np.ndarray | jax.Array)


def checked_objects(items) -> list:
    """The inputs of :meth:`Repairer.repair` as a list; ``ValueError`` for none or a bare
    ``(points, part_ids)`` pair (or one array) that is not in a list."""
    if _is_array(items) or (
        isinstance(items, tuple | list) and len(items) == 2 and all(map(_is_array, items))
    ):
        raise ValueError(
            "repair: objects must be a list of objects; got a bare (points, part_ids) cloud. "
            "Pass a list of clouds: repair([(points, part_ids)])"
        )
    items = list(items)
    if not items:
        raise ValueError("repair: no objects (an empty list); pass a list of objects to repair")
    return items


def describe(i: int, obj) -> str:
    """``object i`` with its name, if it has one."""
    name = getattr(obj, "name", None) or getattr(getattr(obj, "source", None), "name", None)
    return f"object {i} ({name!r})" if isinstance(name, str) and name else f"object {i}"


def check_cloud(points: np.ndarray, ids: np.ndarray, what: str) -> None:
    """``ValueError`` naming ``what`` for a cloud that is not ``[M, 3]`` + ``[M]``, empty or
    not finite."""
    if points.ndim != 2 or points.shape[-1] != 3 or ids.shape != points.shape[:1]:
        raise ValueError(
            f"repair: {what}: a cloud must be (points [M, 3], part_ids [M]); got "
            f"{points.shape} and {ids.shape}"
        )
    if len(points) == 0:
        raise ValueError(f"repair: {what}: the point cloud is empty (0 points)")
    bad = int(np.sum(~np.all(np.isfinite(points), axis=-1)))
    if bad:
        raise ValueError(
            f"repair: {what}: the point cloud contains NaN or inf ({bad} of {len(points)} points)"
        )


def check_meshes(meshes, what: str) -> None:
    """``ValueError`` naming ``what`` and the part for an empty or non-finite mesh."""
    if not meshes:
        raise ValueError(f"repair: {what} is empty (no meshes)")
    for k, m in enumerate(meshes):
        if len(m.faces) == 0:
            raise ValueError(f"repair: {what}: mesh {k} is empty (no faces)")
        if not np.all(np.isfinite(m.vertices)):
            raise ValueError(f"repair: {what}: mesh {k} has NaN or inf vertices")
