"""repair-jax: repairing 3D objects from point clouds with part graphs and Flax pose prediction.

Batched pose inference::

    import repair_jax

    repairer = repair_jax.Repairer.from_pretrained("chairs")   # or a checkpoint folder
    translations, quaternions = repairer.predict_poses(batch)  # [B, P, 3], [B, P, 4]
    results = repairer.repair(objects)                         # meshes, clouds or part lists

The package:

* ``objects`` (``PartedObject``: an object as named part meshes), ``geometry`` (quaternions,
  poses), ``losses`` (Chamfer, Sinkhorn EMD), ``metrics``, ``train`` (jitted step, resumable
  loop), ``checkpoint``, ``parallel``, ``cache``, ``machine``;
* ``data``: procedural generators (``data.shapes``), mesh files (``data.meshio``), surface
  sampling, damage, cached datasets;
* ``segment``: segmentation backends (``gt``, CoACD, concave creases) behind ``segment.segment``;
* ``parts``: budgets, padded part tensors, the contact graph;
* ``nn``: PointNet and pose heads, the part graph, the graph classifier, FoldingNet;
* ``repair``: preparation, the damage sampler, the loss, evaluation, inference (``Repairer``);
* ``classify``: part graphs, descriptors, graph kernels, SVMs, the graph network.

The experiments that use it live in ``experiments/`` and the speed measurements in
``benchmarks/``; neither is imported by the library.
"""

__version__ = "0.1.0"

_LAZY = {
    "Repairer": "repair_jax.repair.inference",
    "RepairResult": "repair_jax.repair.inference",
    "CheckpointError": "repair_jax.repair.inference",
    "available_checkpoints": "repair_jax.repair.inference",
    "RepairBatch": "repair_jax.repair",
    "PartedObject": "repair_jax.objects",
    "Classifier": "repair_jax.classify.classifier",
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    """Import the inference API on first use, so ``import repair_jax`` stays cheap."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'repair_jax' has no attribute {name!r}")
