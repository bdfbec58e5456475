"""The seed's box-manipulation ablation (section 6.3.1, Fig. 6.4/6.6, Table 6.7).

``python -m experiments.box_ablation`` runs ``cli`` (flags, preset, write); the budgets are in
``presets``, the protocol, metrics and training in ``run``, the pose batch, losses and inference
in ``pose``, the choice of params on the validation set in ``select``, the protocol check,
figures and Markdown in ``report``, and the learning curves of long runs in ``curves``."""

from experiments.box_ablation.cli import main  # noqa: F401
