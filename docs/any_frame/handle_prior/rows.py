# ruff: noqa
"""Mugs in any frame with and without the handle facing prior (issue 14): moved part placed,
untouched kept and the shape up to a rigid motion (``shape_success_rigid``), one motion, on the
first N objects of the anyframe preset's held-out set (validation with SEED=6000, test with
SEED=0; cached under ``cache/``). Rows: ``given`` (the generator's frame), ``facing`` (any
position and scale, the facing known), ``hK`` (any frame, K yaw hypotheses), ``handleW`` (16
hypotheses, ``facing_prior="handle"`` with a window of W degrees).

    SEED=6000 PYTHONPATH=. python docs/any_frame/handle_prior/rows.py mugs gt 128 given,h16,handle45,handle30,handle67.5
    PYTHONPATH=. python docs/any_frame/handle_prior/rows.py mugs gt 128 given,h16,facing,h32,handle45
"""

import dataclasses, os, sys, time, warnings

warnings.filterwarnings("ignore")
from experiments.repair import presets
from experiments.repair import run as repair_run
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair import facing
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer


def main():
    ck, setname, n, rows = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4].split(",")
    seed0 = int(os.environ.get("SEED", "0"))
    print(machine_description(), f"load {os.getloadavg()[0]:.1f}", ck, setname, f"seed {seed0}")
    config = dataclasses.replace(
        presets.PRESETS["anyframe"],
        split="mugs",
        seed=seed0,
        coacd_test_objects=0,
        crease_test_objects=0,
    )
    test_set = repair_run.test_sets(config, "cache", progress=False)[setname]
    batch = repair.RepairBatch(*(f[:n] for f in test_set))
    raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
    seed = repair_run.test_seed(config, setname == "ood_gt")
    for r in rows:
        t0 = time.perf_counter()
        facing.HANDLE_WINDOW_DEG = 45.0
        if r == "given":
            one = Repairer.from_pretrained(ck, moved_parts="one", batch_size=16, frame="given")
            m = repair.evaluate(one.predict_poses, batch, 16)
        else:
            kw = dict(hypotheses=16, seed=seed, modes=("one",), facing_prior="none")
            if r == "facing":
                kw.update(hypotheses=1, moved=False)
            elif r[0] == "h" and r[1:].isdigit():
                kw.update(hypotheses=int(r[1:]))
            elif r.startswith("handle"):
                facing.HANDLE_WINDOW_DEG = float(r[len("handle") :])
                kw.update(facing_prior="handle")
            else:
                raise SystemExit(f"unknown row {r}")
            m = F.evaluate_any_frame(raw.predict_poses, batch, raw.budgets, 16, **kw)["one"]
        print(
            f"{r}: placed {100 * m['moved_success']:.1f}% kept {100 * m['untouched_success']:.1f}% "
            f"rigid {100 * m['shape_success_rigid']:.1f}% ({n} {setname}) "
            f"{time.perf_counter() - t0:.0f}s",
            flush=True,
        )
    facing.HANDLE_WINDOW_DEG = 45.0


if __name__ == "__main__":
    main()
