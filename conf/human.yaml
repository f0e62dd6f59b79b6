# Recorded human motion (LASA handwriting, pip install 'tgo[human]') on planar3, tgo beside CHOMP.
# Schema: tgo/experiments/config.py (HumanConfig); optimizer, tgo and chomp blocks at the schema's defaults
# (the planar experiment's).
#   python scripts/human.py                     # all 30 shapes, one obstacle each
#   python scripts/human.py shapes='[Sshape,WShape]' scene.radius=0.08
defaults:
  - human_schema
  - planner: tgo
  - scene: random
  - robot: planar3
  - weights: planar
  - _self_

seed: 1
device: cpu
dtype: float64
threads: 1
shapes: null             # LASA shape names, e.g. [Angle, CShape]; null = all 30
samples: 100             # points per demonstration, from the 1000 recorded
workspace_center: [0.7, 0.4]   # m
workspace_size: 0.6      # m, the longer side of each shape's bounding box
q_rest: [-0.3, 1.2, 1.0] # rad, the IK's start and rest posture
waypoints: 60
align_smooth: 3.0
cov_floor: 0.01
rerun: false
figures: true

scene:
  kind: random
  trials: 1              # one obstacle per shape, seeded by seed + the shape's index
  radius: 0.1
  phase_range: [0.25, 0.75]
  offset_max: 0.0        # on the demonstrations' mean path
  endpoint_clearance: 0.05

hydra:
  job:
    chdir: false
  run:
    dir: outputs/human/${now:%Y%m%d-%H%M%S}
