"""Out-of-distribution part-graph classification (seed section 5.5).

The command line is in ``cli`` (``python -m experiments.ood_classification``)."""

from experiments.ood_classification.cli import main  # noqa: F401
