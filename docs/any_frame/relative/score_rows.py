# ruff: noqa
"""Mugs in any frame through the relative prior (the shipped `mugs`' inference): does another
hypothesis score or more yaw hypotheses choose better? With one rigid segment as the rest, the
residual motion of a two-part mug is 0 under every hypothesis, and only the second-pass motion
tells them apart. Rows ``SCORE:K`` (``motion`` or ``decisive``, K hypotheses), one motion; the
first N objects of the anyframe preset's held-out set (validation with SEED=6000, test with
SEED=0).

    SEED=6000 PYTHONPATH=. python docs/any_frame/relative/score_rows.py mugs gt 128 motion:16,decisive:16,motion:32
"""

import dataclasses, os, sys, time, warnings

warnings.filterwarnings("ignore")
from experiments.repair import presets
from experiments.repair import run as repair_run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

ck, setname, n, rows = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4].split(",")
seed0 = int(os.environ.get("SEED", "0"))
print(machine_description(), ck, setname, f"seed {seed0}", flush=True)
config = dataclasses.replace(
    presets.PRESETS["anyframe"], split="mugs", seed=seed0, workers=1, coacd_test_objects=0, crease_test_objects=0
)
batch = repair.RepairBatch(*(f[:n] for f in repair_run.test_sets(config, "cache", progress=False)[setname]))
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
print("one_motion", raw.one_motion, flush=True)
seed = repair_run.test_seed(config, setname == "ood_gt")
for r in rows:
    t0 = time.perf_counter()
    score, k = r.split(":")
    m = F.evaluate_any_frame(
        raw.predict_poses, batch, raw.budgets, 16, hypotheses=int(k), seed=seed, modes=("one",),
        score=score, facing_prior="none",
    )["one"]
    print(
        f"{r}: placed {100 * m['moved_success']:.1f}% kept {100 * m['untouched_success']:.1f}% "
        f"rigid {100 * m['shape_success_rigid']:.1f}% ({n} {setname}) {time.perf_counter() - t0:.0f}s",
        flush=True,
    )
