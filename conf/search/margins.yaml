# @package _global_
# The three weights and the obstacle margin: min_margin (m) and its variance scaling margin_scale
# (ε of eq. 16), searched linearly, since the obstacle term is zero beyond its margin whatever its weight.
bounds:
  smooth: [0.1, 10.0]
  obs: [30.0, 3000.0]
  demo: [0.005, 0.5]
  man: [0.003, 0.3]
  min_margin: [0.005, 0.2]
  margin_scale: [0.0, 5.0]
scales:
  min_margin: linear
  margin_scale: linear
hold: {}
