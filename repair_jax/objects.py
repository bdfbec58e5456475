"""The core type: an object as named part meshes, its validation and its normalisation.

Conventions: z is up. ``normalize`` centres the bounding box on x/y, puts the lowest point on
the floor ``z = 0`` and scales the largest bounding-box extent to 1 (no rotation: facing is kept).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

# Smallest face height (in the generator's units, before normalisation) counted as degenerate.
DEGENERATE_HEIGHT = 1e-8


@dataclasses.dataclass(frozen=True)
class PartedObject:
    """An object as named parts. meshes[i] is the trimesh.Trimesh of part part_names[i].

    Attributes:
      label: class, ``"chair" | "table" | "mug"`` or a user's label.
      part_names: ``[P]`` names, e.g. ``("seat", "leg_0", "leg_1", "back")``.
      meshes: ``[P]`` meshes, one per part.
      name: an identifier, e.g. ``"chair-00017"`` or a file path.
    """

    label: str
    part_names: tuple[str, ...]
    meshes: tuple[trimesh.Trimesh, ...]
    name: str = ""

    def __post_init__(self):
        if len(self.part_names) != len(self.meshes):
            raise ValueError(
                f"{self.name or 'object'}: {len(self.part_names)} part names for "
                f"{len(self.meshes)} meshes"
            )
        if not self.meshes:
            raise ValueError(f"{self.name or 'object'}: an object needs at least one part")

    def combined(self) -> trimesh.Trimesh:
        """All parts concatenated into one mesh (a soup: parts overlap, nothing is merged)."""
        return trimesh.util.concatenate([m.copy() for m in self.meshes])

    @property
    def num_parts(self) -> int:
        return len(self.meshes)


def validate_mesh(mesh, *, where: str) -> trimesh.Trimesh:
    """Return ``mesh`` if it is a usable triangle mesh, else raise ValueError naming ``where``.

    Checks: it is a ``trimesh.Trimesh``; it has vertices and faces; every vertex is finite; its
    surface area is positive.
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{where}: not a triangle mesh (got {type(mesh).__name__})")
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise ValueError(
            f"{where}: empty mesh ({len(mesh.vertices)} vertices, {len(mesh.faces)} faces)"
        )
    if not np.all(np.isfinite(mesh.vertices)):
        bad = int(np.sum(~np.all(np.isfinite(mesh.vertices), axis=1)))
        raise ValueError(f"{where}: {bad} vertices are not finite (NaN or inf)")
    area = float(mesh.area)
    if not area > 1e-12:
        raise ValueError(f"{where}: mesh has zero surface area ({area:g})")
    return mesh


def mesh_problems(mesh: trimesh.Trimesh) -> list[str]:
    """What keeps ``mesh`` from being a clean solid part: not watertight, not a consistently
    oriented volume, or faces of (near) zero height. Empty list when clean."""
    problems = []
    if not mesh.is_watertight:
        problems.append("not watertight")
    elif not mesh.is_winding_consistent or mesh.volume <= 0:
        problems.append("not a positively oriented volume")
    degenerate = int(np.sum(~mesh.nondegenerate_faces(height=DEGENERATE_HEIGHT * mesh.scale)))
    if degenerate:
        problems.append(f"{degenerate} degenerate faces")
    return problems


def solid_bodies(mesh: trimesh.Trimesh) -> int:
    """Connected components of ``mesh`` that enclose volume (more than 1e-9 of its bounding box):
    boolean unions can leave zero-volume sliver shells (about 1 mug in 1,000), not counted."""
    if mesh.body_count == 1:
        return 1
    tiny = 1e-9 * float(np.prod(mesh.extents))

    pieces = mesh.split(only_watertight=False)
    return sum(1 for b in pieces if abs(signed_volume(b.triangles)) > tiny)


def signed_volume(triangles: np.ndarray) -> float:
    """Signed volume enclosed by ``triangles: [F, 3, 3]`` (the tetrahedra sum of the divergence
    theorem): positive for a closed, outward-wound surface. trimesh's mass properties warn on
    zero volume; this does not."""
    t = np.asarray(triangles, np.float64)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6)


def _normalisation(meshes) -> np.ndarray:
    """4x4 transform: bbox centred on x/y, min z = 0, largest extent 1."""
    lo = np.min([m.bounds[0] for m in meshes], axis=0)
    hi = np.max([m.bounds[1] for m in meshes], axis=0)
    scale = 1.0 / float(np.max(hi - lo))
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    t = np.eye(4)
    t[:3, :3] *= scale
    t[:3, 3] = shift * scale
    return t


def normalize(obj: PartedObject) -> PartedObject:
    """The object moved and scaled to the generator convention: bounding box centred on x/y,
    min z = 0, largest extent 1 (z-up is assumed; see ``repair_jax.data.meshio`` for y-up files)."""
    transform = _normalisation(obj.meshes)
    meshes = tuple(m.copy().apply_transform(transform) for m in obj.meshes)
    return PartedObject(obj.label, obj.part_names, meshes, obj.name)


#: The up axes a mesh or cloud may come with (``up_axis=`` wherever one comes in).
UP_AXES: tuple[str, ...] = ("x", "y", "z")


def up_axis_matrix(up_axis: str) -> np.ndarray:
    """``[3, 3] float64`` rotation taking a frame whose up axis is ``up_axis`` to z-up:
    ``p_z_up = R @ p``. ``"z"``: identity; ``"y"``: ``(x, y, z) -> (x, -z, y)`` (a quarter turn
    about x, the y-up convention of ShapeNet, Blender's and Maya's OBJ exports); ``"x"``:
    ``(x, y, z) -> (-z, y, x)`` (a quarter turn about y). Proper rotations (det +1), so a part's
    handedness and winding are kept."""
    if up_axis not in UP_AXES:
        raise ValueError(f"up_axis must be one of {', '.join(map(repr, UP_AXES))}, got {up_axis!r}")
    rows = {
        "z": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "y": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
        "x": [[0, 0, -1], [0, 1, 0], [1, 0, 0]],
    }[up_axis]
    return np.asarray(rows, np.float64)


def rotated_mesh(mesh: trimesh.Trimesh, rotation: np.ndarray) -> trimesh.Trimesh:
    """A copy of ``mesh`` turned by ``rotation: [3, 3]`` about the origin."""
    transform = np.eye(4)
    transform[:3, :3] = rotation
    return mesh.copy().apply_transform(transform)


def rotated(obj: PartedObject, rotation: np.ndarray) -> PartedObject:
    """``obj`` with every part turned by ``rotation: [3, 3]`` about the origin."""
    meshes = tuple(rotated_mesh(m, rotation) for m in obj.meshes)
    return PartedObject(obj.label, obj.part_names, meshes, obj.name)
