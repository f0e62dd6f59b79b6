"""Inverse kinematics of the end effector: batched damped least squares on :meth:`tgo.Robot.end_effector`.

Use it to turn task-space demonstrations (a tablet, a motion-capture marker, a drawn path) into
joint-space demonstrations for :class:`tgo.Demonstrations`.

Example::

    import math, torch, tgo
    from tgo.robot.ik import inverse_kinematics
    robot = tgo.Robot.builtin("planar3")
    s = torch.linspace(0, 1, 50, dtype=torch.float64)
    path = torch.stack([0.9 + 0.2 * torch.cos(math.pi * s), 0.5 + 0.2 * torch.sin(math.pi * s)], -1)  # (50, 2)
    sol = inverse_kinematics(robot, path[None], torch.tensor([0.3, 0.9, 0.9], dtype=torch.float64))
    q = sol.q                        # (1, 50, 3) joint values, continuous along the path
    assert bool(sol.converged.all()) and float(sol.error.max()) < 1e-6

Each step solves the damped least-squares problem
``min ‖J δ − e‖² + λ² ‖δ‖²`` (``δ = Jᵀ (J Jᵀ + λ² I)⁻¹ e``, e the end-effector error, λ =
``damping``) and adds ``posture_gain`` times the pull toward the rest posture projected onto the
null space of J (``(I − J⁺ J) (q_rest − q)``), so a redundant arm picks the
solution near ``q_rest`` rather than drifting; the joint values are clamped to the robot's limits.
Every target starts from ``q_rest``; all targets are solved at once as one batch.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

__all__ = ["IKResult", "inverse_kinematics"]


@dataclasses.dataclass
class IKResult:
    """Joint values ``q`` (..., D), end-effector error ``error`` (...,) in m, ``converged`` (...,)
    (error at most the tolerance) and the number of steps taken."""

    q: Tensor
    error: Tensor
    converged: Tensor
    iterations: int


def inverse_kinematics(
    robot,
    targets: Tensor,
    q_rest: Tensor,
    damping: float = 0.05,
    posture_gain: float = 0.1,
    iterations: int = 300,
    tolerance: float = 1e-8,
    check_every: int = 25,
    max_step: float = 0.1,
) -> IKResult:
    """Joint values reaching ``targets`` (..., P) with the end effector, from and near ``q_rest``
    ((D,) or broadcastable to (..., D)). Stops early once every target is within ``tolerance`` m,
    checked every ``check_every`` steps; the end-effector error a step aims to remove is clipped to
    ``max_step`` m (far targets are approached, not jumped at). Device and dtype follow ``targets``."""
    if targets.shape[-1] != robot.task_dim:
        raise ValueError(f"inverse_kinematics: expected targets (..., {robot.task_dim}) for robot '{robot.name}', "
                         f"got {tuple(targets.shape)}")
    if not (damping > 0 and posture_gain >= 0 and iterations >= 1 and tolerance > 0 and check_every >= 1 and max_step > 0):
        raise ValueError("inverse_kinematics: expected damping > 0, posture_gain >= 0, iterations >= 1, tolerance > 0, "
                         f"check_every >= 1, max_step > 0, got {damping}, {posture_gain}, {iterations}, {tolerance}, "
                         f"{check_every}, {max_step}")
    batch = targets.shape[:-1]
    rest = q_rest.to(targets).expand(*batch, robot.dof)  # (..., D)
    robot.check_configuration(rest, "inverse_kinematics: q_rest")
    lo, hi = robot.limits(targets)
    q = rest.clone()
    eye_p = torch.eye(robot.task_dim, dtype=targets.dtype, device=targets.device)
    eye_d = torch.eye(robot.dof, dtype=targets.dtype, device=targets.device)
    done = 0
    for it in range(1, iterations + 1):
        x, J = robot.end_effector(q)  # (..., P), (..., P, D)
        e = targets - x
        e = e * (max_step / e.norm(dim=-1, keepdim=True).clamp_min(max_step))  # at most max_step m per step
        JJ = J @ J.mT + damping**2 * eye_p  # (..., P, P)
        pinv = J.mT @ torch.linalg.inv(JJ)  # (..., D, P) damped pseudo-inverse
        null = eye_d - torch.linalg.pinv(J) @ J  # (..., D, D) projector onto J's null space
        step = (pinv @ e[..., None])[..., 0] + posture_gain * (null @ (rest - q)[..., None])[..., 0]
        q = torch.minimum(torch.maximum(q + step, lo), hi)
        done = it
        if it % check_every == 0 and bool(((targets - robot.end_effector(q)[0]).norm(dim=-1) <= tolerance).all()):
            break
    err = (targets - robot.end_effector(q)[0]).norm(dim=-1)
    return IKResult(q, err, err <= tolerance, done)
