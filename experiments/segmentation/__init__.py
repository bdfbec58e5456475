"""Segmentation quality: backends against the ground-truth parts, per class, before and after.

The command line is in ``cli`` (``python -m experiments.segmentation``)."""

from experiments.segmentation.cli import main  # noqa: F401
