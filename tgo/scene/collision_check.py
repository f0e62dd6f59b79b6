"""The dense collision check of a plan: body spheres on the joint-space linear interpolation.

Example::

    free, clearance = tgo.collision_check(robot, scene, result.trajectory, resolution=10)   # (B,), (B,) m
"""

from __future__ import annotations

import torch
from torch import Tensor

from tgo.scene.clearance import configuration_clearance
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.core.trajectory import upsample

__all__ = ["collision_check", "CHECK_CONFIGURATIONS"]


CHECK_CONFIGURATIONS = 1 << 15  # configurations per chunk of the dense collision check


def collision_check(robot: Robot, scene: Scene, traj: Tensor, resolution: int = 10) -> tuple[Tensor, Tensor]:
    """Dense check: body spheres at ``resolution`` samples per segment of the joint-space
    linear interpolation. Returns (collision_free (B,), min_clearance (B,) in metres)."""
    B, N = traj.shape[:2]
    per_problem = (N - 1) * resolution + 1
    step = max(1, CHECK_CONFIGURATIONS // per_problem)  # problems per chunk: bounds peak memory
    out = []
    with torch.no_grad():
        for i in range(0, B, step):  # a loop over chunks of problems, not over waypoints
            fine = upsample(traj[i : i + step], resolution)
            part = scene.take(torch.arange(i, min(i + step, B), device=traj.device))
            out.append(configuration_clearance(robot, part, fine).flatten(1).amin(1))
    clearance = torch.cat(out)
    return clearance > 0, clearance

