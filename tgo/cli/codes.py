"""Exit codes of the ``tgo`` command: 0 the plan is collision-free and within the joint limits,
1 a plan was made but is not, 2 bad input (one message, no traceback, no output files)."""

EXIT_OK, EXIT_COLLISION, EXIT_INPUT = 0, 1, 2
EXIT_INTERNAL = 3  # an unexpected error: a bug, reported as such
EXIT_INTERRUPTED = 130
