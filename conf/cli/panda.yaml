# Planner settings for `tgo plan --config conf/cli/panda.yaml` on the Panda: those of the
# rope-disentangling experiment (conf/disentangle.yaml). Keys are tgo.PlannerConfig fields; every
# key and type is checked, nothing is evaluated.
method: tgo
weights: {smooth: 1.0, obs: 1000.0, demo: 1.0, man: 0.0}
iterations: 200
step_size: 1.0e-3        # the Panda's covariant steps are ~1e-3 of the planar ones
max_backtracks: 20
margin_scale: 1.0        # ε of eq. 16: margin = ε·σ (m), floored at min_margin
min_margin: 0.03
k_w1: 1.0                # eq. 29
k_w2: 3.0
gradient: analytic       # analytic (eq. 17) | exact | autograd
trials_per_round: 2      # line-search step sizes per call: the same plan, faster for one problem
