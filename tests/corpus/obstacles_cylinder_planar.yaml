cylinders:
  - {name: can, center: [0.9, 0.6], radius: 0.05, length: 0.2}
