"""repair-jax: repairing 3D objects from point clouds with part graphs and Flax pose prediction."""

__version__ = "0.1.0"
