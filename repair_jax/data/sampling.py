"""Surface point sampling of parted objects, with a ground-truth part id per point."""

from __future__ import annotations

import numpy as np

from repair_jax.objects import PartedObject, validate_mesh


def sample_surface_points(
    obj: PartedObject, num_points: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Points drawn uniformly by area over the whole object's surface (all parts together).

    A part with twice the area gets about twice the points. Deterministic in ``seed``.

    Args:
      obj: the object; every part must be a valid mesh (non-empty, finite, positive area).
      num_points: how many points, at least 1.
      seed: integer seed of the generator (``np.random.default_rng(seed)``).
    Returns:
      points: ``[num_points, 3] float32`` on the surface.
      part_ids: ``[num_points] int32`` index into ``obj.part_names`` of the part each point is on.
    """
    if int(num_points) != num_points or num_points < 1:
        raise ValueError(
            f"{obj.name or 'object'}: num_points must be a positive integer, got {num_points!r}"
        )
    triangles, face_part = [], []
    for i, (name, mesh) in enumerate(zip(obj.part_names, obj.meshes, strict=True)):
        validate_mesh(mesh, where=f"{obj.name or 'object'}/{name}")
        triangles.append(np.asarray(mesh.triangles, np.float64))
        face_part.append(np.full(len(mesh.faces), i, np.int32))
    tri = np.concatenate(triangles)  # [F, 3, 3]
    face_part = np.concatenate(face_part)  # [F]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    cdf = np.cumsum(area)
    rng = np.random.default_rng(seed)
    # Face by area (inverse CDF), then a uniform point in the triangle (folded square).
    face = np.searchsorted(cdf, rng.random(int(num_points)) * cdf[-1], side="right")
    face = np.minimum(face, len(cdf) - 1)
    uv = rng.random((int(num_points), 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    points = tri[face, 0] + uv[:, :1] * e1[face] + uv[:, 1:] * e2[face]
    return points.astype(np.float32), face_part[face]
