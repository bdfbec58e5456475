# ruff: noqa
# any-frame rows through the library's facing_prior (validation with SEED=6000, test with SEED=0;
# PPP: points per part of the test sets, the checkpoint's budgets, default 256; COACD: CoACD
# test objects, for the set coacd, default 0)
import dataclasses, os, sys, time, warnings

warnings.filterwarnings("ignore")
from experiments.repair import presets, run
from repair_jax.machine import machine_description
from repair_jax.repair import frame as F
from repair_jax.repair.inference import Repairer

split, ck, sets, prior = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
seed = int(os.environ.get("SEED", "0"))
config = dataclasses.replace(
    presets.anyframe(),
    split=split,
    seed=seed,
    workers=1,
    points_per_part=int(os.environ.get("PPP", "256")),
    coacd_test_objects=int(os.environ.get("COACD", "0")),
    crease_test_objects=0,
)
print(machine_description(), ck, f"seed {seed} facing_prior {prior}", flush=True)
t0 = time.time()
tests = run.test_sets(config, "cache", progress=False)
raw = Repairer.from_pretrained(ck, moved_parts="all", batch_size=16, frame="given")
predict = lambda b: raw._predict(b, raw._apply)
for name in sets.split(","):
    m = F.evaluate_any_frame(
        predict,
        tests[name],
        raw.budgets,
        16,
        hypotheses=16,
        seed=run.test_seed(config, name.startswith("ood")),
        modes=("one",),
        snap=True,
        facing_prior=prior,
    )["one"]
    print(
        f"{split} {name} n={int(m['count'])} any snap facing_prior {prior}: moved {m['moved_success']:.4f} untouched {m['untouched_success']:.4f} ({time.time() - t0:.0f} s)",
        flush=True,
    )
