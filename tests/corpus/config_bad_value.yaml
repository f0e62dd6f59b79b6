step_size: -1.0
