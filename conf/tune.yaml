# CMA-ES tuning of θ = [smooth, obs, demo, man] on obstacle-avoiding demonstrations (paper Sec. III-D).
# Schema: tgo/experiments/tune_config.py (TuneConfig).
#   python scripts/tune.py                                    # the shipped planar avoidance set
#   python scripts/tune.py seed=2 space=joint
#   python scripts/planar.py --config-dir <run dir> weights=tuned    # plan with the tuned weights
defaults:
  - tune_schema
  - _self_

dataset: null        # .npz avoidance set; null = tgo/data/planar_avoidance.npz
space: ee            # eq. 31 distance: ee (end effector, m) | joint (rad)
fixed: smooth        # the weight kept constant, as in the paper
fixed_value: 1.0
bounds:              # (lo, hi), searched in log10 space
  smooth: [0.1, 10.0]
  obs: [30.0, 3000.0]
  demo: [0.005, 0.5]
  man: [0.003, 0.3]
popsize: 10          # candidates per generation: one batched plan of popsize x 4 problems
generations: 20
sigma0: 0.25         # initial step, in units of the normalized log box [0, 1]^3
seed: 1              # >= 1 (cma treats 0 as random)
init: null           # [smooth, obs, demo, man] to start from; null = random in the box (from seed)
penalty: 1000.0      # L given to a candidate whose plan diverges (non-finite L)
planner:             # null = the avoidance set's own planner settings (as the expert planned)
  step: null
  iterations: null
  tolerance: null
  gradient_tolerance: null
  subsamples: null
  gradient: null
  max_backtracks: null
  compile: null       # true: one compiled graph for the evaluation, reused by every generation
heldout: true        # evaluate θ̂ and θ* on the held-out scenes too
checkpoint: checkpoint.json   # in the run dir; rerunning with the same hydra.run.dir resumes; null = off
threads: 1
progress: true
rerun: true
figures: true

hydra:
  job:
    chdir: false
  run:
    dir: outputs/tune/${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/tune/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.override_dirname}
