# Benchmark: seeded random can positions and obstacle placements (mid and end layouts alternate).
kind: random
trials: 50
batch: 10                         # problems planned at once
can_low: [0.45, -0.10, 0.005]
can_high: [0.55, 0.10, 0.035]
endpoint_clearance: 0.03          # m, start and end poses clear every obstacle by this
can_cloud: null
obstacle_cloud: null
