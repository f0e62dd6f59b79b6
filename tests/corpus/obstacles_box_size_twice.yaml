boxes:
  - {name: crate, center: [0.9, 0.6], size: [0.2, 0.2], half_size: [0.1, 0.1]}
