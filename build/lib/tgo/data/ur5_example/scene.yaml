# The UR5 example's table (its top 5 mm below the UR5's mounting plane z = 0, which the fitted
# shoulder sphere reaches below by 2.4 mm) and a ball on the demonstrations' mean path;
# written by scripts/make_ur5_example.py
units: m
boxes:
- name: table
  center: [0.0, 0.0, -0.025]
  size: [2.0, 2.0, 0.04]
  rpy: [0, 0, 0]
spheres:
- name: ball
  center: [0.4773, 0.1092, 0.5126]
  radius: 0.06
