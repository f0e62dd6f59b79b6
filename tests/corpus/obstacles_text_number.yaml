spheres:
  - {name: ball, center: [0.9, "six"], radius: 0.1}
