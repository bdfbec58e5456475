"""Checkpoints: the one error type for a checkpoint that cannot be used.

Saving and loading the repair model's checkpoints lives in :mod:`repair_jax.repair.inference`
and the resumable training state in :mod:`repair_jax.train`; both raise :class:`CheckpointError`.
"""

from __future__ import annotations


class CheckpointError(ValueError):
    """A checkpoint folder is missing, incomplete, corrupt or does not fit the requested model."""
