"""Budgets of the box ablation, as code: ``smoke``, ``default`` and ``paper``.

Each preset is built by a function whose docstring gives the command, the time it takes on
which machine and the result to expect; :data:`PRESETS` maps the ``--preset`` names to them.
"""

from __future__ import annotations

import dataclasses

from experiments.box_ablation.run import RunSettings


@dataclasses.dataclass(frozen=True)
class Preset:
    """An ablation budget: per-loss run settings and which rows to run.

    Attributes:
      chamfer: settings of the Chamfer-loss runs.
      emd: settings of the Sinkhorn-EMD-loss runs (Sinkhorn costs ~B N^2 iters per step, so the
        CPU presets use fewer points per cloud for it).
      variants: rows per configuration (``"faithful"``, ``"improved"``).
      losses: losses run by default.
      protocol_examples: examples per case of the CD-input convention check.
    """

    chamfer: RunSettings
    emd: RunSettings
    variants: tuple[str, ...] = ("faithful", "improved")
    losses: tuple[str, ...] = ("chamfer", "emd")
    protocol_examples: int = 64


def smoke() -> Preset:
    """Tiny budgets for the tests: the pipeline runs, the metrics mean nothing.

        python -m experiments.box_ablation --preset smoke --out /tmp/box --no-progress

    4 runs (Chamfer loss, ``improved`` row, 4 configurations, 6 steps of 4 clouds of 64 points).
    Time: 65 s end to end on the project's 2-core Xeon @ 2.00GHz at load 0.9-1.4 (16 s for the
    first run, which compiles; about 3.5 s for each other one). Expect, on seed 0: mean CD input
    0 / 0.1925 / 0.0628 / 0.2552 (none / translation / rotation / both; a property of the
    protocol and the draws), ratio CD recon / CD input 0.60% (translation), 34.7% (rotation) and
    8.43% (both), median rotation error about 47 deg (6 steps learn no rotation).
    """
    return Preset(
        chamfer=RunSettings(
            iterations=6,
            batch_size=4,
            model_points=64,
            feature_dim=64,
            eval_examples=8,
            emd_eval_examples=2,
            curve_every=3,
            curve_examples=4,
            checkpoint_every=3,
        ),
        emd=RunSettings(
            iterations=4,
            batch_size=4,
            model_points=32,
            feature_dim=64,
            sinkhorn_iters=10,
            eval_examples=8,
            emd_eval_examples=2,
            curve_every=2,
            curve_examples=4,
            checkpoint_every=2,
        ),
        variants=("improved",),
        losses=("chamfer",),
        protocol_examples=2,
    )


def default() -> Preset:
    """The whole ablation on a CPU: 4 configurations x 2 losses x 2 rows = 16 runs.

        python -m experiments.box_ablation --out docs/box_ablation

    300 steps of 32 clouds (Chamfer) or 16 (EMD) of 128 points; scored on 256 held-out
    manipulations of the 1024-point cloud. Time: 20.5 min (1230 s) on the project's 2-core Xeon
    while other jobs kept its load average at 8.7-10.4 (an idle run is not measured; a
    600-step, 256-point version needed ~6 min per run at that load, over 1.5 hours in all).
    Expect (docs/box_ablation/results.md, seed 0), ratio CD recon / CD input for translation /
    rotation / translation+rotation: Chamfer improved 0.24% / 2.48% / 0.89%, faithful 0.39% /
    17.68% / 4.83%; EMD improved 0.20% / 2.81% / 1.75%, faithful 0.54% / 15.05% / 6.65% (the
    seed's Table 6.7: 2.2% / 8.4% / 6.2%). Mean CD input 0.2035 / 0.0545 / 0.2738.
    """
    return Preset(
        chamfer=RunSettings(iterations=300, batch_size=32, model_points=128, emd_eval_examples=32),
        emd=RunSettings(
            iterations=300, batch_size=16, model_points=128, sinkhorn_iters=30, emd_eval_examples=32
        ),
        variants=("improved", "faithful"),
    )


def paper() -> Preset:
    """The seed's budget: 50,000 iterations per run, 1024 points per cloud (for a GPU).

        python -m experiments.box_ablation --preset paper --out results/box_paper

    Not run in this project: hours per run even on a GPU. The result to compare with is the
    seed's Table 6.7 (CD recon 0.0024 / 0.0018 / 0.0031 / 0.0101 for none / translation /
    rotation / both, ratios 2.2% / 8.4% / 6.2%); the ``default`` rows above are the measured
    reference.
    """
    return Preset(
        chamfer=RunSettings(
            iterations=50_000,
            batch_size=32,
            model_points=1024,
            curve_every=500,
            checkpoint_every=2000,
        ),
        emd=RunSettings(
            iterations=50_000,
            batch_size=32,
            model_points=1024,
            sinkhorn_iters=100,
            curve_every=500,
            checkpoint_every=2000,
        ),
    )


SMOKE = smoke()
DEFAULT = default()
PAPER = paper()
PRESETS = {"smoke": SMOKE, "default": DEFAULT, "paper": PAPER}
