"""The ``tgo`` command's arguments: the parser of every subcommand and flag, and the flag types.

Example::

    args = build_parser().parse_args(["plan", "--robot", "panda", "--demos", "d.npz", "--out", "o"])
    args.command             # "plan": tgo.cli.main runs tgo.cli.COMMANDS[args.command](args)
"""

from __future__ import annotations

import argparse
import math

from tgo.cli.codes import EXIT_INPUT


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line and exit 2, as for every other bad input
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _joint_value(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected JOINT=VALUE, got {text!r}")
    return name, _finite(value)


def _joint_range(text: str) -> tuple[str, tuple[float, float]]:
    name, sep, value = text.partition("=")
    lo, comma, hi = value.partition(",")
    if not sep or not name or not comma:
        raise argparse.ArgumentTypeError(f"expected JOINT=LOWER,UPPER, got {text!r}")
    lo, hi = _finite(lo), _finite(hi)
    if lo > hi:
        raise argparse.ArgumentTypeError(f"expected LOWER <= UPPER, got {text!r}")
    return name, (lo, hi)


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v



def _robot_group(p) -> None:
    g = p.add_argument_group("robot")
    g.add_argument("--robot", required=True, help="built-in robot name (planar3, panda) or a URDF file")
    g.add_argument("--ee-link", help="URDF: end-effector link (default: the last link of the longest chain)")
    g.add_argument("--body-spheres", default="auto",
                   help="collision spheres: 'auto' (from the URDF's <collision> shapes) or a YAML file")
    g.add_argument("--fixed-joint", action="append", type=_joint_value, default=[], metavar="JOINT=VALUE",
                   help="URDF: freeze a joint at a value (repeatable), e.g. gripper fingers")
    _sphere_arguments(g)
    g.add_argument("--task-axes", type=int, nargs="+", help="URDF: world axes of the task space (planar robot: 0 1)")
    g.add_argument("--joint-limit", action="append", type=_joint_range, default=[], metavar="JOINT=LOWER,UPPER",
                   help="URDF: limits of a joint (rad or m; repeatable), for a joint the URDF gives none or to narrow them")
    _package_path_flag(g)


def _demonstrations_group(p, context: bool) -> None:
    g = p.add_argument_group("demonstrations")
    g.add_argument("--demos", required=True, nargs="+",
                   help="one .npz (tgo.Demonstrations.save, or plain arrays: one (M, N, D) array or one (T, D) array "
                        "per demonstration, FILE.npz:ARRAY to name it), one CSV per demonstration (time + joint "
                        "columns), or ROS bags (.bag, .db3, .mcap, ROS 2 bag folders) of sensor_msgs/JointState")
    g.add_argument("--topic", help="bags: the JointState topic (default: the bag's only one)")
    g.add_argument("--split-gap", type=_finite, metavar="SECONDS",
                   help="bags: a gap in time longer than this starts a new demonstration (default: one per bag)")
    g.add_argument("--trim-still", type=_finite, default=None, metavar="RAD",
                   help="bags: drop resting samples within this of the first/last sample, in every joint "
                        "(default 0.001)")
    if context:
        g.add_argument("--context", type=_finite, nargs="+", help="the task context to condition on (as many values as the demos')")
    g.add_argument("--align", choices=("dtw", "none"), default="dtw", help="time alignment of the demonstrations (default dtw)")
    g.add_argument("--smooth", type=_finite, default=0.0, help="Gaussian smoothing of the aligned demos, in samples (default 0)")
    g.add_argument("--bandwidth", type=_finite, default=0.1, help="kernel bandwidth h of the context weights (eq. 3)")
    g.add_argument("--cov-floor", type=_finite, default=0.01, help="covariance floor, a standard deviation in m")
    g.add_argument("--waypoints", type=int, default=64, help="trajectory waypoints N (default 64)")


def _obstacle_flags(g) -> None:
    g.add_argument("--voxel", type=_finite, default=0.02, help="voxel size (m) of the point-cloud spheres (default 0.02)")
    g.add_argument("--units", choices=("m", "cm", "mm"), default=None,
                   help="unit of the point clouds and the default of obstacle YAMLs (default m; without --units, a scene "
                        "whose nearest obstacle is over twice the robot's reach from its base is refused as a likely "
                        "unit mistake)")


def _planner_group(p) -> "argparse._ArgumentGroup":
    g = p.add_argument_group("planner")
    g.add_argument("--method", choices=("tgo", "chomp"), default=None, help="tgo (default) or the CHOMP baseline")
    g.add_argument("--config", metavar="FILE", help="YAML file of planner settings (tgo.PlannerConfig fields)")
    g.add_argument("--weights", type=_finite, nargs=4, metavar=("SMOOTH", "OBS", "DEMO", "MAN"), help="cost weights")
    g.add_argument("--cost-scale", choices=("raw", "normalized"), default=None,
                   help="how the weights meet the terms: raw (eq. 10 as written) or normalized (smoothness "
                        "relative to the demonstrations' mean, the demonstration term per task dimension)")
    g.add_argument("--iterations", type=int, help="iteration budget (default 200)")
    g.add_argument("--step", choices=("lm", "covariant"), default=None,
                   help="lm (Levenberg–Marquardt, default) or covariant (the paper's eq. 30)")
    g.add_argument("--compile", action=argparse.BooleanOptionalAction, default=None,
                   help="compile the optimizer's evaluation into one graph with torch.compile (the first plan "
                        "of a process pays the compile time; default off)")
    g.add_argument("--device", default="cpu", help="torch device to plan on: cpu (default), cuda, cuda:1, ...")
    g.add_argument("--threads", type=int, default=0,
                   help="torch intra-op threads on the CPU (default 0: torch's own choice; 1 is fastest for small robots)")
    return g


def _duration(text: str) -> float | str:
    if text.strip().lower() == "demos":
        return "demos"
    return _finite(text)


def _timing_group(p, duration: bool = True) -> None:
    from tgo.timing.limits import DEFAULT_ACCELERATION_PER_VELOCITY
    from tgo.timing.parameterize import DEFAULT_RATE

    g = p.add_argument_group("timing (time-optimal within the limits, TOPP-RA)")
    g.add_argument("--max-velocity", action="append", default=[], metavar="LIMIT",
                   help="velocity limits (rad/s, m/s), repeatable: JOINT=V for one joint, V for every joint, or SCALEx "
                        "(e.g. 0.5x) a scale of the URDF's <limit velocity> (the default)")
    g.add_argument("--max-acceleration", action="append", default=[], metavar="LIMIT",
                   help="acceleration limits (rad/s², m/s²), as --max-velocity; default "
                        f"{DEFAULT_ACCELERATION_PER_VELOCITY:g} x the velocity limit per s (URDFs carry none)")
    g.add_argument("--limits", metavar="FILE",
                   help="YAML of limits (velocity, velocity_scale, acceleration, acceleration_scale); the flags win")
    g.add_argument("--rate", type=_finite, default=DEFAULT_RATE,
                   help=f"samples per second of the written trajectory (default {DEFAULT_RATE:g})")
    if duration:
        g.add_argument("--duration", type=_duration, default=None, metavar="SECONDS|demos",
                       help="at least this long: the time-optimal motion slowed uniformly to it ('demos': the "
                            "demonstrations' mean duration; default: as fast as the limits allow)")


def _output_group(p, what: str) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--out", required=True, help=f"output folder (created; {what})")
    g.add_argument("--quiet", action="store_true", help="no progress bar or stage messages")
    g.add_argument("--debug", action="store_true", help="show the traceback of unexpected errors")


def build_parser() -> argparse.ArgumentParser:
    from tgo.core.package_data import __version__

    parser = _Parser(prog="tgo", description="Demonstration-guided trajectory optimization (Osa et al., RA-L 2017).")
    parser.add_argument("--version", action="version", version=f"tgo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("plan", help="plan a trajectory from demonstrations around obstacles",
                       description="Plan a trajectory from demonstrations around obstacles. Exit codes: 0 collision-free, "
                                   "1 planned but not collision-free, 2 bad input.")
    _robot_group(p)
    _demonstrations_group(p, context=True)
    g = p.add_argument_group("obstacles")
    g.add_argument("--point-cloud", action="append", default=[], metavar="FILE",
                   help="obstacle point cloud (.ply, .pcd, .xyz, .txt, .csv), repeatable")
    g.add_argument("--obstacles", action="append", default=[], metavar="FILE",
                   help="YAML file of obstacle primitives (spheres, boxes, cylinders), repeatable")
    _obstacle_flags(g)
    g = _planner_group(p)
    g.add_argument("--seeds", type=int, default=1,
                   help="initial trajectories optimized together (smooth perturbations of the first; the best "
                        "collision-free one is kept; default 1)")
    g.add_argument("--seed-scale", type=_finite, default=0.3, help="largest perturbation of a seed, rad (default 0.3)")
    g.add_argument("--random-seed", type=int, default=1, help="seed of the perturbations' random numbers (default 1)")
    g.add_argument("--start", type=_finite, nargs="+", help="start configuration (default: the conditional mean's)")
    g.add_argument("--goal", type=_finite, nargs="+", help="goal configuration (default: the conditional mean's)")
    _timing_group(p)
    _output_group(p, "existing files of the same names are replaced")

    tm = sub.add_parser("time", help="time a joint path within the robot's limits, check it as timed, write it for controllers",
                        description="Time a path of waypoints (a tgo plan trajectory.npz, or a CSV with a header of joint "
                                    "names, an optional time column ignored) from rest to rest within the velocity and "
                                    "acceleration limits, check the timed trajectory against the obstacles and the joint "
                                    "limits, and write trajectory.csv, trajectory.npz, the ROS bags (with rosbags) and "
                                    "metrics.json. Exit codes: 0 the timed trajectory is collision-free and within the "
                                    "limits, 1 written but it is not, 2 bad input.")
    tm.add_argument("path", help="waypoints: trajectory.npz (its 'waypoints', else 'q') or a CSV (time + joint columns)")
    _robot_group(tm)
    g = tm.add_argument_group("obstacles")
    g.add_argument("--point-cloud", action="append", default=[], metavar="FILE", help="obstacle point cloud, repeatable")
    g.add_argument("--obstacles", action="append", default=[], metavar="FILE", help="YAML file of obstacle primitives, repeatable")
    _obstacle_flags(g)
    _timing_group(tm)
    _output_group(tm, "existing files of the same names are replaced")

    t = sub.add_parser("tune", help="tune the planner's weights and margins from obstacle-avoiding demonstrations",
                       description="Tune the planner's cost weights and margins by CMA-ES (eq. 31) so that its plans "
                                   "imitate obstacle-avoiding demonstrations, each recorded in its own scene. Writes "
                                   "tuned.yaml (read by tgo plan --config), metrics.json, plans.npz, convergence.png, "
                                   "tuning.rrd and the checkpoint it resumes from. Exit codes: 0 tuned, 2 bad input.")
    _robot_group(t)
    _demonstrations_group(t, context=False)
    g = t.add_argument_group("avoiding demonstrations")
    g.add_argument("--avoiding", required=True, metavar="FILE",
                   help="YAML listing of the avoiding demonstrations, each with its scene, context and split (see README)")
    g.add_argument("--penetration-tolerance", type=_finite, default=None, metavar="M",
                   help="how far (m) an avoiding demonstration's body spheres may dip into its own scene (default 0.02)")
    _obstacle_flags(g)
    g = _planner_group(t)
    g = t.add_argument_group("search")
    g.add_argument("--search", metavar="FILE",
                   help="YAML file of the search: parameters with bounds and scale, fixed and held weights, popsize, "
                        "generations, seed, widen (see README; default: weights two decades around the planner's, "
                        "min_margin and margin_scale)")
    g.add_argument("--popsize", type=int, help="CMA-ES candidates per generation (default: CMA-ES's own, 4 + 3 ln k for k parameters; 8 for the default search)")
    g.add_argument("--generations", type=int, help="CMA-ES generations (default 20)")
    g.add_argument("--seed", type=int, help="seed of CMA-ES (>= 1, default 1)")
    g.add_argument("--widen", type=int, help="times the box may widen past a bound the best point ends on (default 2)")
    g.add_argument("--space", choices=("ee", "joint"), default="ee",
                   help="distance of eq. 31: end effector (m, default) or joints (rad)")
    g.add_argument("--collision-weight", type=_finite, default=1.0, metavar="W",
                   help="L added per metre of a plan's deepest penetration, so that tuned plans stay collision-free "
                        "(default 1; 0: eq. 31 as written)")
    g.add_argument("--folds", type=int, default=5,
                   help="k-fold cross-validation when the listing gives no split (default 5, at most one per demonstration)")
    g.add_argument("--no-heldout", action="store_true",
                   help="tune on every listed demonstration and evaluate on none (no split, no cross-validation)")
    g.add_argument("--grid", type=int, default=0, metavar="K",
                   help="also evaluate a grid of K values per searched parameter on the held-out demonstrations "
                        "(K^k settings; default 0: none)")
    g.add_argument("--max-problems", type=int, default=None, metavar="N",
                   help="plan at most N problems per planner call (default: as many as a quarter of the free memory holds)")
    _output_group(t, "its checkpoint.json is resumed from when it was written with the same inputs and settings")

    sp = sub.add_parser("spheres", help="fit body spheres to a URDF's collision geometry and write them as YAML and .rrd",
                        description="Fit compact body spheres to a URDF's collision meshes (and boxes; every shape with "
                                    "--sphere-fit all). Writes --out (the YAML that tgo plan --body-spheres reads) and, "
                                    "beside it, an .rrd of the spheres over the collision meshes.")
    sp.add_argument("urdf", help="a URDF file")
    sp.add_argument("--out", required=True, help="YAML file to write (the .rrd gets the same name with .rrd)")
    sp.add_argument("--fixed-joint", action="append", type=_joint_value, default=[], metavar="JOINT=VALUE",
                    help="freeze a joint at a value (repeatable), e.g. gripper fingers")
    _sphere_arguments(sp)
    _package_path_flag(sp)
    sp.add_argument("--json", action="store_true", help="print the fit's figures as JSON")
    sp.add_argument("--debug", action="store_true", help="show the traceback of unexpected errors")

    c = sub.add_parser("cache", help="the fitted body spheres kept on disk: where, how many; --clear removes them",
                       description="Fitted body spheres are kept per URDF content, mesh content and fit settings in "
                                   "$TGO_CACHE_DIR/spheres (else $XDG_CACHE_HOME/tgo/spheres, else ~/.cache/tgo/spheres), "
                                   "so the same robot is fitted once.")
    c.add_argument("--clear", action="store_true", help="remove every cached fit")
    c.add_argument("--json", action="store_true", help="print the summary as JSON")
    c.add_argument("--debug", action="store_true", help="show the traceback of unexpected errors")

    q = sub.add_parser("info", help="summarize a demonstrations, bag, scene, trajectory, URDF or .rrd file")
    q.add_argument("file", help="a .npz, .csv, .yaml, point cloud, .urdf, .rrd file or a ROS bag")
    q.add_argument("--json", action="store_true", help="print the summary as JSON")
    _package_path_flag(q)
    q.add_argument("--debug", action="store_true", help="show the traceback of unexpected errors")
    return parser


def _package_path_flag(group) -> None:
    group.add_argument("--package-path", action="append", default=[], metavar="DIR",
                       help="URDF: a folder for package:// mesh paths, the package itself or a folder holding packages "
                            "(repeatable; also searched: $ROS_PACKAGE_PATH, share/ of $AMENT_PREFIX_PATH)")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def _sphere_arguments(group) -> None:
    from tgo.robot.spheres.fit import DEFAULT_SPHERE_BUDGET

    group.add_argument("--sphere-budget", type=_positive_int, metavar="N",
                       help=f"URDF: at most N body spheres fitted to the collision meshes, shared among the links "
                            f"(default {DEFAULT_SPHERE_BUDGET})")
    group.add_argument("--no-sphere-cache", action="store_true",
                       help="URDF: fit the body spheres again instead of reading the fit kept on disk for the same URDF, "
                            "meshes and settings (the cache: $TGO_CACHE_DIR/spheres, else ~/.cache/tgo/spheres; "
                            "tgo cache --clear empties it)")
    group.add_argument("--sphere-fit", choices=("auto", "all", "none"), default=None,
                       help="URDF: links that get fitted spheres: auto (default: links with a mesh or box), all "
                            "(primitives too), none (meshes voxelized, boxes gridded)")


def sphere_options(args) -> dict | None:
    out = {k: v for k, v in (("budget", args.sphere_budget), ("fit", args.sphere_fit)) if v is not None}
    return out or None
