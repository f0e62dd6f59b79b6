cuboid:
  table: {dims: [1.0, 1.0, 0.05], pose: [0.5, 0.0, -0.1, 1.0, 0.0]}
