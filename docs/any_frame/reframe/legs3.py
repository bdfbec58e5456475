# ruff: noqa
"""Top extents, top vertex count and leg angles / radii (degrees, about the origin) of held-out
``gt`` tables: ``PYTHONPATH=. python docs/any_frame/reframe/legs3.py I,J,...``"""

import dataclasses, sys, numpy as np
from experiments.repair import presets, run
from repair_jax.data import datasets, shapes

config = dataclasses.replace(presets.anyframe(), split="tables", workers=1)
seed = run.test_seed(config, False)
for i in map(int, sys.argv[1].split(",")):
    label, s, extra = datasets.object_spec("tables", i, seed, False)
    o = shapes.generate(label, s, extra_parts=extra)
    top = o.meshes[0]
    ext = top.extents
    nv = len(top.vertices)
    legs = [m for n, m in zip(o.part_names, o.meshes) if n.startswith("leg")]
    ang = [np.degrees(np.arctan2(*m.centroid[[1, 0]])) for m in legs]
    print(
        i,
        o.num_parts,
        "top extents %.3f %.3f %.3f" % tuple(ext),
        "verts",
        nv,
        "leg angles",
        np.round(ang, 1),
        "leg r",
        np.round([np.linalg.norm(m.centroid[:2]) for m in legs], 3),
    )
