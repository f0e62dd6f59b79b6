boxes:
  - {name: shelf, center: [0.5, 0.0, 0.4], size: [0.3, 0.6, 0.02], quaternion_wxyz: [1.0, 0.5, 0.0, 0.0]}
