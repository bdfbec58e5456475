"""Train-step time of the shipped ``tables`` model against the same model with 4 graph layers
(a probe for ``README.md`` here), alternated twice in one run so the machine's drift hits both.

    PYTHONPATH=. python docs/any_frame/capacity/step_time.py

The step of ``experiments.repair`` (model + part / object Chamfer), batch 16 x 16 parts x 256
points with 10 real parts (``benchmarks.bench_repair_step``'s synthetic batch), edge features on
and the graph's mean aggregate, as the shipped ``tables`` trains.
"""

import dataclasses
import warnings

warnings.filterwarnings("ignore")
import jax

from benchmarks.bench_repair_step import synthetic_batch
from benchmarks.roofline import best_time, machine_description
from experiments.repair.run import RepairConfig, model_spec
from repair_jax import repair
from repair_jax.checkpoint import build_model
from repair_jax.train import create_train_state, make_optimizer, make_train_step

if __name__ == "__main__":
    print(machine_description(), flush=True)
    base = dataclasses.replace(RepairConfig(), edge_features=True)
    batch = synthetic_batch(16, 16, 256, 10)
    inputs = repair.model_inputs(batch)
    loss_fn = repair.repair_loss(base.loss, object_weight=base.object_weight)

    def step_time(config):
        model = build_model(model_spec(config, "graph"))
        params = model.init(jax.random.key(0), *inputs)
        count = sum(x.size for x in jax.tree.leaves(params))
        opt = make_optimizer(1e-3, clip_norm=1.0)
        step = make_train_step(model, loss_fn, opt)
        holder = {"state": create_train_state(params, opt)}

        def run():
            holder["state"], metrics = step(holder["state"], batch, jax.random.key(1))
            jax.block_until_ready(metrics)

        return best_time(run, repeats=10, min_time=0.0), count

    variants = [
        ("2 graph layers (shipped)", base),
        ("4 graph layers", dataclasses.replace(base, graph_layers=4)),
    ]
    for round_ in range(2):
        for name, config in variants:
            seconds, count = step_time(config)
            print(
                f"round {round_}: {name:26s} {1e3 * seconds:7.1f} ms  {count / 1e6:.2f} M parameters",
                flush=True,
            )
