"""Real meshes: a folder of the user's meshes with a ``manifest.json``, loaded, segmented and
repaired by the shipped checkpoints in two frames.

``python -m experiments.real_meshes --data DIR``: the command line in ``cli``, the manifest in
``manifest``, the presets (command, time and result to expect) in ``presets``, the protocol in
``run``, the tables and figures in ``report``."""

from experiments.real_meshes.cli import main  # noqa: F401
