# Rope-disentangling experiment on a Franka Panda (paper Sec. IV-B, Fig. 5-10).
# Schema: tgo/experiments/disentangle/config.py (DisentangleConfig).
#   python scripts/disentangle.py                              # tgo (+ CHOMP) on panda_scene=mid
#   python scripts/disentangle.py panda_scene=end
#   python scripts/disentangle.py -m panda_scene=mid,end
#   python scripts/disentangle.py panda_scene=random           # benchmark: 50 seeded random scenes
defaults:
  - disentangle_schema
  - planner: tgo
  - panda_scene: mid
  - _self_

seed: 1
device: cpu
dtype: float64
threads: 1
demos: null              # .npz of demonstrations; null = tgo/data/panda_demos.npz
waypoints: 64
align_features: relative # DTW on the TCP path relative to the can (joints: on the joint trajectories)
align_smooth: 3.0        # Gaussian filter sigma (samples) after DTW
bandwidth: 0.1           # h of eq. 3 (m²); the 8 demo cans lie within ~0.1 m, so this is nearly global
cov_floor: 0.01          # m, floor of the per-waypoint standard deviation
finger_opening: 0.01     # m per finger: the gripper holds the rope
compare: true            # also run the other planner from the same initial trajectory
rerun: true
figures: true

# θ = [λ_smooth, λ_obs, λ_demo, λ_man] (eq. 10), chosen by hand for this experiment as in the paper
# (CHOMP ignores demo and man); see the README for the sweep behind them.
weights:
  smooth: 1.0
  obs: 1000.0
  demo: 1.0
  man: 0.0

optimizer:
  cost_scale: raw        # raw: eq. 10 as written | normalized: weights that carry over between robots (README)
  step: lm               # lm (Levenberg–Marquardt damped by the metric) | covariant (eq. 30 with a line search)
  iterations: 200        # accepted steps at most
  damping: 1.0           # lm: initial μ of (H + μM)δ = −∇C (μ = 1: the covariant step η = 1 where H = 0)
  min_damping: 1.0e-6    # lm: μ never drops below this
  max_damping: 1.0e+10   # lm: a problem whose μ grows beyond this is stalled
  accept_ratio: 1.0e-4   # lm: accept when the actual decrease is at least this times the predicted one
  step_size: 1.0e-3     # covariant: initial η; the Panda problem's covariant steps are ~1e-3 of the planar ones
  max_step_size: 1.0
  step_growth: 2.0
  backtrack: 0.5
  max_backtracks: 20     # trials rejected in a row (line-search backtracks, or lm damping increases) before a problem is stalled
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
  margin_scale: 1.0
  spread: std
  min_margin: 0.03
  k_w1: 1.0
  k_w2: 3.0
  metric_normalize: true
  metric_floor: 0.01

chomp:
  margin: 0.05

voxel:
  resolution: 0.02       # m, voxel side of the point cloud -> sphere sets
  radius: null           # m; null = voxel half-diagonal (1.73 cm)
  padding: 0.0

success:
  winding_min: 0.9       # turns around the can axis during the loop phase
  end_tolerance: 0.05    # m
  check_resolution: 10   # samples per segment of the dense checks

timing:                  # the first problem's plans timed (TOPP-RA) into timed/<planner>/: CSV, NPZ (+ ROS bags)
  enabled: false
  rate: 100.0            # Hz, samples of the timed trajectory
  velocity_scale: 1.0    # times the URDF's velocity limits
  acceleration_scale: 1.0  # times the acceleration limits (default: 2 x the scaled velocity limit per s)

hydra:
  job:
    chdir: false
  run:
    dir: outputs/disentangle/${panda_scene.kind}_${planner.method}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/disentangle/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.override_dirname}
