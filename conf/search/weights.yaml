# @package _global_
# The paper's search: λ_obs, λ_demo and λ_man in log10 space (λ_smooth fixed), margins as configured.
bounds:
  smooth: [0.1, 10.0]
  obs: [30.0, 3000.0]
  demo: [0.005, 0.5]
  man: [0.003, 0.3]
scales: {}
hold: {}
