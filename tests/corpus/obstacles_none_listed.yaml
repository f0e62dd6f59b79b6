units: m
spheres: []
