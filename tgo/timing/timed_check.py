"""The checks of a timed trajectory, run on the trajectory as timed and not only on its waypoints:
body-sphere clearance and joint position limits on a dense grid in time (the spline between the
waypoints passes through configurations that the waypoints' linear interpolation does not), and
the velocities and accelerations of the written samples against their limits.

Example::

    check = check_timed(robot, scene, timed)
    check.collision_free, check.min_clearance         # bool, m
    check.first_contact                               # None, or (time s, link, clearance m)
    check.within_limits, check.first_limit_violation  # bool; None, or (time s, joint, value, bound)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from tgo.scene.clearance import configuration_clearance
from tgo.scene.collision_check import CHECK_CONFIGURATIONS
from tgo.timing.parameterize import TimedTrajectory

__all__ = ["TimedCheck", "check_timed", "LIMIT_TOLERANCE"]

LIMIT_TOLERANCE = 1e-9  # relative, on the velocity and acceleration limits


@dataclasses.dataclass(frozen=True)
class TimedCheck:
    """What :func:`check_timed` found: the dense-in-time clearance and position limits, and the
    samples' velocities and accelerations; ``first_*`` say when and where a check first fails."""

    collision_free: bool
    min_clearance: float  # m (inf without obstacles)
    first_contact: tuple[float, str, float] | None  # (time s, link, clearance m)
    within_limits: bool  # positions, on the dense grid
    first_limit_violation: tuple[float, str, float, float] | None  # (time s, joint, value, bound)
    within_velocity: bool
    within_acceleration: bool
    check_times: int  # configurations checked

    @property
    def ok(self) -> bool:
        return self.collision_free and self.within_limits and self.within_velocity and self.within_acceleration

    def problems(self) -> list[str]:
        """One sentence per failed check, naming the time and the link or joint."""
        out = []
        if self.first_contact is not None:
            t, link, c = self.first_contact
            out.append(f"the timed trajectory first touches an obstacle at t = {t:.3f} s (link '{link}', clearance "
                       f"{c * 1000:.1f} mm; min clearance {self.min_clearance * 1000:.1f} mm)")
        if self.first_limit_violation is not None:
            t, joint, value, bound = self.first_limit_violation
            out.append(f"the timed trajectory leaves the position limits at t = {t:.3f} s (joint '{joint}' at "
                       f"{value:.6g}, limit {bound:.6g})")
        if not self.within_velocity:
            out.append("a sample's velocity exceeds its limit")
        if not self.within_acceleration:
            out.append("a sample's acceleration exceeds its limit")
        return out

    def summary(self) -> dict:
        return {"collision_free": self.collision_free,
                "min_clearance_m": None if math.isinf(self.min_clearance) else self.min_clearance,
                "first_contact": None if self.first_contact is None else
                dict(zip(("time_s", "link", "clearance_m"), self.first_contact)),
                "within_limits": self.within_limits,
                "first_limit_violation": None if self.first_limit_violation is None else
                dict(zip(("time_s", "joint", "value", "limit"), self.first_limit_violation)),
                "within_velocity_limits": self.within_velocity,
                "within_acceleration_limits": self.within_acceleration,
                "configurations_checked": self.check_times}


def check_times(timed: TimedTrajectory, resolution: int = 10) -> np.ndarray:
    """The samples' times and uniform times from 0 to the duration spaced at most a
    ``resolution``-th of the shortest time between two waypoints, sorted."""
    gap = float(np.diff(timed.waypoint_time).min())
    fine = np.linspace(0.0, timed.duration, max(2, math.ceil(timed.duration * resolution / gap) + 1)) if gap > 0 else []
    return np.union1d(timed.time, fine)


def check_timed(robot, scene, timed: TimedTrajectory, resolution: int = 10) -> TimedCheck:
    """Check ``timed`` against ``scene`` (one problem) and the robot's joint limits on
    :func:`check_times`, and its samples against ``timed.limits``."""
    t = check_times(timed, resolution)
    q = torch.as_tensor(timed.at(t)[0], dtype=robot.lower.dtype)
    clearance = torch.full((len(t),), math.inf, dtype=q.dtype)
    nearest = torch.zeros(len(t), dtype=torch.long)
    if scene is not None:
        scene = scene.to(device="cpu", dtype=q.dtype)  # one trajectory: the check runs where the samples are
        with torch.no_grad():
            parts = [configuration_clearance(robot, scene, c[None])[0].min(-1)
                     for c in torch.split(q, CHECK_CONFIGURATIONS)]  # chunks bound the memory
        clearance = torch.cat([p.values for p in parts]).cpu()
        nearest = torch.cat([p.indices for p in parts]).cpu()
    hit = np.flatnonzero(clearance.numpy() <= 0.0)
    contact = None
    if len(hit):
        i = int(hit[0])
        contact = (float(t[i]), robot.body.links[int(nearest[i])], float(clearance[i]))

    lo, hi = robot.lower.numpy(), robot.upper.numpy()
    qn = q.numpy()
    out = (qn < lo) | (qn > hi)
    violation = None
    if out.any():
        i, j = (int(v) for v in np.argwhere(out)[0])
        violation = (float(t[i]), robot.joint_names[j], float(qn[i, j]), float(lo[j] if qn[i, j] < lo[j] else hi[j]))
    bound = 1.0 + LIMIT_TOLERANCE
    return TimedCheck(
        collision_free=contact is None,
        min_clearance=float(clearance.min()),
        first_contact=contact,
        within_limits=violation is None,
        first_limit_violation=violation,
        within_velocity=bool((np.abs(timed.qd) <= timed.limits.velocity * bound).all()),
        within_acceleration=bool((np.abs(timed.qdd) <= timed.limits.acceleration * bound).all()),
        check_times=len(t),
    )
