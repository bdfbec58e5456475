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
    config_iterations: tuple[tuple[str, int], ...] = ()

    def iterations(self, loss: str, config: str) -> int:
        """Steps of the ``(loss, config)`` run: ``config_iterations`` if it names the
        configuration (both losses), else the loss's ``RunSettings.iterations``."""
        return dict(self.config_iterations).get(config, getattr(self, loss).iterations)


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


def seed() -> Preset:
    """The seed's own row (``faithful``) at CPU budgets chosen from its learning curves.

        python -m experiments.box_ablation --preset seed --out docs/box_ablation_seed

    The seed's architecture, learning rate and schedule (PointNet 1024-d, quaternion head,
    absolute translation, Adam at a constant 1e-3, one pose), 4 configurations x 2 losses = 8
    runs of 32 clouds (Chamfer) or 16 (EMD) of 128 points, for 500 / 500 / 4500 / 2000 steps
    (none / translation / rotation / translation+rotation). Every 250 steps the run is scored
    on a validation set of 128 manipulations (keys ``seed + 1``); the test set (256, keys
    ``seed``) scores the final params and the params of the best of the last 5 validation
    evaluations (``select_last``; never chosen on the test set).

    Budgets, from the 10k-step learning curves (``docs/box_ablation_seed/learning_curves.md``):
    rotation is the slow one: its validation ratio falls below the seed's 8.4% from about
    2500 (Chamfer) / 3000 (EMD) steps and then swings between about 5% and 13% from one
    evaluation to the next under the constant learning rate. The best of the last 5
    evaluations is at or under 6.2% at every budget from 3250 steps for both losses; 4500
    steps sit well inside that plateau, where the final evaluation of both losses is under
    8.4% too (at 4500: 5.9% / 4.7%, validation), and more steps buy little for their CPU time
    (best of 5: Chamfer 5.3% at 5500, EMD 3.8% at 10,000). Translation+rotation reaches its
    ratio target in a few hundred steps (validation ratio 4-7% from step 250; the rotation
    error is still about 45 deg at 2000 steps), translation and none in less than 300 (the
    ``default`` preset).

    Time: 30.2 min for all 8 runs on the project's 2-core Xeon @ 2.00GHz (load average 0.7 at
    the start; two niced jobs beside it; ``docs/box_ablation_seed/results.md``). Expect (seed
    0, test set; final step / best of the last 5 on validation), ratio for translation /
    rotation / translation+rotation: Chamfer 0.37% / 4.57% / 4.52%, val-selected 0.37% /
    5.58% (step 4250) / 4.19% (step 1500); EMD 0.69% / 5.62% / 4.40%, val-selected 0.69% /
    5.62% (step 4500) / 4.70% (step 1750); none CD recon 0.00000 for both losses (the seed's
    Table 6.7: 2.2% / 8.4% / 6.2%, 0.0024).
    """
    common = dict(
        model_points=128,
        emd_eval_examples=32,
        curve_every=250,
        curve_examples=128,
        checkpoint_every=1000,
        select_last=5,
    )
    return Preset(
        chamfer=RunSettings(iterations=5000, batch_size=32, **common),
        emd=RunSettings(iterations=5000, batch_size=16, sinkhorn_iters=30, **common),
        variants=("faithful",),
        config_iterations=(
            ("none", 500),
            ("translation", 500),
            ("rotation", 4500),
            ("translation_rotation", 2000),
        ),
    )


SMOKE = smoke()
DEFAULT = default()
PAPER = paper()
SEED = seed()
PRESETS = {"smoke": SMOKE, "default": DEFAULT, "paper": PAPER, "seed": SEED}
