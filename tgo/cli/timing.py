"""Timing for the ``tgo`` command: the limits and rate flags, the timed trajectory and its checks
(shared by ``tgo plan`` and ``tgo time``), and ``tgo time`` itself, which times a path of
waypoints that any planner made.

Example::

    tgo time runs/plan1/trajectory.npz --robot panda --max-velocity 0.5x --rate 250 --out runs/plan1_slow
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from tgo.cli.codes import EXIT_COLLISION, EXIT_OK


def check_timing_args(args) -> None:
    """InputError for a rate or a duration that is not positive and finite."""
    from tgo.inputs import InputError

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise InputError(f"--rate: expected a positive number of samples per second, got {args.rate:g}")
    duration = getattr(args, "duration", None)
    if duration is not None and duration != "demos" and not duration > 0:
        raise InputError(f"--duration: expected a positive number of seconds or 'demos', got {duration:g}")


def limits_from_args(args, robot):
    from tgo import inputs

    return inputs.load_motion_limits(robot, args.max_velocity, args.max_acceleration, args.limits)


def min_duration(args, demos=None) -> float | None:
    """``--duration`` in s: a number, or the demonstrations' mean duration for ``demos`` (None
    where they carry no time stamps)."""
    duration = getattr(args, "duration", None)
    if duration != "demos":
        return duration
    stamps = None if demos is None else demos.metadata.get("durations_s")
    return float(np.mean(stamps)) if isinstance(stamps, list) and stamps else None


def time_and_check(robot, waypoints, scene, limits, rate: float, duration: float | None):
    """The timed trajectory of ``waypoints`` (N, D) and its checks against ``scene``."""
    from tgo.timing.parameterize import time_parameterize
    from tgo.timing.timed_check import check_timed

    timed = time_parameterize(waypoints, robot, limits, rate=rate, min_duration=duration)
    return timed, check_timed(robot, scene, timed)


def timing_metrics(timed, check) -> dict:
    return {**timed.summary(), "limits_used": timed.limits.summary(), "check": check.summary()}


def timing_line(timed, check) -> str:
    """What the timing came to, in one line (the first active limit named)."""
    pv, pa = timed.peak_fractions()
    j = int(np.argmax(np.maximum(pv, pa)))
    kind, peak = ("velocity", pv[j]) if pv[j] >= pa[j] else ("acceleration", pa[j])
    state = "within the limits" if check.within_velocity and check.within_acceleration else "OUTSIDE the limits"
    return (f"timed {timed.duration:.3f} s at {timed.rate:g} Hz (lower bound {timed.lower_bound:.3f} s: path length / "
            f"velocity limit), {state} ({timed.limits.describe()}), peak {peak * 100:.1f} % of '{timed.joint_names[j]}' "
            f"{kind} limit, {timed.active_fraction() * 100:.0f} % of the samples at a limit")


def move_outputs(stage: Path, out: Path, names) -> None:
    """Move the staged files and folders ``names`` into ``out``, replacing those of the same names."""
    out.mkdir(exist_ok=True)
    for name in names:
        target = out / name
        if target.is_dir():
            shutil.rmtree(target)
        (stage / name).replace(target)


def read_waypoints(path: Path, robot) -> np.ndarray:
    """(N, D) waypoints from a ``tgo plan`` trajectory.npz (``waypoints``, else ``q``) or a CSV of
    joint columns (named as the robot's joints; ``time`` and ``<joint>.velocity``/``.acceleration``
    columns ignored)."""
    from tgo.inputs import InputError
    from tgo.inputs.files import existing_file

    path = existing_file(path, "path")
    names = list(robot.joint_names)
    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as f:
            key = "waypoints" if "waypoints" in f.files else "q" if "q" in f.files else None
            if key is None:
                raise InputError(f"path: {path}: expected an array 'waypoints' or 'q', got {sorted(f.files)}")
            q = np.asarray(f[key], dtype=np.float64)
    elif path.suffix.lower() == ".csv":
        header = [h.strip() for h in path.read_text().splitlines()[0].split(",")]
        missing = [n for n in names if n not in header]
        if missing:
            raise InputError(f"path: {path}: expected a column per joint of robot '{robot.name}' {names}, missing {missing}")
        try:
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        except ValueError as exc:
            raise InputError(f"path: {path}: expected rows of numbers ({exc})") from None
        q = data[:, [header.index(n) for n in names]]
    else:
        raise InputError(f"path: {path}: expected a .npz or .csv file, got '{path.suffix}'")
    if q.ndim != 2 or q.shape[1] != len(names) or q.shape[0] < 2:
        raise InputError(f"path: {path}: expected waypoints (N >= 2, {len(names)}) for robot '{robot.name}', got {q.shape}")
    if not np.isfinite(q).all():
        raise InputError(f"path: {path}: the waypoints are not all finite")
    if np.abs(q - q[0]).max() == 0.0:
        raise InputError(f"path: {path}: every waypoint is the first one: there is no motion to time")
    return q


def cmd_time(args) -> int:
    from tgo import inputs
    from tgo.cli.settings import output_folder, robot_from_args

    check_timing_args(args)
    out = output_folder(args.out)
    robot = robot_from_args(args)
    limits = limits_from_args(args, robot)
    q = read_waypoints(Path(args.path), robot)
    import torch

    qt = torch.as_tensor(q)
    outside = ~robot.within_limits(qt, tol=1e-9)
    if bool(outside.any()):
        i = int(torch.nonzero(outside)[0])
        inputs.check_joint_limits(robot, qt[i], f"path: waypoint {i}")
    obstacles = inputs.load_obstacles(robot, args.point_cloud, args.obstacles, args.voxel, args.units or "m")
    for message in obstacles.warnings:
        print(f"tgo time: warning: {message}", file=sys.stderr)
    timed, check = time_and_check(robot, q, obstacles.scene, limits, args.rate, min_duration(args))
    from tgo.scene.collision_check import collision_check

    free, clearance = collision_check(robot, obstacles.scene, qt[None])  # the waypoints' linear interpolation
    metrics = {"path": str(args.path), "waypoints": int(len(q)), "robot": robot.name, "obstacles": obstacles.count,
               "waypoints_collision_free": bool(free[0]), "waypoints_min_clearance_m": float(clearance[0])
               if any(obstacles.count.values()) else None, "timing": timing_metrics(timed, check)}
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        from tgo.timing.export import write_timed

        written = write_timed(stage, robot, timed) + ["metrics.json"]
        (stage / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
        move_outputs(stage, out, written)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    print(f"tgo time: {timing_line(timed, check)}; wrote {', '.join(written)} to {out}")
    where = ", where the waypoints' linear interpolation is collision-free" if bool(free[0]) else ""
    for problem in check.problems():
        print(f"tgo time: {problem}{where if 'obstacle' in problem else ''}")
    return EXIT_OK if check.ok else EXIT_COLLISION
