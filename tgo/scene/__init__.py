"""The scene: obstacle primitives and their signed distances, point clouds, the broad phase, clearances and the collision check."""
