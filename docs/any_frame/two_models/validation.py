"""Validation objects: one model's poses at the hypothesis another model's score chooses.

    python docs/any_frame/two_models/validation.py CHOICE_DUMP.npz POSE_DUMP.npz

Both ``../selection2/dump.py`` outputs on the same objects and frames (one pass, no snapping):
moved part placed with each model's own choice (residual + second pass) and crossed.
"""

import sys

import numpy as np

a, b = (np.load(p) for p in sys.argv[1:3])
idx = np.arange(a["succ"].shape[0])
choice_a = (a["res"] + a["sec"]).argmin(1)
choice_b = (b["res"] + b["sec"]).argmin(1)
print(f"{len(idx)} objects; {sys.argv[1]} (A), {sys.argv[2]} (B)")
print(f"A's poses at A's choice: {a['succ'][idx, choice_a].mean():.4f}")
print(f"B's poses at B's choice: {b['succ'][idx, choice_b].mean():.4f}")
print(f"B's poses at A's choice: {b['succ'][idx, choice_a].mean():.4f}")
print(f"A's poses at B's choice: {a['succ'][idx, choice_b].mean():.4f}")
