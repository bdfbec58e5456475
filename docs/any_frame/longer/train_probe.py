# ruff: noqa
"""Wall time per training step of train_model (chairs anyframe fine-tune config), no eval."""

import dataclasses, sys, tempfile, time

sys.path.insert(0, ".")
from experiments.repair import presets
from experiments.repair.data import training_arrays
from experiments.repair.run import base_config, train_model
from repair_jax.machine import machine_description


def main():
    print("machine:", machine_description(), flush=True)
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    fine = dataclasses.replace(presets.anyframe(), split="chairs", graph_aggregate="max")
    for name, cfg in [("base", base_config(fine)), ("fine-tune", fine)]:
        cfg = dataclasses.replace(cfg, steps=steps, checkpoint_every=10**6)
        # the experiment's own dataset cache (run() reads cache/datasets): nothing built twice
        arrays = training_arrays(cfg, "cache/datasets", progress=False)
        wd = tempfile.mkdtemp(prefix=f"train_probe_{name}_")  # a fresh run: nothing resumed
        t0 = time.perf_counter()
        _, _, hist = train_model(cfg, "graph", arrays, wd, progress=False)
        dt = time.perf_counter() - t0
        rows = [r for r in hist if r.get("kind") == "train"]
        print(
            f"{name}: {steps} steps {dt:.1f} s = {1e3 * dt / steps:.0f} ms/step "
            f"(first logged block at {rows[0]['time_s']:.1f} s, last {rows[-1]['time_s']:.1f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
