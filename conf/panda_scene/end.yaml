# Fig. 7(b): a bottle and a box beside the retreat, near the end of the motion (high variance).
# The point clouds are made by scripts/make_panda_scenes.py from `can` and `layout`.
kind: end
can: [0.49, -0.04, 0.02]
can_cloud: end_can.ply
obstacle_cloud: end_obstacles.ply
layout:                           # tgo.experiments.disentangle.clouds.scene_obstacles('end', ...)
  phases: [0.84, 0.90]            # motion phases of the bottle and the box
  depth: [0.0, 0.0]               # they touch the predicted TCP path (the hand is 5 cm wide around it)
  above: 0.0                      # their tops are level with the predicted path
  bottle_radius: 0.04
  box_size: [0.07, 0.08, 0.0]     # the height follows from `above`
