"""Time-optimal timing of a planned path within velocity and acceleration limits, by TOPP-RA
(``toppra``, Pham and Pham, IEEE T-RO 2018).

The path is the cubic spline (not-a-knot) through the plan's waypoints over the path parameter
s ∈ [0, 1], with the waypoints at s_i = i/(N−1): the planner's own uniform time, in which the
smoothness cost made the waypoints smooth. Where that spline would leave the robot's joint limits
between two waypoints (it can overshoot waypoints that rest on a limit), the path is the
shape-preserving PCHIP interpolant instead, which is monotone per joint between waypoints and so
stays within the limits the waypoints keep (``interpolation="auto"``). TOPP-RA finds the fastest ṡ(s) from rest to rest
that keeps every joint's |q̇| = |q′(s) ṡ| and |q̈| = |q″(s) ṡ² + q′(s) s̈| within its limits on a
grid that holds every waypoint; between grid points s̈ is constant. The limits are then checked
again on 16 points of every grid interval (both ends included), and, if any is exceeded by the
discretization, time is stretched uniformly by the smallest factor that brings them back within
(a stretch by k divides velocities by k and accelerations by k²). Finally the duration is
rounded up to a whole number of samples at ``rate``, again by a uniform stretch, so the last
sample is the goal at rest.

Example::

    timed = time_parameterize(result, robot, motion_limits(robot), rate=100.0)
    timed.time, timed.q, timed.qd, timed.qdd      # (T,), (T, D) x 3 at 100 Hz, from rest to rest
    timed.waypoint_time                           # (N,) when the trajectory passes each waypoint
    timed.at(0.25)                                # q, q̇, q̈ at any times (s)
    timed.duration, timed.lower_bound             # s, and max_j path length_j / v_max_j
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from tgo.timing.limits import MotionLimits, motion_limits

__all__ = ["TimedTrajectory", "time_parameterize", "DEFAULT_RATE", "ACTIVE_FRACTION"]

DEFAULT_RATE = 100.0  # Hz
ACTIVE_FRACTION = 0.98  # a limit counts as active where a joint reaches this fraction of it
_CHECKS_PER_INTERVAL = 16


@dataclasses.dataclass(frozen=True)
class TimedTrajectory:
    """A path timed from rest to rest: samples at ``rate`` Hz (``time`` (T,) s from 0 to
    ``duration``; ``q``, ``qd``, ``qdd`` (T, D)), the waypoints it passes (N, D) and when, and the
    limits it keeps. ``at(t)`` evaluates it anywhere (the spline and its piecewise-quadratic s(t)).
    """

    time: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    rate: float
    waypoints: np.ndarray
    waypoint_time: np.ndarray
    joint_names: tuple[str, ...]
    limits: MotionLimits
    lower_bound: float  # s: max over joints of the path length over the velocity limit
    interpolation: str  # "cubic" (C2 spline) or "pchip" (C1, monotone between waypoints)
    stretch: float  # the uniform stretch applied after TOPP-RA (>= 1): discretization, rounding, min duration
    _spline: object = dataclasses.field(repr=False)
    _grid: tuple = dataclasses.field(repr=False)  # (s (K,), ṡ (K,), t (K,), s̈ (K-1,)), stretched

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    def path_state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, ṡ, s̈ at times ``t`` (s, clipped to [0, duration])."""
        return _path_state(self._grid, t)

    def at(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ (..., D) at times ``t`` (...,) in s."""
        return _evaluate(self._spline, self._grid, t)

    def peak_fractions(self) -> tuple[np.ndarray, np.ndarray]:
        """Per joint (D,), the peak |q̇| and |q̈| over the grid's check points as fractions of the limits."""
        ss, sd, _, u = self._grid
        vel, acc = _grid_extremes(self._spline, ss, sd, u)
        return vel / self.limits.velocity, acc / self.limits.acceleration

    def active_fraction(self, fraction: float = ACTIVE_FRACTION) -> float:
        """Fraction of the samples at which some joint is at ``fraction`` or more of a limit."""
        v = np.abs(self.qd) / self.limits.velocity
        a = np.abs(self.qdd) / self.limits.acceleration
        return float(((v >= fraction) | (a >= fraction)).any(-1).mean())

    def summary(self) -> dict:
        """Duration, lower bound, rate, stretch and per joint the peak fractions (for metrics.json)."""
        pv, pa = self.peak_fractions()
        return {
            "duration_s": self.duration,
            "lower_bound_s": self.lower_bound,
            "rate_hz": self.rate,
            "samples": int(self.time.shape[0]),
            "stretch": self.stretch,
            "interpolation": self.interpolation,
            "active_fraction": self.active_fraction(),
            "limits": self.limits.describe(),
            "joints": {n: {"peak_velocity_fraction": float(v), "peak_acceleration_fraction": float(a),
                           "velocity_limit": float(vl), "acceleration_limit": float(al)}
                       for n, v, a, vl, al in zip(self.joint_names, pv, pa, self.limits.velocity, self.limits.acceleration)},
        }


def _path_state(grid, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ṡ, s̈ at times ``t`` of the grid (s, ṡ, t, s̈): s̈ constant within each interval."""
    ss, sd, ts, u = grid
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, ts[-1])
    k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(u) - 1)
    dt = t - ts[k]
    s = np.clip(ss[k] + sd[k] * dt + 0.5 * u[k] * dt * dt, ss[0], ss[-1])
    return s, np.maximum(sd[k] + u[k] * dt, 0.0), u[k]


def _evaluate(spline, grid, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q = q(s), q̇ = q′ṡ, q̈ = q″ṡ² + q′s̈ at times ``t``."""
    s, sd, sdd = _path_state(grid, t)
    d1, d2 = spline(s, 1), spline(s, 2)
    return spline(s), d1 * sd[..., None], d2 * (sd * sd)[..., None] + d1 * sdd[..., None]


def _grid_extremes(spline, ss, sd, u) -> tuple[np.ndarray, np.ndarray]:
    """Per joint the largest |q̇| and |q̈| on ``_CHECKS_PER_INTERVAL`` points of every grid interval
    (both ends, each with its interval's own s̈): ṡ² is linear in s within an interval."""
    f = np.linspace(0.0, 1.0, _CHECKS_PER_INTERVAL)
    s = ss[:-1, None] + f * np.diff(ss)[:, None]  # (K-1, C)
    x = np.maximum(sd[:-1, None] ** 2 + 2.0 * u[:, None] * (s - ss[:-1, None]), 0.0)  # ṡ²
    d1, d2 = spline(s, 1), spline(s, 2)  # (K-1, C, D)
    vel = np.abs(d1 * np.sqrt(x)[..., None]).max((0, 1))
    acc = np.abs(d2 * x[..., None] + d1 * u[:, None, None]).max((0, 1))
    return vel, acc


class _Path:
    """A scipy piecewise polynomial of s ∈ [0, 1] as toppra's geometric path (``path(s, order)``)."""

    def __init__(self, pp, dof: int):
        self._pp, self._dof = pp, dof

    def __call__(self, s, order: int = 0):
        return self._pp(s, order)

    @property
    def dof(self) -> int:
        return self._dof

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])


