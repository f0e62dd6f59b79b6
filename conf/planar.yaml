# Planar 3-link experiments (paper Sec. IV-A). Schema: tgo/experiments/config.py (PlanarConfig).
#   python scripts/planar.py                                  # tgo (+ CHOMP for comparison) on scene 'early'
#   python scripts/planar.py -m planner=tgo,chomp scene=early,late
#   python scripts/planar.py scene=random                     # Fig. 3: 100 seeded random scenes
defaults:
  - planar_schema
  - planner: tgo
  - scene: early
  - robot: planar3
  - weights: planar
  - _self_

seed: 1
device: cpu
dtype: float64
threads: 1           # torch intra-op threads (0 = torch default); small planar problems want 1
demos: null          # .npz of demonstrations; null = the shipped set tgo/data/planar_demos.npz
waypoints: 60
align_smooth: 3.0    # Gaussian filter sigma (samples) after DTW alignment, removes re-indexing steps; 0 = none
cov_floor: 0.01      # m: floor of the demos' per-waypoint standard deviation
compare: true        # also run the other planner from the same initial trajectory
rerun: true
figures: true

optimizer:
  cost_scale: raw        # raw: eq. 10 as written | normalized: weights that carry over between robots (README)
  step: lm               # lm (Levenberg–Marquardt damped by the metric) | covariant (eq. 30 with a line search)
  iterations: 200        # accepted steps at most
  damping: 1.0           # lm: initial μ of (H + μM)δ = −∇C (μ = 1: the covariant step η = 1 where H = 0)
  min_damping: 1.0e-6    # lm: μ never drops below this
  max_damping: 1.0e+10   # lm: a problem whose μ grows beyond this is stalled
  accept_ratio: 1.0e-4   # lm: accept when the actual decrease is at least this times the predicted one
  step_size: 1.0        # covariant: initial η
  max_step_size: 1.0
  step_growth: 2.0
  backtrack: 0.5
  max_backtracks: 12     # trials rejected in a row (line-search backtracks, or lm damping increases) before a problem is stalled
  armijo: 1.0e-4
  tolerance: 1.0e-6      # converged: the last step decreased the cost by at most this, relative, ...
  gradient_tolerance: 1.0e-4  # ... and the gradient in the step's metric, ∇Cᵀ A⁻¹ ∇C <= this · |C|
  cost_floor: 1.0e-6     # ... with |C| floored at this (cost units): binds only on costs near 0, none here
  subsamples: 4          # obstacle-cost samples per segment
  check_resolution: 10   # dense collision check: samples per segment
  gradient: exact        # exact (gradient of the discretized cost) | functional (eqs. 17, 25; step covariant only) | autograd
  limit_iterations: 10
  trials_per_round: 1    # covariant: line-search step sizes evaluated per call (same plan; 2 is faster for single plans)
  compile: false         # one torch.compile graph for the evaluation (pays off over many plans; the first compiles)

tgo:
  margin_scale: 1.0      # ε of eq. 16
  spread: std            # std | variance: how σ^max is read from the covariance (eqs. 16, 29)
  min_margin: 0.03       # m
  k_w1: 1.0              # eq. 29
  k_w2: 3.0
  metric_normalize: true
  metric_floor: 0.01

chomp:
  margin: 0.05           # m, CHOMP's constant margin

timing:                  # the first problem's plans timed (TOPP-RA) into timed/<planner>/: CSV, NPZ (+ ROS bags)
  enabled: false
  rate: 100.0            # Hz, samples of the timed trajectory
  velocity_scale: 1.0    # times the URDF's velocity limits
  acceleration_scale: 1.0  # times the acceleration limits (default: 2 x the scaled velocity limit per s)

hydra:
  job:
    chdir: false
  run:
    dir: outputs/planar/${scene.kind}_${planner.method}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/planar/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.override_dirname}
