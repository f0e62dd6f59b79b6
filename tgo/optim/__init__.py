"""The optimizer: cost terms, the evaluation, the steps, the planner with its config and result, multi-start planning."""
