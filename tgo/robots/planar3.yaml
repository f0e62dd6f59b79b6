# Robot description for tgo.Robot.builtin("planar3").
name: planar3
urdf: planar3.urdf
end_effector: ee_link
task_axes: [0, 1]          # the arm moves in the x-y plane: P = 2
# Body spheres: spheres fixed in link frames. A "segment" places `count` spheres evenly on
# the open-closed segment (start, end], so no sphere sits on a joint axis that never moves.
body_spheres:
  - {link: link1, start: [0.0, 0.0, 0.0], end: [0.5, 0.0, 0.0], count: 10, radius: 0.03}
  - {link: link2, start: [0.0, 0.0, 0.0], end: [0.5, 0.0, 0.0], count: 10, radius: 0.03}
  - {link: link3, start: [0.0, 0.0, 0.0], end: [0.4, 0.0, 0.0], count: 8, radius: 0.03}
