"""A timed trajectory in the files controllers and scripts read: ``trajectory.csv`` and
``trajectory.npz`` (time, q, q̇, q̈ at the trajectory's rate) and, where ``rosbags`` is installed,
a ``JointTrajectory`` in a ROS 1 and a ROS 2 bag (:mod:`tgo.timing.ros_trajectory`).

Example::

    written = write_timed(out, robot, timed, extra={"mean_q": mean_q})   # names of the files written
    t, q, qd, qdd = read_timed_csv(out / "trajectory.csv", robot.joint_names)
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from tgo.timing.parameterize import TimedTrajectory
from tgo.timing.ros_trajectory import BAG_NAMES, rosbags_available, write_trajectory_bags

__all__ = ["TIMED_FILES", "csv_header", "read_timed_csv", "write_timed"]

TIMED_FILES = ("trajectory.csv", "trajectory.npz")


def csv_header(joint_names: Sequence[str]) -> list[str]:
    """``time``, the joints, then ``<joint>.velocity`` and ``<joint>.acceleration`` of each."""
    return ["time", *joint_names, *(f"{n}.velocity" for n in joint_names), *(f"{n}.acceleration" for n in joint_names)]


def write_timed(folder: str | Path, robot, timed: TimedTrajectory, extra: Mapping[str, np.ndarray] | None = None,
                bags: bool | None = None) -> list[str]:
    """Write ``timed`` into ``folder``: the CSV, the NPZ (with ``extra`` arrays, the end effector
    along the samples, the waypoints and their times, and the limits) and, with ``bags`` (default:
    whenever rosbags is installed), the two bags. Returns the names written."""
    import torch

    folder = Path(folder)
    names = list(timed.joint_names)
    table = np.hstack([timed.time[:, None], timed.q, timed.qd, timed.qdd])
    np.savetxt(folder / "trajectory.csv", table, delimiter=",", header=",".join(csv_header(names)), comments="",
               fmt="%.17g")
    ee = robot.end_effector(torch.as_tensor(timed.q, dtype=robot.lower.dtype))[0].numpy()
    np.savez(folder / "trajectory.npz", time=timed.time, q=timed.q, qd=timed.qd, qdd=timed.qdd, ee=ee,
             joint_names=np.array(names), waypoints=timed.waypoints, waypoint_time=timed.waypoint_time,
             velocity_limit=timed.limits.velocity, acceleration_limit=timed.limits.acceleration,
             rate=np.array(timed.rate), **dict(extra or {}))
    written = list(TIMED_FILES)
    if bags if bags is not None else rosbags_available():
        write_trajectory_bags(folder, timed)
        written += list(BAG_NAMES.values())
    return written


def read_timed_csv(path: str | Path, joint_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(time (T,), q, qd, qdd (T, D))`` of a CSV that :func:`write_timed` wrote, the columns
    found by their names."""
    path = Path(path)
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    expected = csv_header(joint_names)
    missing = [c for c in expected if c not in header]
    if missing:
        raise ValueError(f"{path}: expected the columns {expected}, missing {missing}")
    col = {c: header.index(c) for c in expected}
    D = len(joint_names)
    pick = lambda cols: data[:, [col[c] for c in cols]]  # noqa: E731
    return (data[:, col["time"]], pick(expected[1:1 + D]), pick(expected[1 + D:1 + 2 * D]), pick(expected[1 + 2 * D:]))
