"""Presets of the segmentation experiment, as code: how many objects are scored per class.

Each preset is a function whose docstring gives the command, the time it takes on a 2-core CPU
and the numbers to expect (mean ARI against the ground-truth parts, three decimals as in
``results.md``). The numbers come from runs of the command on an x86-64 CPU; CoACD and the
boolean engine can move them slightly on another machine or library build.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Preset:
    """Objects scored per class.

    Attributes:
      count: objects per class (``shapes.generate_many(label, count, seed)``).
      num_points: points sampled on each object.
      seed: base seed of the held-out objects the before/after table is measured on.
      tuning_seed: base seed of the objects the crease thresholds were tuned on.
    """

    count: int
    num_points: int = 2048
    seed: int = 1000
    tuning_seed: int = 0


def smoke() -> Preset:
    """2 objects per class, a smoke check (the numbers are noisy).

        python -m experiments.segmentation --preset smoke --out /tmp/seg

    About 16 s on 2 cores (load 1.4; Intel Xeon, AVX-512). Expect mean ARI, held-out objects
    (seed 1000): ``coacd-tuned`` chair 0.808, table 0.861, mug 0.928; ``recommended`` chair
    0.946, table 0.997, mug 0.987. On the tuning objects (seed 0), ``recommended``: chair 0.992,
    table 0.998, mug 0.994.
    """
    return Preset(count=2)


def default() -> Preset:
    """20 objects per class: the table of ``docs/segmentation/results.md``.

        python -m experiments.segmentation --preset default --out docs/segmentation

    About 3.5 min on a 2-core CPU (CoACD dominates; 207 s at load 2-3, manifold3d 4.0,
    segmentation version 3). Expect mean ARI, held-out objects (seed 1000): ``coacd-tuned``
    chair 0.796, table 0.856, mug 0.625; ``recommended`` chair 0.990, table 0.978, mug 0.984. On
    the tuning objects (seed 0), ``recommended``: chair 0.987, table 0.992, mug 0.985.
    """
    return Preset(count=20)


#: The presets by name (``--preset``).
PRESETS = {"smoke": smoke, "default": default}
SMOKE = smoke()
DEFAULT = default()
