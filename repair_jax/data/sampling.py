"""Surface point sampling: the one sampler of the library (repair data, segmentation,
classification, descriptor tests).

:func:`sample_surface_points` draws points uniformly by area over all parts of an object, with
the ground-truth part id of every point and, on request, the outward normal of its face.
"""

from __future__ import annotations

import numpy as np
import trimesh

from repair_jax.objects import PartedObject, validate_mesh


def _faces(obj: PartedObject) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All parts' triangles ``[F, 3, 3] float64``, face normals ``[F, 3] float64`` and the part of
    every face ``[F] int32`` (faces in part order)."""
    triangles, normals, face_part = [], [], []
    for i, (name, mesh) in enumerate(zip(obj.part_names, obj.meshes, strict=True)):
        validate_mesh(mesh, where=f"{obj.name or 'object'}/{name}")
        triangles.append(np.asarray(mesh.triangles, np.float64))
        normals.append(np.asarray(mesh.face_normals, np.float64))
        face_part.append(np.full(len(mesh.faces), i, np.int32))
    return np.concatenate(triangles), np.concatenate(normals), np.concatenate(face_part)


def _area_uniform(tri: np.ndarray, num_points: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Face indices ``[n]`` and points ``[n, 3] float64``: a face by area (inverse CDF, the first
    ``rng.random(n)`` draw), then a uniform point in it (a folded unit square, the second draw)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cdf = np.cumsum(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1))
    rng = np.random.default_rng(seed)
    face = np.searchsorted(cdf, rng.random(num_points) * cdf[-1], side="right")
    face = np.minimum(face, len(cdf) - 1)
    uv = rng.random((num_points, 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    return face, tri[face, 0] + uv[:, :1] * e1[face] + uv[:, 1:] * e2[face]


def sample_surface_points(
    obj: PartedObject | trimesh.Trimesh,
    num_points: int,
    seed: int,
    *,
    with_normals: bool = False,
):
    """Points drawn uniformly by area over the whole object's surface (all parts together).

    A part with twice the area gets about twice the points. Deterministic in ``seed``. The two
    draws are those of ``trimesh.sample.sample_surface(mesh, n, seed=seed)`` (``random(n)`` for
    the faces, ``random((n, 2))`` for the folded square), and on a single mesh the float32 points
    equal trimesh's (``tests/data/test_sampling.py`` checks it).

    Args:
      obj: the object, or one ``trimesh.Trimesh`` (an object of one part); every part must be a
        valid mesh (non-empty, finite, positive area).
      num_points: how many points, at least 1.
      seed: integer seed of the generator (``np.random.default_rng(seed)``).
      with_normals: also return the unit outward normal of each point's face.
    Returns:
      points: ``[num_points, 3] float32`` on the surface.
      normals: ``[num_points, 3] float32``, only with ``with_normals``.
      part_ids: ``[num_points] int32`` index into ``obj.part_names`` of the part each point is on.
    """
    if isinstance(obj, trimesh.Trimesh):
        obj = PartedObject("mesh", ("mesh",), (obj,), "mesh")
    if int(num_points) != num_points or num_points < 1:
        raise ValueError(
            f"{obj.name or 'object'}: num_points must be a positive integer, got {num_points!r}"
        )
    tri, normals, face_part = _faces(obj)
    face, points = _area_uniform(tri, int(num_points), seed)
    points = points.astype(np.float32)
    if with_normals:
        return points, normals[face].astype(np.float32), face_part[face]
    return points, face_part[face]
