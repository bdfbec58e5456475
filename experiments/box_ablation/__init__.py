"""The seed's box-manipulation ablation (section 6.3.1, Fig. 6.4/6.6, Table 6.7).

The command line is in ``cli`` (``python -m experiments.box_ablation``)."""

from experiments.box_ablation.cli import main  # noqa: F401
