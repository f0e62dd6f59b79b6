"""Reading and checking users' own inputs: robots, demonstrations, contexts and obstacles.

Everything that enters tgo from a file goes through here (the ``tgo`` command-line tool uses
nothing else). Every problem is raised as :class:`InputError`, a ``ValueError`` with one message
that names the file, the item and what was expected; nothing is unpickled and no value is
evaluated. Warnings that do not stop a plan (a point cloud that looks like millimetres, a
context outside the demonstrated range) are returned as strings for the caller to show.

The robot checks live in :mod:`tgo.inputs.robots`, the demonstration files (CSV, ``.npz``, ROS
bags) in :mod:`tgo.inputs.demonstrations`, the obstacle files (point clouds, YAML primitives) in
:mod:`tgo.inputs.obstacles`.

Example::

    import tgo
    from tgo import inputs
    robot = inputs.load_robot("panda")
    demos = inputs.load_demonstrations([tgo.data_path("panda_demos.npz")], robot)
    obstacles = inputs.load_obstacles(robot, point_clouds=["cloud.ply"], primitives=["table.yaml"])
    for hit in inputs.collisions(robot, obstacles, q_start):        # (D,) joint values
        print(hit)        # "body sphere 3 on link 'panda_link4' and box 'table' (penetration 0.012 m)"
"""

from tgo.inputs.avoiding import AvoidingDemonstration, load_avoiding
from tgo.inputs.demonstrations import (
    DEFAULT_TRIM_STILL,
    duplicate_demonstrations,
    load_demonstrations,
    npz_array_name,
    parse_context,
    plain_npz_demonstrations,
)
from tgo.inputs.files import InputError, read_yaml
from tgo.inputs.motion import load_motion_limits
from tgo.inputs.obstacles import UNITS, ObstacleSet, check_obstacle_units, collisions, load_obstacles, millimetre_warning
from tgo.inputs.robots import check_joint_limits, load_robot, require_joint_limits

__all__ = [
    "InputError",
    "ObstacleSet",
    "load_robot",
    "load_demonstrations",
    "plain_npz_demonstrations",
    "duplicate_demonstrations",
    "parse_context",
    "load_obstacles",
    "collisions",
    "check_joint_limits",
    "require_joint_limits",
    "check_obstacle_units",
    "UNITS",
    "DEFAULT_TRIM_STILL",
    "npz_array_name",
    "millimetre_warning",
    "read_yaml",
    "AvoidingDemonstration",
    "load_avoiding",
    "load_motion_limits",
]
