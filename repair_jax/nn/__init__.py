"""Flax modules: PointNet and the pose heads (``pointnet``), the part graph (``part_graph``) and
the FoldingNet auto-encoder (``foldingnet``)."""
