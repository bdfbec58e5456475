# ruff: noqa: E402
"""``experiments.real_meshes`` with the refinement after the choice of ``rows.py``.

    PYTHONPATH=. python docs/any_frame/refine_after/real.py --data DIR --out OUT --no-figures \
        --seeds 20 --methods crease --refine 6
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from rows import after_choice

from experiments.real_meshes import cli
from repair_jax.repair import frame

frame.predict_any_frame = after_choice
cli.main(sys.argv[1:])
