"""Trajectory quality metrics used by the experiments (paper Sec. IV-A, Fig. 3).

Example::

    from tgo.optim.plan_quality import smoothness, deviation_profile
    s = smoothness(traj)                                   # (B,)  Σ‖q̈‖²
    prof = deviation_profile(robot, traj, guide.mean_ee)   # (B, N) ‖x_e − E[x_e]‖²
"""

from __future__ import annotations

import torch
from torch import Tensor

from tgo.core.trajectory import time_step

__all__ = ["smoothness", "deviation_profile", "phase_thirds", "third_ratio"]


def smoothness(traj: Tensor) -> Tensor:
    """Σ_t ‖q̈(t)‖² (B,), with q̈ from second differences on t in [0, 1] (as in Fig. 3(a))."""
    dt = time_step(traj.shape[1])
    acc = (traj[:, 2:] - 2 * traj[:, 1:-1] + traj[:, :-2]) / dt**2
    return acc.pow(2).sum((1, 2))


def deviation_profile(robot, traj: Tensor, mean_ee: Tensor) -> Tensor:
    """Per-waypoint squared end-effector deviation ‖x_e(t) − E_demo[x_e(t)]‖², (B, N)."""
    x = robot.kinematic_state(traj, validate=False).positions[..., 0, :]
    return (x - mean_ee.to(x)).pow(2).sum(-1)


def phase_thirds(num_waypoints: int) -> list[slice]:
    """The first, middle and last third of the waypoints."""
    a, b = round(num_waypoints / 3), round(2 * num_waypoints / 3)
    return [slice(0, a), slice(a, b), slice(b, num_waypoints)]


def third_ratio(profile: Tensor, variance: Tensor) -> tuple[Tensor, int, int]:
    """Deviation in the lowest-variance third over deviation in the highest-variance third.

    profile (B, N) per-waypoint deviation; variance (N,) the demos' σ_e^max(t).
    Returns the ratio (B,) and the indices of the lowest- and highest-variance thirds."""
    thirds = phase_thirds(profile.shape[1])
    mean_var = torch.stack([variance[s].mean() for s in thirds])
    lo, hi = int(mean_var.argmin()), int(mean_var.argmax())
    num = profile[:, thirds[lo]].sum(1)
    den = profile[:, thirds[hi]].sum(1).clamp_min(1e-12)
    return num / den, lo, hi