def _interpolant(robot, q: np.ndarray, s_wp: np.ndarray, interpolation: str):
    """The path through ``q`` at ``s_wp``: cubic, PCHIP, or ("auto") cubic unless it leaves the limits."""
    from scipy.interpolate import CubicSpline, PchipInterpolator

    if interpolation not in ("auto", "cubic", "pchip"):
        raise ValueError(f"time_parameterize: interpolation: expected 'auto', 'cubic' or 'pchip', got {interpolation!r}")
    if interpolation != "pchip":
        cubic = CubicSpline(s_wp, q, bc_type="not-a-knot")
        if interpolation == "cubic":
            return cubic, "cubic"
        dense = cubic(np.linspace(0.0, 1.0, (len(q) - 1) * 32 + 1))
        lo, hi = robot.lower.numpy(), robot.upper.numpy()
        if not ((dense < lo) & (q >= lo).all(0) | (dense > hi) & (q <= hi).all(0)).any():
            return cubic, "cubic"
    return PchipInterpolator(s_wp, q), "pchip"


def _waypoints(path, row: int) -> np.ndarray:
    """(N, D) float64 waypoints of a PlanResult (its row ``row``), a tensor or an array (N, D) / (1, N, D)."""
    traj = getattr(path, "trajectory", path)
    if hasattr(traj, "detach"):
        traj = traj.detach().cpu().numpy()
    q = np.asarray(traj, dtype=np.float64)
    if q.ndim == 3:
        if not 0 <= row < q.shape[0]:
            raise ValueError(f"time_parameterize: row {row} of a batch of {q.shape[0]} trajectories")
        q = q[row]
    if q.ndim != 2 or q.shape[0] < 2:
        raise ValueError(f"time_parameterize: expected waypoints (N, D) with N >= 2, or (B, N, D), got {tuple(np.shape(traj))}")
    if not np.isfinite(q).all():
        raise ValueError("time_parameterize: the waypoints are not all finite")
    return q


