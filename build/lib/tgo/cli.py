"""The ``tgo`` command-line tool: plan with your own robot, demonstrations and obstacles.

::

    tgo plan --robot panda --demos tgo/data/panda_demos.npz --context 0.5 0.02 0.015 \\
             --point-cloud scene.ply --obstacles table.yaml --out runs/plan1
    tgo info runs/plan1/plan.rrd

``tgo plan`` reads and checks every input first (:mod:`tgo.inputs`), then aligns the
demonstrations (DTW), resamples them to ``--waypoints``, fits the distribution and conditions it
on ``--context``, plans from the conditional mean (or from ``--start``/``--goal``) and writes
``trajectory.npz``, ``trajectory.csv`` (time-stamped), ``metrics.json`` and ``plan.rrd`` into
``--out``. Outputs appear only when a plan was made: they are written to a staging folder first
and moved into ``--out`` at the end.

Exit codes: 0 the plan is collision-free and within the joint limits; 1 a plan was made but it
is not collision-free (or not within the limits), and the output says so; 2 bad input (one
message, no traceback, no output files); 130 interrupted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

import numpy as np

EXIT_OK, EXIT_COLLISION, EXIT_INPUT = 0, 1, 2
OUTPUT_FILES = ("trajectory.npz", "trajectory.csv", "metrics.json", "plan.rrd")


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


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(prog="tgo", description="Demonstration-guided trajectory optimization (Osa et al., RA-L 2017).")
    parser.add_argument("--version", action="version", version=f"tgo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("plan", help="plan a trajectory from demonstrations around obstacles",
                       description="Plan a trajectory from demonstrations around obstacles. Exit codes: 0 collision-free, "
                                   "1 planned but not collision-free, 2 bad input.")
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
    g.add_argument("--context", type=_finite, nargs="+", help="the task context to condition on (as many values as the demos')")
    g.add_argument("--align", choices=("dtw", "none"), default="dtw", help="time alignment of the demonstrations (default dtw)")
    g.add_argument("--smooth", type=_finite, default=0.0, help="Gaussian smoothing of the aligned demos, in samples (default 0)")
    g.add_argument("--bandwidth", type=_finite, default=0.1, help="kernel bandwidth h of the context weights (eq. 3)")
    g.add_argument("--cov-floor", type=_finite, default=0.01, help="covariance floor, a standard deviation in m")
    g = p.add_argument_group("obstacles")
    g.add_argument("--point-cloud", action="append", default=[], metavar="FILE",
                   help="obstacle point cloud (.ply, .pcd, .xyz, .txt, .csv), repeatable")
    g.add_argument("--obstacles", action="append", default=[], metavar="FILE",
                   help="YAML file of obstacle primitives (spheres, boxes, cylinders), repeatable")
    g.add_argument("--voxel", type=_finite, default=0.02, help="voxel size (m) of the point-cloud spheres (default 0.02)")
    g.add_argument("--units", choices=("m", "cm", "mm"), default=None,
                   help="unit of the point clouds and the default of obstacle YAMLs (default m; without --units, a scene "
                        "whose nearest obstacle is over twice the robot's reach from its base is refused as a likely "
                        "unit mistake)")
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
    g.add_argument("--waypoints", type=int, default=64, help="trajectory waypoints N (default 64)")
    g.add_argument("--seeds", type=int, default=1,
                   help="initial trajectories optimized together (smooth perturbations of the first; the best "
                        "collision-free one is kept; default 1)")
    g.add_argument("--seed-scale", type=_finite, default=0.3, help="largest perturbation of a seed, rad (default 0.3)")
    g.add_argument("--random-seed", type=int, default=1, help="seed of the perturbations' random numbers (default 1)")
    g.add_argument("--start", type=_finite, nargs="+", help="start configuration (default: the conditional mean's)")
    g.add_argument("--goal", type=_finite, nargs="+", help="goal configuration (default: the conditional mean's)")
    g.add_argument("--duration", type=_finite, default=None,
                   help="duration (s) for the CSV time stamps (default: the demonstrations' mean duration, else 1)")
    g.add_argument("--device", default="cpu", help="torch device to plan on: cpu (default), cuda, cuda:1, ...")
    g = p.add_argument_group("output")
    g.add_argument("--out", required=True, help="output folder (created; existing files of the same names are replaced)")
    g.add_argument("--quiet", action="store_true", help="no progress bar or stage messages")
    g.add_argument("--debug", action="store_true", help="show the traceback of unexpected errors")
    p.set_defaults(func=cmd_plan)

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
    sp.set_defaults(func=cmd_spheres)

    q = sub.add_parser("info", help="summarize a demonstrations, bag, scene, trajectory, URDF or .rrd file")
    q.add_argument("file", help="a .npz, .csv, .yaml, point cloud, .urdf, .rrd file or a ROS bag")
    q.add_argument("--json", action="store_true", help="print the summary as JSON")
    _package_path_flag(q)
    q.add_argument("--debug", action="store_true", help="show the traceback of unexpected errors")
    q.set_defaults(func=cmd_info)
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
    from .spheres import DEFAULT_SPHERE_BUDGET

    group.add_argument("--sphere-budget", type=_positive_int, metavar="N",
                       help=f"URDF: at most N body spheres fitted to the collision meshes, shared among the links "
                            f"(default {DEFAULT_SPHERE_BUDGET})")
    group.add_argument("--sphere-fit", choices=("auto", "all", "none"), default=None,
                       help="URDF: links that get fitted spheres: auto (default: links with a mesh or box), all "
                            "(primitives too), none (meshes voxelized, boxes gridded)")


def _sphere_options(args) -> dict | None:
    out = {k: v for k, v in (("budget", args.sphere_budget), ("fit", args.sphere_fit)) if v is not None}
    return out or None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tgo`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and argparse errors
        return int(exc.code or 0)
    from .inputs import InputError

    try:
        return args.func(args)
    except InputError as exc:
        message = " ".join(str(exc).split())  # one line, whatever the parsers put in it
        print(f"tgo {args.command}: error: {message}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"tgo {args.command}: interrupted; no output written", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, not bad input: say so, without a traceback unless asked
        if getattr(args, "debug", False):
            raise
        print(f"tgo {args.command}: internal error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback "
              "and please report it)", file=sys.stderr)
        return 3


# ====================================================================== plan
# the weights of `tgo plan` where neither --config nor --weights sets them (with cost_scale:
# normalized, its default): a plan as smooth as the demonstrations' mean, one standard deviation
# from their mean, and the obstacle term in metres, on any robot
NORMALIZED_WEIGHTS = {"smooth": 1.0, "obs": 1000.0, "demo": 1.0, "man": 0.0}


def planner_config(args) -> "PlannerConfig":
    """PlannerConfig from ``--config`` (YAML, every key checked against the dataclass fields and
    their types; nothing is evaluated) and the command-line flags, which take precedence."""
    from .inputs import InputError, _yaml
    from .planner import PlannerConfig, Weights

    values: dict = {}
    if args.config:
        data = _yaml(Path(args.config), "planner config")
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise InputError(f"planner config: {args.config}: expected a mapping of PlannerConfig fields, got {type(data).__name__}")
        fields = {f.name: f for f in dataclasses.fields(PlannerConfig)}
        defaults = PlannerConfig()
        for key, value in data.items():
            if key not in fields:
                raise InputError(f"planner config: {args.config}: unknown setting '{key}', expected one of {sorted(fields)}")
            default = getattr(defaults, key)
            if key == "weights":
                if isinstance(value, dict):
                    unknown = sorted(set(value) - {"smooth", "obs", "demo", "man"})
                    if unknown:
                        raise InputError(f"planner config: {args.config}: weights: unknown term(s) {unknown}, "
                                         "expected smooth, obs, demo, man")
                    items = list(value.values())
                elif isinstance(value, list):
                    items = value
                else:
                    raise InputError(f"planner config: {args.config}: weights: expected a mapping or a list of 4 numbers")
                if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
                    raise InputError(f"planner config: {args.config}: weights: expected numbers, got {value!r}")
            elif isinstance(default, bool):
                if not isinstance(value, bool):
                    raise InputError(f"planner config: {args.config}: {key}: expected true or false, got {value!r}")
            elif isinstance(default, int):
                if not isinstance(value, int) or isinstance(value, bool):
                    raise InputError(f"planner config: {args.config}: {key}: expected an integer, got {value!r}")
            elif isinstance(default, float):
                if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
                    raise InputError(f"planner config: {args.config}: {key}: expected a finite number, got {value!r}")
            else:  # enums and strings
                if not isinstance(value, str):
                    raise InputError(f"planner config: {args.config}: {key}: expected a string, got {value!r}")
            values[key] = value
    if args.method is not None:
        values["method"] = args.method
    if args.iterations is not None:
        values["iterations"] = args.iterations
    if args.step is not None:
        values["step"] = args.step
    if args.compile is not None:
        values["compile"] = args.compile
    if args.weights is not None:
        values["weights"] = Weights.from_sequence(args.weights)
    if args.cost_scale is not None:
        values["cost_scale"] = args.cost_scale
    # the command's defaults are for a robot it has not seen: weights that carry over (see README)
    values.setdefault("cost_scale", "normalized")
    if str(values["cost_scale"]).lower() == "normalized":
        values.setdefault("weights", Weights(**NORMALIZED_WEIGHTS))
    try:
        return PlannerConfig(**values)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _log(args, message: str) -> None:
    if not args.quiet:
        print(f"tgo: {message}", file=sys.stderr)


def _endpoints(mean_q, robot, start, goal):
    """The conditional mean (1, N, D) shifted onto the given start and goal (either may be None),
    the offsets blended linearly in time (:func:`tgo.multistart.demo_base`)."""
    from .inputs import InputError
    from .multistart import demo_base

    ends = mean_q.clone()
    for name, value, row in (("start", start, 0), ("goal", goal, -1)):
        if value is not None:
            if len(value) != robot.dof:
                raise InputError(f"{name}: expected {robot.dof} joint values for robot '{robot.name}' {robot.joint_names}, got {len(value)}")
            ends[0, row] = ends.new_tensor(value)
    return demo_base(ends, mean_q)


def cmd_plan(args) -> int:
    import torch

    from . import inputs
    from .distribution import TrajectoryDistribution
    from .inputs import InputError
    from .multistart import plan_multistart
    from .planner import Planner

    t0 = time.perf_counter()
    warnings: list[str] = []
    if args.waypoints < 3:
        raise InputError(f"--waypoints: expected at least 3, got {args.waypoints}")
    if args.iterations is not None and args.iterations < 0:
        raise InputError(f"--iterations: expected >= 0, got {args.iterations}")
    if args.seeds < 1:
        raise InputError(f"--seeds: expected at least 1, got {args.seeds}")
    if args.seed_scale < 0:
        raise InputError(f"--seed-scale: expected >= 0 rad, got {args.seed_scale}")
    if args.smooth < 0:
        raise InputError(f"--smooth: expected >= 0 samples, got {args.smooth}")
    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration: expected a positive number of seconds, got {args.duration}")
    device = _device(args.device)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    existing = next(p for p in (out, *out.absolute().parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"--out: cannot write into {existing} (permission denied)")

    # ---------------------------------------------------------------- inputs (all checked before any output)
    robot = inputs.load_robot(args.robot, args.ee_link, args.body_spheres, dict(args.fixed_joint) or None, args.task_axes,
                              args.package_path, dict(args.joint_limit) or None, _sphere_options(args))
    inputs.require_joint_limits(robot)
    _log(args, f"robot '{robot.name}': {robot.dof} joints, {robot.num_body_points} body spheres, end effector "
               f"'{robot.end_effector_link}'")
    trim = inputs.DEFAULT_TRIM_STILL if args.trim_still is None else args.trim_still
    demos = inputs.load_demonstrations(args.demos, robot, args.topic, args.split_gap, trim)
    if "read_as" in demos.metadata:
        _log(args, demos.metadata["read_as"])
    context, w = inputs.parse_context(args.context, demos)
    warnings += w
    cfg = planner_config(args)
    obstacles = inputs.load_obstacles(robot, args.point_cloud, args.obstacles, args.voxel, args.units or "m")
    if args.units is None:
        inputs.check_obstacle_units(robot, obstacles, args.point_cloud, args.obstacles)
    warnings += obstacles.warnings
    for message in warnings:
        print(f"tgo plan: warning: {message}", file=sys.stderr)
    _log(args, f"{demos.num_demos} demonstrations ({min(demos.lengths)}-{max(demos.lengths)} samples), obstacles "
               f"{obstacles.count or 'none'}")
    lo, hi = robot.lower.numpy(), robot.upper.numpy()
    for q, name in zip(demos.trajectories, demos.names):
        if ((q < lo - 1e-6) | (q > hi + 1e-6)).any():
            j = int(np.flatnonzero(((q < lo - 1e-6) | (q > hi + 1e-6)).any(0))[0])
            message = (f"demonstration '{name}' leaves the limits of joint '{robot.joint_names[j]}' "
                       f"[{lo[j]:.4g}, {hi[j]:.4g}]; the plan is kept within them")
            print(f"tgo plan: warning: {message}", file=sys.stderr)
            warnings.append(message)

    # ---------------------------------------------------------------- the guide distribution
    _log(args, "aligning the demonstrations (DTW)" if args.align == "dtw" else "resampling the demonstrations")
    aligned = demos.align() if args.align == "dtw" else demos
    if args.smooth > 0:
        aligned = aligned.smooth(args.smooth)
    aligned = aligned.resample(args.waypoints)
    try:
        dist = TrajectoryDistribution(robot, aligned, bandwidth=args.bandwidth, cov_floor=args.cov_floor)
        cond = dist.condition(None if context is None else context[None])
    except ValueError as exc:
        raise InputError(str(exc)) from None
    init = _endpoints(cond.mean_q, robot, args.start, args.goal)
    for name, q in (("start", init[0, 0]), ("goal", init[0, -1])):
        src = "given" if getattr(args, name) is not None else "of the conditional mean"
        inputs.check_joint_limits(robot, q, f"{name} configuration ({src})")
        hits = inputs.collisions(robot, obstacles, q)
        if hits:
            raise InputError(f"{name} configuration ({src}) is in collision: " + "; ".join(hits))

    # ---------------------------------------------------------------- plan
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        # one tick per pass of the optimizer (an LM trial or a covariant iteration)
        bar = tqdm(desc=f"tgo plan ({cfg.method.value}, {cfg.step.value})", unit="pass", file=sys.stderr, leave=False)

    def progress(it, cost, active):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{float(cost.min()):.4g}")

    t_plan = time.perf_counter()
    try:
        planner = Planner(robot, cfg)
        on = dict(init=init.to(device), scene=obstacles.scene.to(device=device), guide=cond.to(device=device))
        if args.seeds == 1:
            result = planner.plan(on["init"], on["scene"], on["guide"], callback=progress)
        else:
            ms = plan_multistart(planner, on["init"], on["scene"], on["guide"], seeds=args.seeds, scale=args.seed_scale,
                                 generator=torch.Generator(device=device).manual_seed(args.random_seed), callback=progress)
            best = int(ms.best_seed[0])
            result = ms.all[ms.index(0, best)]
            result.initial = on["init"]  # the problem's initial trajectory (seed 0), not the perturbed seed
            seeds = _seed_report(ms, best)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    plan_s = time.perf_counter() - t_plan
    result = _on_cpu(result)

    # ---------------------------------------------------------------- outputs (staged, then moved)
    duration = args.duration
    if duration is None:
        stamps = demos.metadata.get("durations_s")
        duration = float(np.mean(stamps)) if isinstance(stamps, list) and stamps else 1.0
    if args.seeds == 1:
        seeds = _seed_report(None, 0, result)
    metrics = _metrics(args, robot, demos, context, obstacles, cfg, result, cond, warnings, plan_s, time.perf_counter() - t0, duration)
    metrics["seeds"].update(seeds)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        _write_outputs(stage, robot, demos, aligned, cond, obstacles, result, metrics, duration)
        out.mkdir(exist_ok=True)
        for name in OUTPUT_FILES:
            (stage / name).replace(out / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)

    ok = bool(result.collision_free[0]) and bool(result.within_limits[0])
    status = "collision-free" if ok else ("NOT collision-free" if not bool(result.collision_free[0]) else "outside the joint limits")
    clearance = metrics["min_clearance_m"]
    gap = "no obstacles" if clearance is None else f"min clearance {clearance * 1000:.1f} mm"
    ended = result.status_names[0]
    how = {"converged": "converged in", "stalled": "stalled after", "max_iterations": "stopped at the cap of",
           "backed_off": "backed off after"}[ended]
    print(f"tgo plan: {status}: {gap}, {how} {int(result.iterations[0])} iterations ({int(result.evaluations[0])} "
          f"evaluations), {plan_s:.2f} s; wrote {', '.join(OUTPUT_FILES)} to {out}")
    if args.seeds > 1:
        rows = "; ".join(f"{r['seed']}: {r['status']}, cost {r['cost']:.6g}, "
                         f"{'collision-free' if r['collision_free'] else 'in collision'}"
                         + ("" if r["within_limits"] else ", outside the limits") for r in seeds["per_seed"])
        print(f"tgo plan: seed {seeds['kept']} of {args.seeds} kept ({seeds['rule']}); seeds {rows}")
    if not bool(result.collision_free[0]) and args.seeds == 1:
        print(f"tgo plan: hint: the plan ended ({ended}) in collision, in a local minimum of the cost or on its way to "
              "one; --seeds 4 starts from several initial trajectories and keeps the best collision-free one",
              file=sys.stderr)
    if bool(result.backed_off[0]):
        print("tgo plan: warning: the optimization met a NaN/inf cost and backed off its step; the trajectory is the "
              "best finite one reached", file=sys.stderr)
    return EXIT_OK if ok else EXIT_COLLISION


def _seed_report(ms, best: int, result=None) -> dict:
    """Which seed was kept, why, and every seed's status, final cost and checks (for metrics.json
    and stdout). ``ms`` a MultiStartResult of one problem, or None with the single ``result``."""
    res = result if ms is None else ms.all
    rows = range(1) if ms is None else [ms.index(0, s) for s in range(ms.seeds)]
    per_seed = [{"seed": s, "status": res.status_names[r], "cost": float(res.cost[r, -1]),
                 "iterations": int(res.iterations[r]), "collision_free": bool(res.collision_free[r]),
                 "within_limits": bool(res.within_limits[r])} for s, r in enumerate(rows)]
    feasible = ms is None or bool(ms.feasible[0])
    rule = ("the lowest final cost among the collision-free seeds within the limits" if feasible
            else "no seed is collision-free within the limits: the lowest final cost")
    return {"kept": int(best), "rule": rule, "per_seed": per_seed}


def _device(name: str):
    import torch

    from .inputs import InputError

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise InputError(f"--device: '{name}' is not a torch device (cpu, cuda, cuda:0, ...)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"--device: '{name}' requested, but CUDA is not available to this torch build "
                         f"({torch.__version__})")
    if device.type not in ("cpu", "cuda"):
        raise InputError(f"--device: expected cpu or cuda, got '{name}'")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise InputError(f"--device: '{name}' requested, but only {torch.cuda.device_count()} CUDA device(s) exist")
    return device


def _on_cpu(result):
    """A PlanResult with every tensor moved to the CPU (for the output files)."""
    moved = {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if hasattr(v, "cpu"):
            v = v.cpu()
        elif isinstance(v, dict):
            v = {k: t.cpu() for k, t in v.items()}
        moved[f.name] = v
    return type(result)(**moved)


def _metrics(args, robot, demos, context, obstacles, cfg, result, cond, warnings, plan_s, total_s, duration) -> dict:
    import torch

    from .metrics import smoothness

    traj = result.trajectory
    ee, _ = robot.end_effector(traj[0])
    dev = (ee - cond.mean_ee[0]).norm(dim=-1)
    return {
        "collision_free": bool(result.collision_free[0]),
        "within_limits": bool(result.within_limits[0]),
        "min_clearance_m": None if not any(v for v in obstacles.count.values()) else float(result.min_clearance[0]),
        "backed_off": bool(result.backed_off[0]),
        "status": result.status_names[0],
        "converged": bool(result.converged[0]),
        "iterations": int(result.iterations[0]),
        "evaluations": int(result.evaluations[0]),
        "cost_initial": float(result.cost[0, 0]),
        "cost_final": float(result.cost[0, -1]),
        "costs_final": {k: float(v[0, -1]) for k, v in result.costs.items()},
        "smoothness": float(smoothness(traj)[0]),
        "ee_deviation_from_mean_m": {"max": float(dev.max()), "mean": float(dev.mean()),
                                     **{f"mean_{part}_third": float(d.mean()) for part, d in
                                        zip(("first", "middle", "last"), torch.tensor_split(dev, 3))}},
        "plan_time_s": plan_s,
        "total_time_s": total_s,
        "duration_s": duration,
        "robot": {"name": robot.name, "dof": robot.dof, "joint_names": robot.joint_names,
                  "end_effector": robot.end_effector_link, "body_spheres": robot.num_body_points},
        "demonstrations": {"count": demos.num_demos, "lengths": list(demos.lengths), "names": list(demos.names),
                           "context_dim": demos.context_dim, "align": args.align},
        "context": None if context is None else context.tolist(),
        "obstacles": obstacles.count,
        "device": args.device,
        "seeds": {"count": args.seeds, "scale_rad": args.seed_scale, "random_seed": args.random_seed},
        "planner": {"method": cfg.method.value, "waypoints": int(traj.shape[1]), "iterations_budget": cfg.iterations,
                    "weights": dataclasses.asdict(cfg.weights), "cost_scale": cfg.cost_scale.value, "gradient": cfg.gradient.value, "step": cfg.step.value,
                    "tolerance": cfg.tolerance, "gradient_tolerance": cfg.gradient_tolerance},
        "warnings": warnings,
    }


def _write_outputs(folder: Path, robot, demos, aligned, cond, obstacles, result, metrics, duration) -> None:
    from .recording import COLORS, Recording

    q = result.trajectory[0].numpy()
    N = q.shape[0]
    t = np.linspace(0.0, duration, N)
    ee = robot.end_effector(result.trajectory[0])[0].numpy()
    np.savez(folder / "trajectory.npz", time=t, q=q, ee=ee, joint_names=np.array(robot.joint_names),
             mean_q=cond.mean_q[0].numpy(), initial=result.initial[0].numpy(),
             collision_free=np.array(bool(result.collision_free[0])))
    header = "time," + ",".join(robot.joint_names)
    np.savetxt(folder / "trajectory.csv", np.hstack([t[:, None], q]), delimiter=",", header=header, comments="", fmt="%.10g")
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    with Recording(folder / "plan.rrd", application_id="tgo_plan", recording_name=f"tgo plan ({robot.name})") as rec:
        demo_ee = robot.end_effector(aligned.as_tensor())[0]
        rec.log_demonstrations(demo_ee)
        rec.log_distribution(cond.mean_ee[0], cond.cov_ee[0], n_sigma=2.0)
        for i, pts in enumerate(obstacles.clouds):
            rec.log_points(pts, f"world/pointcloud/{i}", color=COLORS["points"], radii=0.002)
        rec.log_scene(obstacles.scene)
        rec.log_path("initial", robot.end_effector(result.initial[0])[0])
        name = metrics["planner"]["method"]
        rec.log_plan(name, robot, result, final_entity=f"world/paths/{name}")


# ====================================================================== spheres
def cmd_spheres(args) -> int:
    import torch

    from . import inputs
    from .spheres import link_geometry, record_fit

    robot = inputs.load_robot(args.urdf, None, "auto", dict(args.fixed_joint) or None, None, args.package_path,
                              None, _sphere_options(args))
    if robot.sphere_fit is None:
        raise inputs.InputError(f"body spheres: {args.urdf}: the URDF has no <collision> shapes to fit spheres to")
    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise inputs.InputError(f"body spheres: --out {out}: expected a .yaml file")
    robot.sphere_fit.write_yaml(out)
    lo, hi = robot.limits(torch.zeros(1, dtype=torch.float64))
    q = torch.zeros(robot.dof, dtype=torch.float64).clamp(lo, hi)
    frames = {k: v.numpy() for k, v in robot.link_frames(q).items()}
    record_fit(robot.sphere_fit, link_geometry(robot._urdf, base_dir=Path(args.urdf).parent, package_dirs=args.package_path), frames, out.with_suffix(".rrd"))
    summary = {"file": str(out), "recording": str(out.with_suffix(".rrd")), **robot.sphere_fit.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)
    return EXIT_OK


# ====================================================================== info
def cmd_info(args) -> int:
    from .inputs import InputError

    from .inputs import npz_array_name

    path, array = npz_array_name(Path(args.file))
    if not path.is_file() and not (path / "metadata.yaml").is_file():
        raise InputError(f"{path}: file not found")
    suffix = path.suffix.lower()
    from .pointcloud import POINT_CLOUD_SUFFIXES

    from .bags import bag_info, is_bag

    if is_bag(path):
        try:
            summary = bag_info(path)
        except ValueError as exc:
            raise InputError(str(exc)) from None
    elif suffix == ".npz":
        summary = _info_npz(path, array)
    elif suffix == ".rrd":
        summary = _info_rrd(path)
    elif suffix in (".yaml", ".yml"):
        summary = _info_yaml(path)
    elif suffix == ".urdf":
        summary = _info_urdf(path, args.package_path)
    elif suffix == ".csv" and _looks_like_demo_csv(path):
        summary = _info_csv(path)
    elif suffix in POINT_CLOUD_SUFFIXES:
        summary = _info_cloud(path)
    else:
        raise InputError(f"{path}: unsupported file type '{suffix}', expected .npz, .csv, .yaml, .urdf, .rrd, a point cloud or a ROS bag")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)
    return EXIT_OK


def _print_summary(summary: dict, indent: str = "") -> None:
    for k, v in summary.items():
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            _print_summary(v, indent + "  ")
        elif isinstance(v, list) and len(v) > 12:
            print(f"{indent}{k}: {v[:12]} ... ({len(v)} in all)")
        else:
            print(f"{indent}{k}: {v}")


def _read_npz_safely(path: Path) -> dict:
    from .demos import read_npz
    from .inputs import InputError

    try:
        return read_npz(path, "npz")
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _info_npz(path: Path, array: str | None = None) -> dict:
    from .demos import Demonstrations
    from .inputs import InputError

    data = _read_npz_safely(path)
    if array is not None:
        return _info_plain_npz(path, data, array)
    if any(k in data for k in ("meta", "names", "metadata_json")):
        try:
            d = Demonstrations.load(path)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        return {"file": str(path), "kind": "demonstrations", "count": d.num_demos, "dof": d.dof,
                "lengths": list(d.lengths), "names": list(d.names), "context_dim": d.context_dim,
                "context_range": None if d.contexts is None else [[float(a), float(b)] for a, b in zip(d.contexts.min(0), d.contexts.max(0))],
                "metadata_keys": sorted(d.metadata)}
    if {"time", "q"} <= set(data):
        q, t = data["q"], data["time"]
        out = {"file": str(path), "kind": "tgo plan trajectory", "waypoints": int(q.shape[0]), "dof": int(q.shape[1]),
               "duration_s": float(t[-1] - t[0])}
        if "joint_names" in data:
            out["joint_names"] = [str(n) for n in data["joint_names"]]
        if "collision_free" in data:
            out["collision_free"] = bool(data["collision_free"])
        return out
    candidates = [v for k, v in data.items() if k != "contexts"]
    looks_like_demos = len(candidates) == 1 or all(v.ndim in (2, 3) and v.dtype.kind in "fiu" for v in candidates)
    if not candidates or not looks_like_demos:  # other arrays: listed, not checked as demonstrations
        return {"file": str(path), "kind": "npz arrays", "arrays": {k: f"{v.dtype} {list(v.shape)}" for k, v in data.items()}}
    return _info_plain_npz(path, data, None)


def _info_plain_npz(path: Path, data: dict, array: str | None) -> dict:
    from .inputs import plain_npz_demonstrations

    d, read_as = plain_npz_demonstrations(path, data, array)
    return {"file": str(path), "kind": "demonstrations (plain arrays)", "read_as": read_as, "count": d.num_demos,
            "dof": d.dof, "lengths": list(d.lengths), "context_dim": d.context_dim,
            "arrays": {k: f"{v.dtype} {list(v.shape)}" for k, v in data.items()}}


def _info_rrd(path: Path) -> dict:
    from .inputs import InputError
    from .recording import read_recording

    try:
        info = read_recording(path)
    except Exception as exc:  # rerun raises its own error types for damaged files
        raise InputError(f"{path}: not a readable Rerun recording ({type(exc).__name__}: {exc})") from None
    return {"file": str(path), "kind": "rerun recording", **info}


def _info_yaml(path: Path) -> dict:
    import torch

    from .inputs import InputError, _load_primitives, _yaml

    data = _yaml(path, "yaml")
    if isinstance(data, dict) and any(k in data for k in ("spheres", "boxes", "cylinders", "cuboid", "cylinder")):
        P = 3
        for key in ("spheres", "boxes"):
            items = data.get(key)
            if isinstance(items, list) and items and isinstance(items[0], dict) and isinstance(items[0].get("center"), list):
                P = len(items[0]["center"])
                break
        parts, labels, scale = _load_primitives(path, P, None)
        from .scene import Scene

        scene = Scene.merge(parts)
        centres = torch.cat([p["centers"][0] for p in scene.primitives.values() if p["centers"].numel()], 0)
        return {"file": str(path), "kind": "obstacle primitives", "dim": P, "count": {k: len(v) for k, v in labels.items()},
                "names": [n for v in labels.values() for n in v],
                "centre_bounds_m": [centres.min(0).values.tolist(), centres.max(0).values.tolist()]}
    if isinstance(data, dict):
        return {"file": str(path), "kind": "yaml", "keys": sorted(map(str, data))}
    raise InputError(f"{path}: expected a YAML mapping, got {type(data).__name__}")


def _info_urdf(path: Path, package_dirs: Sequence[str] = (), fit: bool = True) -> dict:
    """The robot's kinematics and collision geometry, and the body spheres fitted to its meshes
    and boxes with their coverage and overshoot figures (``fit``)."""
    from .inputs import InputError, load_robot
    from .robot import collision_shapes, _resolve_mesh

    robot = load_robot(path, body_spheres="none", package_dirs=package_dirs)
    shapes = collision_shapes(robot._urdf)
    missing = []
    for sh in shapes:
        if sh.kind == "mesh":
            try:
                _resolve_mesh(sh.params["filename"], path.parent, list(package_dirs))
            except ValueError as exc:
                missing.append(str(exc))
    if missing:
        raise InputError(f"robot URDF: {path}: {missing[0]}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    kinds: dict[str, int] = {}
    for sh in shapes:
        kinds[sh.kind] = kinds.get(sh.kind, 0) + 1
    limit = lambda v: [None if math.isnan(x) else x for x in v.tolist()]  # JSON has no NaN: null = no limit
    tree = robot._tree
    mimic = {tree.frame_names[int(f)]: robot.joint_names[int(j)]
             for f, j in zip(tree.motion_frame_idx[robot.dof:], tree.motion_joint[robot.dof:])}
    out = {"file": str(path), "kind": "robot URDF", "name": robot.name, "dof": robot.dof, "joints": robot.joint_names,
           "lower": limit(robot.lower), "upper": limit(robot.upper), "links": robot.link_names,
           "base": f"root link '{tree.frame_names[0]}', fixed in the world (tgo plans the joints with the base fixed)",
           "default_end_effector": robot.end_effector_link, "reach_m": round(robot.reach(), 4),
           "collision_shapes": kinds or "none (the end effector alone is checked for collisions)"}
    if mimic:
        out["mimic_links"] = {link: f"follows joint '{leader}'" for link, leader in mimic.items()}
    notes = list(robot.notes)
    if robot.unlimited_joints:
        out["joints_without_limits"] = robot.unlimited_joints
        notes.append("tgo plan needs limits for these joints: --joint-limit JOINT=LOWER,UPPER or --fixed-joint JOINT=VALUE")
    if notes:
        out["notes"] = notes
    if fit and any(sh.kind in ("mesh", "box") for sh in shapes):  # the body spheres tgo plan would fit
        from .spheres import fit_urdf

        try:
            out["sphere_fit"] = fit_urdf(robot._urdf, base_dir=path.parent, package_dirs=list(package_dirs)).summary()
        except ValueError as exc:  # e.g. every shape on the base: tgo plan needs --body-spheres
            out.setdefault("notes", []).append(f"no body spheres: {exc}")
    return out


def _looks_like_demo_csv(path: Path) -> bool:
    try:
        first = path.read_text().splitlines()[0].lower()
    except (OSError, UnicodeDecodeError, IndexError):
        return False
    return any(c.strip() in ("time", "t") for c in first.split(","))


def _info_csv(path: Path) -> dict:
    from .inputs import InputError

    lines = [l for l in path.read_text().splitlines() if l.strip() and not l.lstrip().startswith("#")]
    header = [h.strip() for h in lines[0].split(",")]
    try:
        values = np.array([[float(c) for c in l.split(",")] for l in lines[1:]])
    except ValueError as exc:
        raise InputError(f"{path}: not a numeric CSV after the header ({exc})") from None
    if values.ndim != 2 or values.shape[1] != len(header):
        raise InputError(f"{path}: rows do not match the header's {len(header)} columns")
    t = values[:, [h.lower() for h in header].index("time" if "time" in [h.lower() for h in header] else "t")]
    return {"file": str(path), "kind": "demonstration CSV", "columns": header, "samples": int(len(values)),
            "time_span_s": [float(t[0]), float(t[-1])]}


def _info_cloud(path: Path) -> dict:
    from .inputs import InputError, millimetre_warning
    from .pointcloud import load_point_cloud, voxel_spheres

    try:
        pts = load_point_cloud(path)
    except Exception as exc:
        raise InputError(f"point cloud: {path}: cannot read it ({type(exc).__name__}: {exc})") from None
    if len(pts) == 0:
        raise InputError(f"point cloud: {path}: the file holds no (finite) points")
    warning = millimetre_warning(pts, f"point cloud {path}", "use tgo plan --units mm")
    out = {"file": str(path), "kind": "point cloud", "points": int(len(pts)), "bounds": [pts.min(0).tolist(), pts.max(0).tolist()],
           "voxel_spheres_at_2cm": None if warning else int(len(voxel_spheres(pts, 0.02)[1]))}
    if warning:
        out["warning"] = warning
    return out


if __name__ == "__main__":
    sys.exit(main())
