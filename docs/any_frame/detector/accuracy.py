# ruff: noqa: E402
"""How often each rule picks the damaged segment (held-out sets, the generator's frame).

PYTHONPATH=. python docs/any_frame/detector/accuracy.py SPLIT POSE_CKPT DETECTOR_DIR SETS N
"""

import pickle
import sys
import warnings
from pathlib import Path

warnings.filterwarnings("ignore")
import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from detector import DamageDetector, config_for, damaged_parts

from experiments.repair import run
from repair_jax import geometry, repair
from repair_jax.machine import machine_description
from repair_jax.repair.inference import Repairer

split, ck, det_dir, sets, n = sys.argv[1:6]
with open(Path(det_dir) / "detector_params.pkl", "rb") as f:
    det_params = pickle.load(f)
tests = run.test_sets(config_for(split), "cache", progress=False)
rep = Repairer.from_pretrained(ck, moved_parts="all", frame="given")
print(f"# {split}, pose {ck}, detector {det_dir}; {machine_description()}")
for name in sets.split(","):
    b = repair.RepairBatch(*(np.asarray(f)[: int(n)] for f in tests[name]))
    t, q = rep.predict_poses(b)
    pm = b.point_mask & b.part_mask[..., None]
    own = geometry.apply_pose_about(jnp.asarray(b.points), jnp.asarray(b.centers), t, q)
    disp = (np.linalg.norm(np.asarray(own) - b.points, axis=-1) * pm).sum(-1) / np.maximum(
        pm.sum(-1), 1
    )
    disp = np.where(b.part_mask, disp, -1.0)
    adj = (
        b.part_mask[:, :, None]
        & b.part_mask[:, None, :]
        & ~np.eye(b.part_mask.shape[1], dtype=bool)
    )
    logits = DamageDetector().apply(det_params, b.points, b.point_mask, b.part_mask, b.centers, adj)
    prob = np.asarray(jax.nn.softmax(logits, -1))
    y = np.asarray(damaged_parts(b)) > 0
    has = y.any(-1)
    for rule, score in (("motion", disp), ("detector", prob), ("product", prob * disp)):
        hit = y[np.arange(len(y)), score.argmax(-1)]
        print(f"{name:7s} {rule:9s} picks the damaged segment in {hit[has].sum()} of {has.sum()}")
