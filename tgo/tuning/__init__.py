"""Tuning the planner from obstacle-avoiding demonstrations: the avoidance set, the objective, the search space, CMA-ES."""
