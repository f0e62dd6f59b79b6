# Fig. 2(c): the obstacle sits on the mean path where the demonstrations vary least.
kind: late
phase: 0.8
radius: 0.1
offset: [0.0, 0.0]
