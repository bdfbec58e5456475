"""Graph-network ablation for the OOD classification experiment (which training generalises).

The command line is in ``cli`` (``python -m experiments.ood_gnn_ablation``)."""

from experiments.ood_gnn_ablation.cli import main  # noqa: F401
