# CMA-ES tuning of θ = [smooth, obs, demo, man] on obstacle-avoiding demonstrations (paper Sec. III-D).
# Schema: tgo/experiments/tune_config.py (TuneConfig).
#   python scripts/tune.py                                    # the shipped planar avoidance set
#   python scripts/tune.py seed=2 space=joint
#   python scripts/tune.py dataset=tgo/data/planar_avoidance_independent.npz search=margins grid=3
#   python scripts/planar.py --config-dir <run dir> weights=tuned    # plan with the tuned weights
defaults:
  - tune_schema
  - search: weights    # weights: the three weights, as in the paper | margins: and the obstacle margins
  - _self_

dataset: null        # .npz avoidance set; null = tgo/data/planar_avoidance.npz
space: ee            # eq. 31 distance: ee (end effector, m) | joint (rad)
fixed: smooth        # the weight kept constant, as in the paper
fixed_value: 1.0
# bounds, scales, hold: the search space, from the search group (conf/search/*.yaml)
widen: 2             # times the box may widen past a bound the best point ends on (0: only report it)
widen_generations: null   # generations after a widening; null = generations
default_weights: [1.0, 1000.0, 0.01, 0.0]   # the experiments' weights: "the default configuration" of the report
grid: 0              # > 1: also evaluate grid^k settings on the held-out scenes (the report's reference)
popsize: 10          # candidates per generation: one batched plan of popsize x 4 problems
generations: 20
sigma0: 0.25         # initial step, in units of the normalized log box [0, 1]^3
seed: 1              # >= 1 (cma treats 0 as random)
init: null           # [smooth, obs, demo, man] to start from; null = random in the box (from seed)
penalty: 1000.0      # L given to a candidate whose plan diverges (non-finite L)
collision_weight: 1.0    # L added per metre of a plan's deepest penetration (0: eq. 31 as written)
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
