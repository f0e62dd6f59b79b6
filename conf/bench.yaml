# Speed benchmarks (fast batched planning). Writes bench.json (one key per item, units in the keys).
#   python scripts/bench.py                 # full run, CPU
#   python scripts/bench.py quick=true      # reduced sizes and repeats, a few minutes
#   python scripts/bench.py device=cuda dtype=float32
quick: false
only: null               # a list of items that stand alone (banded_solve, broad_phase, ur5_example, urdf_info, panda_tuning, peer) to run by themselves
device: cpu
dtype: float64
threads: 2
compile: false           # torch.compile the forward kinematics (Robot.compile_kinematics)
out: bench.json          # relative to the working directory
repeats: 10
batch_sizes: [1, 16, 64, 256]
pk_batch: 64             # B of pk_ratio and kernel_overhead
banded_n: 256
banded_batch: 256
block_banded_n: 64       # block_banded_solve: waypoints (block rows) of D×D blocks
block_banded_dof: 7      # joints per waypoint (D)
block_banded_batch_sizes: [1, 64, 256]
quick_repeats: 3
quick_batch_sizes: [1, 16]
quick_pk_batch: 16
quick_banded_batch: 64
quick_block_banded_batch_sizes: [1, 16]
quick_bookshelf_iterations: 30   # quick mode: only the clearest goals, 30 iterations

# (a)-(e): a Panda plan with every body sphere, from a straight line between random configurations
waypoints: 64
iterations: 100          # single_plan; tolerance 0: every plan runs exactly this many iterations (unless its line search fails)
batched_iterations: 20   # batched, pk_ratio, kernel_overhead, memory (throughput per iteration does not depend on it)
obstacles: 20            # spheres per problem
method: chomp            # no demonstrations here (tgo plans only with a guide)
step: covariant          # the throughput items time a fixed number of covariant iterations (eq. 30)
weights: [1.0, 1000.0, 0.0, 0.0]
step_size: 1.0e-3
max_backtracks: 20
subsamples: 1
gradient: exact
trials_per_round: 2         # single_plan: line-search step sizes per call (the same plan, fewer calls)
batched_trials_per_round: 1 # batched, pk_ratio, kernel_overhead, memory: large batches are compute-bound

# time to a converged plan, the LM step against the covariant step (eq. 30), on the experiments'
# own problems and settings (each case also uses its experiment's weights and stopping criterion)
convergence:
  cases: [planar_early, planar_late, planar_random, panda_mid]
  quick_cases: [planar_early, planar_late]
  methods: [tgo, chomp]
  covariant_iterations: 5000   # the covariant step's budget (it may stall or stop at it)
  quick_covariant_iterations: 300
  repeats: 3                   # LM plans per case (the median is reported); the covariant plan runs once

bookshelf: null          # MotionBenchMaker YAML; null = tgo/data/motionbenchmaker/bookshelf_small_panda.yaml
bookshelf_planner:
  waypoints: 32
  iterations: 100
  tolerance: 1.0e-6
  weights: [1.0, 1000.0, 0.0, 0.0]
  step_size: 1.0
  max_backtracks: 12
  subsamples: 2
  gradient: exact
  step: lm               # the default step; each plan stops when it converges
  seeds: 4               # multi-seed runs: seed 0 = the straight line, 3 smooth perturbations
  seed_scale: 0.3        # rad, largest perturbation per joint
  check_every: 5         # anytime: stop a problem once a seed is feasible (checked every 5 iterations)

# One cost evaluation of the loop, eager and compiled (compile: true), against the bare kernel
# (FK + Jᵀg) and a bare streaming pass; then whole LM plans, eager and compiled.
evaluation:
  order: 2               # 2: the LM step's evaluation (cost, gradient, curvature); 1: the covariant step's
  cases:
    - {robot: planar, B: 1, N: 60}
    - {robot: planar, B: 64, N: 60}
    - {robot: planar, B: 1024, N: 100}
    - {robot: panda, B: 1, N: 64}
    - {robot: panda, B: 64, N: 64}
  quick_cases:
    - {robot: planar, B: 1, N: 60}
    - {robot: planar, B: 16, N: 60}
  plan_cases: [planar_B1_N60, planar_B64_N60]
  quick_plan_cases: [planar_B1_N60]

# the broad phase of tgo.scene.broadphase: one evaluation against large point clouds, plain search and grid
broad_phase:
  waypoints: 64
  subsamples: 2
  table: [3.0, 2.0]      # a floor scan at z = 0 around the robot (m), voxelized at `voxel`
  voxel: 0.02
  clouds: [panda_scenes/mid_can.ply, panda_scenes/mid_obstacles.ply]   # the CLI example's, under tgo/data

peer: true               # PyRoki on the planar Fig. 2 scenes, where installed (pip install -e ".[peer]")

hydra:
  job:
    chdir: false
  run:
    dir: outputs/bench/${now:%Y%m%d-%H%M%S}
  output_subdir: null
