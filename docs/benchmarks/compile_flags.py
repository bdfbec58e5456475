"""Compile time of one small train step under the XLA flags the fast tests use.

    PYTHONPATH=. python docs/benchmarks/compile_flags.py

The box ablation's PointNet train step (the one ``tests/test_train.py`` compiles), lowered and
compiled with backend optimisations off (as every fast test), in a fresh process per flag set
(XLA reads ``XLA_FLAGS`` once): XLA's defaults, loop emitters, and loop emitters with one
code-generation thread (what ``tests/conftest.py`` sets for a run of fast tests only).
"""

from __future__ import annotations

import os
import subprocess
import sys

FLAG_SETS = {
    "defaults": "",
    "loop emitters": "--xla_cpu_use_fusion_emitters=false",
    "loop emitters, 1 thread": (
        "--xla_cpu_use_fusion_emitters=false --xla_cpu_parallel_codegen_split_count=1"
    ),
}

_CHILD = """
import time, jax
jax.config.update("jax_disable_most_optimizations", True)
from experiments.box_ablation.pose import pose_loss
from experiments.box_ablation.run import box_reference_cloud, make_batch_fn
from repair_jax.nn.pointnet import PointNetPose
from repair_jax.train import create_train_state, make_optimizer, make_train_step
model = PointNetPose(rotation="6d", translation_mode="absolute", feature_dim=32,
                     backbone=(16, 16), hidden=(32,))
batch_fn = make_batch_fn(box_reference_cloud(256, seed=0), "translation", batch_size=8,
                         model_points=64, seed=0)
b = batch_fn(0)
params = jax.jit(model.init)(jax.random.PRNGKey(0), b.points, b.mask)
opt = make_optimizer(3e-3, schedule="warmup_cosine", total_steps=6, warmup_steps=1)
step = make_train_step(model, pose_loss("chamfer"), opt)
lowered = step.lower(create_train_state(params, opt), b, jax.random.PRNGKey(0))
t0 = time.perf_counter()
lowered.compile()
print(f"{time.perf_counter() - t0:.2f}")
"""


def main() -> None:
    from benchmarks.roofline import machine_description

    print("machine:", machine_description())
    for name, flags in FLAG_SETS.items():
        env = dict(os.environ, XLA_FLAGS=flags)
        times = [
            float(
                subprocess.run(
                    [sys.executable, "-c", _CHILD],
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout.split()[-1]
            )
            for _ in range(3)
        ]
        print(
            f"{name}: compile {min(times):.2f} s (best of 3; {', '.join(f'{t:.2f}' for t in times)})"
        )


if __name__ == "__main__":
    main()
