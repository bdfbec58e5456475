"""Object repair end to end (seed 6.3.2): train, evaluate against baselines, write figures.

The command line is in ``cli`` (``python -m experiments.repair``)."""

from experiments.repair.cli import main  # noqa: F401