def time_parameterize(
    path,
    robot,
    limits: MotionLimits | None = None,
    rate: float = DEFAULT_RATE,
    min_duration: float | None = None,
    grid_per_segment: int | None = None,
    row: int = 0,
    interpolation: str = "auto",
) -> TimedTrajectory:
    """Time ``path`` (a :class:`tgo.PlanResult`, using row ``row`` of its batch, or waypoints
    (N, D)) from rest to rest, as fast as ``limits`` (default :func:`motion_limits` of ``robot``)
    allow, or stretched to ``min_duration`` s if that is longer; sampled at ``rate`` Hz. The grid
    has ``grid_per_segment`` points per waypoint segment (default: at least 1000 in all); the path
    is ``interpolation`` "cubic", "pchip" or "auto" (cubic unless it leaves the joint limits).
    ValueError for a rate or duration that is not positive and finite, waypoints that do not fit
    the robot, or a path that does not move."""
    import toppra

    limits = motion_limits(robot) if limits is None else limits
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"time_parameterize: rate: expected a positive number of samples per second, got {rate!r}")
    if min_duration is not None and not (math.isfinite(min_duration) and min_duration > 0):
        raise ValueError(f"time_parameterize: min_duration: expected a positive number of seconds, got {min_duration!r}")
    q = _waypoints(path, row)
    N, D = q.shape
    if D != len(limits.joint_names) or tuple(limits.joint_names) != tuple(robot.joint_names):
        raise ValueError(f"time_parameterize: waypoints of {D} joints and limits for {list(limits.joint_names)}, "
                         f"expected robot '{robot.name}' {list(robot.joint_names)}")
    if np.abs(q - q[0]).max() == 0.0:
        raise ValueError("time_parameterize: the path does not move (every waypoint is the start)")
    m = grid_per_segment or max(4, math.ceil(1000 / (N - 1)))
    s_wp = np.linspace(0.0, 1.0, N)
    spline, kind = _interpolant(robot, q, s_wp, interpolation)
    spline_path = _Path(spline, D)
    grid = np.linspace(0.0, 1.0, (N - 1) * m + 1)
    grid[::m] = s_wp  # the waypoints are grid points, exactly
    vel = toppra.constraint.JointVelocityConstraint(np.stack([-limits.velocity, limits.velocity], 1))
    acc = toppra.constraint.JointAccelerationConstraint(
        np.stack([-limits.acceleration, limits.acceleration], 1),
        discretization_scheme=toppra.constraint.DiscretizationType.Interpolation)
    logging.getLogger("toppra").setLevel(logging.ERROR)
    solver = toppra.algorithm.TOPPRA([vel, acc], spline_path, gridpoints=grid, solver_wrapper="seidel")
    solver.compute_parameterization(0.0, 0.0)
    data = solver.problem_data
    sd = None if data.sd_vec is None else np.asarray(data.sd_vec, dtype=np.float64).reshape(-1)
    if sd is None or data.return_code != toppra.algorithm.ParameterizationReturnCode.Ok or not np.isfinite(sd).all():
        raise ValueError(f"time_parameterize: TOPP-RA found no timing of the path within the limits ({data.return_code})")
    ss = np.asarray(data.gridpoints, dtype=np.float64).reshape(-1)
    sd = np.maximum(sd, 0.0)
    ds = np.diff(ss)
    ts = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(sd[:-1] + sd[1:], 1e-300))])
    u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)

    # checked again between the grid points, and the duration rounded to whole samples
    v_peak, a_peak = _grid_extremes(spline, ss, sd, u)
    k = max(1.0, float((v_peak / limits.velocity).max()), math.sqrt(float((a_peak / limits.acceleration).max())))
    if min_duration is not None:
        k = max(k, min_duration / ts[-1])
    samples = math.ceil(k * ts[-1] * rate - 1e-9)
    k *= samples / (k * ts[-1] * rate)
    ts, sd, u = ts * k, sd / k, u / (k * k)
    time = np.arange(samples + 1, dtype=np.float64) / rate
    time[-1] = ts[-1] = samples / rate

    dense = spline(np.linspace(0.0, 1.0, (N - 1) * 64 + 1))
    lower = float((np.abs(np.diff(dense, axis=0)).sum(0) / limits.velocity).max())
    grid_state = (ss, sd, ts, u)
    qs, qd, qdd = _evaluate(spline, grid_state, time)
    qd[0] = qd[-1] = 0.0
    return TimedTrajectory(time, qs, qd, qdd, float(rate), q, ts[::m].copy(), tuple(robot.joint_names), limits, lower,
                           kind, float(k), spline, grid_state)
