# Fig. 2(b): the obstacle sits on the mean path where the demonstrations vary most.
kind: early
phase: 0.3
radius: 0.1
offset: [0.0, 0.0]
