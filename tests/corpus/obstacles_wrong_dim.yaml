spheres:
  - {name: ball, center: [0.9, 0.6, 0.0], radius: 0.1}
