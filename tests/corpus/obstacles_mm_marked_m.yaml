# millimetres, marked as metres
units: m
spheres:
  - {name: ball, center: [900.0, 600.0], radius: 50.0}
