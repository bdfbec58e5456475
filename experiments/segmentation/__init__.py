"""Segmentation quality: backends against the ground-truth parts, per class, before and after.

``python -m experiments.segmentation``: the command line in ``cli``, the presets (command, time
and numbers to expect) in ``presets``, the scoring in ``run``, the Markdown in ``report``."""

from experiments.segmentation.cli import main  # noqa: F401
