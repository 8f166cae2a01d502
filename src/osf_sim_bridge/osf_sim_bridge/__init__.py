"""PyBullet world, training-data generation, and the pybullet_bridge node."""
