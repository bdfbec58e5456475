"""Presets of the repair experiment, as code: each a :class:`RepairConfig` built by a function
whose docstring gives the command, its time on the 2-core CPU machine and the result to expect.

``PRESETS`` maps a preset name to its config (``--preset NAME``); ``--split`` and the other
flags override fields.
"""

from __future__ import annotations

import dataclasses

from experiments.repair.run import RepairConfig


def smoke() -> RepairConfig:
    """Seconds to a minute: the tests' preset; its numbers are meaningless.

        python -m experiments.repair --split mugs --preset smoke --out /tmp/repair

    About 80 s on 2 cores from an empty cache (``--split mugs``; chairs and tables about 110 s,
    most of it building the CoACD and crease test sets); 8 training objects, 6 steps, budgets
    16 parts x 32 points. Expect the files, not a result: ``results.json``, ``results.md``,
    ``curves.png``, ``repairs.png``, ``checkpoint_graph/``.
    """
    return RepairConfig(
        train_objects=8,
        steps=6,
        batch_size=2,
        num_points=512,
        points_per_part=32,
        feature_dim=32,
        backbone=(32,),
        node_dim=32,
        hidden=(32,),
        test_objects=4,
        coacd_test_objects=2,
        crease_test_objects=2,
        ood_test_objects=2,
        checkpoint_every=3,
        warmup_steps=2,
    )


def default() -> RepairConfig:
    """One split on the 2-core CPU machine in under an hour (the shipped checkpoints).

        python -m experiments.repair --split chairs

    40.8 min at load about 3 (4000 steps x batch 16, 512 training objects, 16 parts x 256
    points). Expect on held-out ``gt`` chairs (``docs/repair/chairs/results.md``): part graph
    moved-part success 95.3%, untouched parts kept 99.7%, CD 0.0027 -> 0.0003; with
    ``moved_parts="one"`` (row ``graph_one``) 95.3%, 100%, 0.0002. ``--split all`` (46.4 min):
    96.1% / 99.8%, CD 0.0070 -> 0.0008 (``docs/repair/all/results.md``).
    """
    return RepairConfig()


def paper() -> RepairConfig:
    """For a GPU: more objects, steps and points (not measured on the CPU machine).

        python -m experiments.repair --split all --preset paper

    4096 training objects, 50 000 steps x batch 32, 16 parts x 512 points, a wider model;
    expect at least the default preset's figures (no run of it is recorded yet).
    """
    return RepairConfig(
        train_objects=4096,
        steps=50_000,
        batch_size=32,
        points_per_part=512,
        feature_dim=1024,
        backbone=(64, 64, 64, 128),
        node_dim=512,
        test_objects=512,
        coacd_test_objects=256,
        crease_test_objects=256,
        ood_test_objects=256,
        checkpoint_every=2000,
        warmup_steps=1000,
    )


def anyframe() -> RepairConfig:
    """A model that repairs in any frame (``repair_jax.repair.frame``), in one command:

        python -m experiments.repair --split chairs --preset anyframe

    trains the part graph 4000 steps as the default preset does (``train_graph_base/``, the
    generator's frame; ``--base-steps N`` to change, the shipped ``tables`` used
    2000), then fine-tunes it 1500 steps. ``--init-checkpoint CHECKPOINT`` fine-tunes a model
    you already have instead (no base stage). Times: ``docs/any_frame/from_scratch/``. The
    shipped ``chairs`` adds ``--graph-aggregate max --steps 6000 --train-objects 1024 --variety
    real3 --snap --facing-prior top`` (about 37 min on 2 cores, ``docs/any_frame/longer/``), the
    shipped ``mugs`` ``--graph-aggregate max --steps 4500 --train-objects 1024`` (about 28 min,
    ``docs/any_frame/mugs_max/``).

    Training objects of the ``"real"`` generator variety (split backs, posts to the floor,
    office bases, stools, board tops, handle shapes, merges and splits), 128 more with redundant
    parts left in place, every example in the bounding-box frame of its damaged cloud at a yaw
    within +-22.5 degrees. Rows ``*_anyframe``: every test object at a random yaw, scale 0.3-5
    and offset up to 20, repaired with 16 yaw hypotheses (two model passes each) and scored back
    in the generator's frame; ``gt_so3``: also tilted uniformly in SO(3). Times and results:
    ``docs/any_frame/``.
    """
    return dataclasses.replace(
        default(),
        steps=1500,
        warmup_steps=50,
        learning_rate=5e-4,
        frame_jitter_deg=22.5,
        yaw_hypotheses=16,
        variety="real",
        ood_train_objects=128,
        models=("graph", "identity"),
        base_steps=4000,
    )


PRESETS: dict[str, RepairConfig] = {
    "smoke": smoke(),
    "default": default(),
    "paper": paper(),
    "anyframe": anyframe(),
}
