"""The ``tgo`` command-line tool: plan with your own robot, demonstrations and obstacles.

::

    tgo plan --robot panda --demos tgo/data/panda_demos.npz --context 0.5 0.02 0.015 \\
             --point-cloud scene.ply --obstacles table.yaml --out runs/plan1
    tgo info runs/plan1/plan.rrd

``tgo plan`` reads and checks every input first (:mod:`tgo.inputs`), then aligns the
demonstrations (DTW), resamples them to ``--waypoints``, fits the distribution and conditions it
on ``--context``, plans from the conditional mean (or from ``--start``/``--goal``), times the plan
within the velocity and acceleration limits (:mod:`tgo.timing`) and checks it again as timed, and
writes ``trajectory.npz``, ``trajectory.csv`` (time, q, q̇, q̈ at ``--rate`` Hz), the ROS bags (with
rosbags), ``metrics.json`` and ``plan.rrd`` into ``--out``. ``tgo time`` times a path of waypoints
that any planner made. Outputs appear only when a plan was made: they are written to a staging folder first
and moved into ``--out`` at the end.

Exit codes: 0 the plan is collision-free and within the joint limits, as planned and as timed; 1 a
plan was made but it is not collision-free (or not within the limits), and the output says so; 2 bad input (one
message, no traceback, no output files); 130 interrupted.
"""

from __future__ import annotations

import sys
from typing import Sequence

from tgo.cli.arguments import build_parser
from tgo.cli.codes import EXIT_COLLISION, EXIT_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_OK
from tgo.cli.info import cmd_info
from tgo.cli.outputs import OUTPUT_FILES, plan_output_files
from tgo.cli.plan import cmd_plan
from tgo.cli.settings import NORMALIZED_WEIGHTS, planner_config
from tgo.cli.spheres import cmd_cache, cmd_spheres
from tgo.cli.timing import cmd_time
from tgo.cli.tune import cmd_tune

COMMANDS = {"plan": cmd_plan, "time": cmd_time, "tune": cmd_tune, "spheres": cmd_spheres, "cache": cmd_cache, "info": cmd_info}  # subcommand -> its function

__all__ = ["main", "build_parser", "COMMANDS", "planner_config", "NORMALIZED_WEIGHTS", "OUTPUT_FILES", "plan_output_files", "EXIT_OK", "EXIT_COLLISION",
           "EXIT_INPUT"]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tgo`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and argparse errors
        return int(exc.code or 0)
    from tgo.inputs import InputError

    try:
        return COMMANDS[args.command](args)
    except InputError as exc:
        message = " ".join(str(exc).split())  # one line, whatever the parsers put in it
        print(f"tgo {args.command}: error: {message}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"tgo {args.command}: interrupted; no output written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug, not bad input: say so, without a traceback unless asked
        if getattr(args, "debug", False):
            raise
        print(f"tgo {args.command}: internal error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback "
              "and please report it)", file=sys.stderr)
        return EXIT_INTERNAL
