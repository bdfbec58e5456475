"""Presets of the real-mesh evaluation, as code: each a :class:`RealMeshConfig` built by a
function whose docstring gives the command, its time on the 2-core CPU machine and the result to
expect. ``PRESETS`` maps a preset name to its function (``--preset NAME``); ``--methods`` and
``--seeds`` override fields.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class RealMeshConfig:
    """Everything one run depends on (saved in ``results.json``).

    Attributes:
      num_points: points sampled on each object for the segmentation protocol (seed ``seed``).
      methods: segmentation backends scored (``repair_jax.segment.segment`` methods other than
        ``gt``).
      seeds: repair examples per object and frame (example ``k`` uses seed ``seed + k``: its
        cloud, its damage and, in the moved frame, its yaw, scale and offset).
      seed: base seed.
      groups_parts: the loader's ``parts=`` for manifest entries with ``parts: "groups"``
        (``"components"``, ``"groups"`` or ``"group_components"``).
      scale_range: the moved frame's scale, log-uniform in this range.
      max_offset: the moved frame's offset length, uniform in ``[0, max_offset]`` along a uniform
        random direction (object units: the objects are normalised to largest extent 1).
      figures: write one before/after PNG per object.
      refine: the repairers' refinement passes (``repair_jax.Repairer(refine=...)``; None: each
        checkpoint's recorded ``inference.refine``).
      snap: the repairers' snapping (``repair_jax.Repairer(snap=...)``; None: each checkpoint's
        recorded ``inference.snap``).
      facing_prior: the repairers' facing prior (``repair_jax.Repairer(facing_prior=...)``; None:
        each checkpoint's recorded ``inference.facing_prior``).
      one_motion: the repairers' poses as they are or relative to the rest
        (``repair_jax.Repairer(one_motion=...)``; None: each checkpoint's recorded
        ``inference.one_motion``).
      checkpoints: ``((class, checkpoint), ...)``: repair these classes with these checkpoints
        (a shipped name or a checkpoint folder) instead of the shipped ones.
      segmented_parts: an object of one piece (unknown parts) is repaired on the parts this
        backend finds (``repair_jax.segment.segment_parts``; ``"crease"``) when it finds two or
        more; its rows are reported apart from those of objects with known parts. ``None``:
        one-piece objects are segmented only.
    """

    num_points: int = 2048
    methods: tuple[str, ...] = ("crease", "coacd", "auto")
    seeds: int = 5
    seed: int = 0
    groups_parts: str = "components"
    scale_range: tuple[float, float] = (0.3, 5.0)
    max_offset: float = 20.0
    figures: bool = True
    refine: int | None = None
    snap: bool | None = None
    facing_prior: str | None = None
    one_motion: str | None = None
    checkpoints: tuple[tuple[str, str], ...] = ()
    segmented_parts: str | None = "crease"


def smoke() -> RealMeshConfig:
    """A check that the command runs end to end; its numbers are noisy.

        python -m experiments.real_meshes --data ../shared/real_meshes --preset smoke --out /tmp/rm

    256 points, the crease backend only, 1 repair seed per object and frame. 60 s on 2 cores at
    load 4-5 for the 14 development meshes (most of it loading the three checkpoints and
    compiling). Expect ``results.json``, ``results.md`` and 14 PNGs, a row for every mesh (a
    failure row naming the error where one failed); on the development set 8 meshes with known
    parts (two or more pieces) and 6 of one piece, no failure.
    """
    return RealMeshConfig(num_points=256, methods=("crease",), seeds=1)


def default() -> RealMeshConfig:
    """The figures of ``docs/real_meshes/``: 2048 points, crease, CoACD and auto, 5 seeds.

        python -m experiments.real_meshes --data ../shared/real_meshes --out docs/real_meshes

    91 s alone on the 2-core AMD EPYC for the 14 development meshes (15 min is the limit;
    CoACD, the any-frame checkpoints' 16 yaw hypotheses and the first jit of each checkpoint
    dominate). Expect: no failure; mean ARI over the 8 meshes with known parts crease 0.996,
    auto 0.996, CoACD 0.949 (the backends see each object as one mesh); moved part placed with
    the shipped checkpoints, as loaded / moved (yaw, scale, offset) / identity: chairs 70% / 75% /
    15%, tables 93% / 93% / 20%, the mug 20% / 20% / 20%; untouched parts kept 99-100%; of the
    one-piece meshes repaired on their crease segments, the pedestal table 100% / 100% and the
    two cups 30% / 40% (70% of their untouched segments kept).
    """
    return RealMeshConfig()


#: The presets by name (``--preset``).
PRESETS = {"smoke": smoke, "default": default}
