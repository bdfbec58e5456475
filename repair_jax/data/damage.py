"""The damage protocol of the repair task: one part of an assembled object is moved or turned.

A damage is a rigid transform of one part about that part's own centre::

    p' = R (p - c) + c + t        for every point p of the chosen part, c its centre

so that ``R = I, t = 0`` is "no damage" whatever the part's position. Because the damage is
applied by us, every damaged point keeps its undamaged position as the training target, which
stays correct when an automatic segment straddles two true parts.

Everything here runs on the host in numpy, seeded by ``numpy.random.Generator``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np


@dataclasses.dataclass(frozen=True)
class DamageConfig:
    """How strongly one part is displaced.

    Attributes:
      max_angle_deg: rotation angle drawn uniformly in ``[min_angle_deg, max_angle_deg]`` about
        a uniformly random axis; ``None`` draws a rotation uniform on SO(3).
      min_angle_deg: smallest rotation angle (degrees).
      max_translation: translation length drawn uniformly in ``[min_translation, max_translation]``
        along a uniformly random direction (object units; objects are about 1 tall).
      min_translation: smallest translation length.
      mode: ``"both"`` (rotate and translate), ``"rotate"`` or ``"translate"``; ``"mixed"``
        picks one of the three per object.
    """

    max_angle_deg: float | None = 45.0
    min_angle_deg: float = 15.0
    max_translation: float = 0.3
    min_translation: float = 0.1
    mode: str = "mixed"

    def __post_init__(self):
        if self.mode not in ("both", "rotate", "translate", "mixed"):
            raise ValueError(
                f"DamageConfig.mode must be both|rotate|translate|mixed, got {self.mode!r}"
            )
        if self.max_angle_deg is not None and not 0 <= self.min_angle_deg <= self.max_angle_deg:
            raise ValueError("DamageConfig needs 0 <= min_angle_deg <= max_angle_deg")
        if not 0 <= self.min_translation <= self.max_translation:
            raise ValueError("DamageConfig needs 0 <= min_translation <= max_translation")


class Damage(NamedTuple):
    """One applied damage.

    Fields:
      part: index of the damaged ground-truth part.
      center: ``[3] float32`` centre the rotation is about (the part's point centroid).
      quaternion: ``[4] float32`` ``(w, x, y, z)`` rotation applied to the part.
      translation: ``[3] float32`` translation applied after the rotation.
    """

    part: int
    center: np.ndarray
    quaternion: np.ndarray
    translation: np.ndarray

    def transform(self, points: np.ndarray) -> np.ndarray:
        """Apply the damage to points of the damaged part. ``[N, 3]`` -> ``[N, 3]``."""
        r = quat_to_matrix_np(self.quaternion)
        return (points - self.center) @ r.T + self.center + self.translation

    def matrix(self) -> np.ndarray:
        """The damage as a ``[4, 4]`` homogeneous transform (for meshes)."""
        r = quat_to_matrix_np(self.quaternion)
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = self.center + self.translation - r @ self.center
        return m


def quat_to_matrix_np(q: np.ndarray) -> np.ndarray:
    """Host-side twin of :func:`repair_jax.geometry.quat_to_matrix` for one ``[4]`` quaternion."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _random_unit(rng: np.random.Generator, size: int) -> np.ndarray:
    v = rng.standard_normal(size)
    return v / np.linalg.norm(v)


def sample_damage(
    rng: np.random.Generator, center: np.ndarray, part: int, config: DamageConfig
) -> Damage:
    """Draw one damage of ``part`` (centred at ``center [3]``) from ``config``."""
    mode = config.mode
    if mode == "mixed":
        mode = ("both", "rotate", "translate")[int(rng.integers(3))]
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    trans = np.zeros(3)
    if mode in ("both", "rotate"):
        if config.max_angle_deg is None:
            quat = _random_unit(rng, 4)
        else:
            angle = np.deg2rad(rng.uniform(config.min_angle_deg, config.max_angle_deg))
            quat = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * _random_unit(rng, 3)])
        quat = quat if quat[0] >= 0 else -quat
    if mode in ("both", "translate"):
        length = rng.uniform(config.min_translation, config.max_translation)
        trans = length * _random_unit(rng, 3)
    return Damage(
        part=int(part),
        center=np.asarray(center, np.float32),
        quaternion=quat.astype(np.float32),
        translation=trans.astype(np.float32),
    )


def damage_points(
    points: np.ndarray,
    part_ids: np.ndarray,
    rng: np.random.Generator,
    config: DamageConfig = DamageConfig(),
    *,
    part: int | None = None,
) -> tuple[np.ndarray, Damage]:
    """Move or turn one ground-truth part of a sampled object.

    Args:
      points: ``[N, 3] float32`` undamaged surface points.
      part_ids: ``[N] int`` ground-truth part of every point.
      rng: the generator that draws the part (unless given) and the transform.
      config: damage strengths.
      part: the part to damage; drawn uniformly among the parts present when ``None``.

    Returns:
      ``(damaged_points [N, 3] float32, damage)``; point ``i`` of the damaged cloud came from
      point ``i`` of the undamaged one, which is the training target.
    """
    points = np.asarray(points, np.float32)
    part_ids = np.asarray(part_ids)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"damage_points: points must be [N, 3], got {points.shape}")
    if part_ids.shape != points.shape[:1]:
        raise ValueError(
            f"damage_points: part_ids {part_ids.shape} does not match points {points.shape}"
        )
    if not np.all(np.isfinite(points)):
        raise ValueError("damage_points: points contain NaN or inf")
    present = np.unique(part_ids)
    if present.size < 2:
        raise ValueError(
            f"damage_points: the object has {present.size} part(s); repair needs at least 2"
        )
    if part is None:
        part = int(present[rng.integers(present.size)])
    elif part not in present:
        raise ValueError(f"damage_points: part {part} has no points (parts: {present.tolist()})")
    sel = part_ids == part
    damage = sample_damage(rng, points[sel].mean(0), part, config)
    out = points.copy()
    out[sel] = damage.transform(points[sel]).astype(np.float32)
    return out, damage
