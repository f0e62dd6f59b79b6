# Planner settings for `tgo plan --config conf/cli/panda.yaml` on the Panda: those of the
# rope-disentangling experiment (conf/disentangle.yaml). Keys are tgo.PlannerConfig fields; every
# key and type is checked, nothing is evaluated.
method: tgo
cost_scale: raw          # the experiment's weights are for eq. 10 as written (tgo plan's default: normalized)
weights: {smooth: 1.0, obs: 1000.0, demo: 1.0, man: 0.0}
step: lm                 # lm (Levenberg–Marquardt damped by the metric) | covariant (eq. 30)
iterations: 200
max_backtracks: 20       # rejected trials in a row before a plan is stalled
margin_scale: 1.0        # ε of eq. 16: margin = ε·σ (m), floored at min_margin
min_margin: 0.03
k_w1: 1.0                # eq. 29
k_w2: 3.0
gradient: exact          # exact (gradient of the discretized cost) | functional (eqs. 17, 25; step covariant only) | autograd
step_size: 1.0e-3        # covariant only: the Panda's covariant steps are ~1e-3 of the planar ones
trials_per_round: 2      # covariant only: line-search step sizes per call (the same plan, faster for one problem)
