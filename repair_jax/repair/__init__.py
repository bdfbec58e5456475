"""Object repair: one preparation, damaged examples, the reconstruction loss, evaluation and
inference.

* :mod:`~repair_jax.repair.prepare`: :class:`RepairBatch` and :func:`prepare_parts`, the one
  preparation (sampled object -> segments -> padded parts) of the test protocol and of
  :class:`Repairer`;
* :mod:`~repair_jax.repair.sampler`: :func:`make_repair_example` (the test protocol: sample,
  damage one part, segment the *damaged* object, pad) and :class:`DamageSampler` (stored,
  segmented objects damaged afresh at every training step, from ``(seed, step)`` only);
* :mod:`~repair_jax.repair.loss`: :func:`repair_loss` (no pose label: the predicted poses are
  applied to the damaged parts and compared with the undamaged ones);
* :mod:`~repair_jax.repair.evaluate`: :func:`evaluate`, :func:`keep_one_motion`;
* :mod:`~repair_jax.repair.inference`: :class:`Repairer`, :class:`RepairResult`;
* :mod:`~repair_jax.repair.frame`: canonical frames and yaw hypotheses (any position, scale and
  facing); :mod:`~repair_jax.repair.refine`: iterative refinement (apply, predict again,
  compose);
* :mod:`~repair_jax.repair.shipped`: the shipped checkpoints' frozen check sets.

Checkpoint save/load is :mod:`repair_jax.checkpoint`; budgets are
:class:`repair_jax.parts.Budgets`.
"""

from repair_jax.parts import Budgets
from repair_jax.repair.evaluate import _metrics, _nanmean, batch_metrics, evaluate, keep_one_motion
from repair_jax.repair.inference import Repairer, RepairResult, predictor
from repair_jax.repair.loss import repair_loss
from repair_jax.repair.mirror import MirrorFit, MirrorSettings, mirror_repair
from repair_jax.repair.prepare import (
    SEGMENTATIONS,
    PreparedParts,
    RepairBatch,
    SampledObject,
    check_segmentation,
    model_inputs,
    prepare_parts,
    segment_points,
    stack,
    with_target,
)
from repair_jax.repair.sampler import (
    DamageSampler,
    damage_cloud,
    damage_object,
    damaged_sample,
    example_from_cloud,
    make_repair_example,
)
from repair_jax.repair.shipped import CHECK_SEEDS, check_metrics, check_set, ship_checkpoint

#: The earlier name of :class:`repair_jax.parts.Budgets` (the same type).
RepairBudgets = Budgets

__all__ = [
    "CHECK_SEEDS",
    "SEGMENTATIONS",
    "Budgets",
    "DamageSampler",
    "MirrorFit",
    "MirrorSettings",
    "PreparedParts",
    "RepairBatch",
    "RepairBudgets",
    "RepairResult",
    "Repairer",
    "SampledObject",
    "_metrics",
    "_nanmean",
    "batch_metrics",
    "check_metrics",
    "check_segmentation",
    "check_set",
    "damage_cloud",
    "damage_object",
    "damaged_sample",
    "evaluate",
    "example_from_cloud",
    "keep_one_motion",
    "make_repair_example",
    "mirror_repair",
    "model_inputs",
    "predictor",
    "repair_loss",
    "prepare_parts",
    "segment_points",
    "ship_checkpoint",
    "stack",
    "with_target",
]
