# ruff: noqa
"""The generator's parts of held-out ``gt`` objects: ``python docs/any_frame/reframe/objects.py SPLIT I,J,...``"""

import dataclasses, sys, numpy as np
from experiments.repair import presets, run
from repair_jax.data import datasets, shapes

config = dataclasses.replace(presets.anyframe(), split=sys.argv[1], workers=1)
seed = run.test_seed(config, False)
for i in map(int, sys.argv[2].split(",")):
    label, s, extra = datasets.object_spec(sys.argv[1], i, seed, False)
    o = shapes.generate(label, s, extra_parts=extra)
    print(i, label, o.num_parts, o.part_names, getattr(o, "name", ""))
