# a ball on the planar arm's first link at the shipped demonstrations' start configuration
spheres:
  - {name: blocker, center: [0.2295, -0.1933], radius: 0.05}
