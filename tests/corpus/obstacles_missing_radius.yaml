spheres:
  - {name: ball, center: [0.9, 0.6]}
