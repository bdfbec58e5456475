# ruff: noqa: E402
"""Objects with more parts than the 16 slots: merged (as now) or given more slots (a probe).

    PYTHONPATH=. python docs/any_frame/part_budget/probe.py SPLIT SETS N SLOTS

The first ``N`` objects of each of ``SETS`` (``gt``, ``ood_gt``: the ``anyframe`` preset's
held-out test sets, ``gt`` parts) built twice: at the checkpoints' budget of 16 part slots,
where an object of more parts has its smallest parts merged into their nearest
(``Budgets.merge_excess``, what the test protocol and ``Repairer`` do now), and at ``SLOTS``
slots (the same objects, seeds and clouds; nothing merged below ``SLOTS`` parts). The shipped
checkpoint ``SPLIT`` repairs both with its recorded inference, in any frame and with the facing
known (position and scale from the cloud), the one-motion prior kept: moved part placed and
untouched parts kept, scored in the generator's frame, over the whole set and over the objects
of more than 16 parts alone. The model's parameters do not depend on the number of slots.
"""

import dataclasses
import sys
import time
import warnings

warnings.filterwarnings("ignore")
import numpy as np

from docs.any_frame.inference_probes.rows import placed_and_kept
from experiments.repair import presets, run
from experiments.repair.data import test_seed
from repair_jax import repair
from repair_jax.machine import machine_description
from repair_jax.repair.inference import Repairer


def rows(slot_rep, config, batch, seed, label):
    for frame_name, extra in (
        ("any frame", {}),
        ("facing known", {"hypotheses": 1, "moved": False}),
    ):
        t0 = time.time()
        got = placed_and_kept(slot_rep, batch, config.budgets, seed, **extra)
        print(
            f"  {label}, {frame_name}: moved placed {got['moved_success']:.4f} untouched kept "
            f"{got['untouched_success']:.4f} (n={len(batch.points)}, {time.time() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    split, sets, n, slots = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3]), int(sys.argv[4])
    print(machine_description(), "argv", sys.argv[1:], flush=True)
    rep = Repairer.from_pretrained(split, moved_parts="one", batch_size=16)
    plain = dataclasses.replace(
        presets.anyframe(), split=split, workers=1, coacd_test_objects=0, crease_test_objects=0
    )
    wide = dataclasses.replace(plain, max_parts=slots)
    tests = {p.max_parts: run.test_sets(p, "cache", progress=False) for p in (plain, wide)}
    for name in sets:
        seed = test_seed(plain, name.startswith("ood"))
        wide_batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[slots][name]))
        parts = np.asarray(wide_batch.part_mask).sum(1)
        many = np.flatnonzero(parts > 16)
        print(
            f"{split} {name}: {len(parts)} objects, {len(many)} of more than 16 parts "
            f"(parts: {sorted(parts[many].tolist())})",
            flush=True,
        )
        for config, budget in ((plain, 16), (wide, slots)):
            # The same weights and inference over more slots (the checkpoint records 16).
            slot_rep = (
                rep
                if budget == 16
                else Repairer(
                    rep.model,
                    rep.params,
                    config.budgets,
                    config=rep.config,
                    moved_parts="one",
                    batch_size=16,
                )
            )
            batch = repair.RepairBatch(*(np.asarray(f)[:n] for f in tests[budget][name]))
            rows(slot_rep, config, batch, seed, f"{budget} slots, all")
            if len(many):
                sub = repair.RepairBatch(*(np.asarray(f)[many] for f in batch))
                rows(
                    slot_rep,
                    config,
                    sub,
                    seed,
                    f"{budget} slots, the {len(many)} of more than 16 parts",
                )
