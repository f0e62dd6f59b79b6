# Fig. 3: one obstacle per trial at a random phase of the mean path.
kind: random
trials: 100
phase_range: [0.15, 0.85]
offset_max: 0.03          # m, offset drawn uniformly in a disc
radius: 0.1
endpoint_clearance: 0.05  # m, start and goal poses clear the obstacle by at least this
