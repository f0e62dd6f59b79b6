# Planner settings for `tgo plan --config conf/cli/planar.yaml` on the planar 3-link arm: those
# of the planar experiment (conf/planar.yaml, conf/weights/planar.yaml).
method: tgo
step: lm                 # lm (Levenberg–Marquardt damped by the metric) | covariant (eq. 30)
iterations: 200
max_backtracks: 12
cost_scale: raw          # the experiment's weights are for eq. 10 as written (tgo plan's default: normalized)
weights: {smooth: 1.0, obs: 1000.0, demo: 0.01, man: 0.0}
gradient: exact          # exact | functional (eqs. 17, 25; step covariant only) | autograd
trials_per_round: 2      # covariant only: line-search step sizes per call (the same plan, faster for one problem)
