# Planner settings of the tgo tune example (tgo tune --config): tgo plan's defaults, with the
# obstacle cost sampled twice per segment (subsamples 2, at --waypoints 32) and at most 50
# accepted steps per plan, so that one generation of 8 candidates x 12 training scenes plans in seconds.
cost_scale: normalized
weights: {smooth: 1.0, obs: 1000.0, demo: 1.0, man: 0.0}
subsamples: 2
iterations: 50
