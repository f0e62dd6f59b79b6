# Fig. 7(a): a box next to the can cuts the loop in the middle of the motion (low variance).
# The point clouds are made by scripts/make_panda_scenes.py from `can` and `layout`.
kind: mid
can: [0.50, 0.02, 0.015]          # context s: centre of the can's base (m)
can_cloud: mid_can.ply            # in tgo/data/panda_scenes (or a path)
obstacle_cloud: mid_obstacles.ply
layout:                           # tgo.experiments.disentangle.clouds.scene_obstacles('mid', ...)
  loop_fraction: 0.5              # where the loop is cut: half-way round
  depth: 0.02                     # the box reaches 2 cm inside the predicted loop radius
  top: 0.01                       # its top is 1 cm above the predicted loop plane
  width: 0.12
  thickness: 0.06
