# ruff: noqa: E402
"""The real-mesh evaluation with a segment-choice rule of ``rows.py`` patched in.

    PYTHONPATH=. python docs/any_frame/detector/real_rule.py RULE DETECTOR_DIR DATA OUT

Only the ``loaded`` rows are meaningful: where no refinement pass records the kept segments,
``Repairer`` applies the one-motion prior last in the caller's frame, so in the ``moved`` frame
(scale 0.3-5, offset up to 20) the detector sees inputs far outside its training range.
"""

import sys

sys.path.insert(0, "docs/any_frame/detector")
rule, det_dir, data, out = sys.argv[1:5]
sys.argv = ["rows.py", "chairs", "chairs", det_dir, "gt", "1", "none"]
with open("docs/any_frame/detector/rows.py") as f:
    exec(compile(f.read().split("RULES = ")[0], "rows_head", "exec"))
RULE["rule"] = rule  # noqa: F821 (defined by rows.py's head)
from experiments.real_meshes import cli

cli.main(["--data", data, "--out", out, "--no-figures", "--seeds", "20", "--methods", "crease"])
