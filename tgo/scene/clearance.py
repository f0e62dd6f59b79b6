"""Clearance: how far each body sphere's surface is from the nearest obstacle.

The clearance of a body sphere is the scene's signed distance at its centre minus its radius:
positive when the sphere is free, zero on contact, negative when it penetrates. Every part of tgo
that measures or penalizes collisions (the obstacle cost, the dense collision check, the input
checks, the experiments' metrics) reads it from here.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    scene = tgo.Scene.spheres(torch.tensor([[0.6, 0.4]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    q = torch.zeros(1, 5, 3, dtype=torch.float64)                 # (B, N, D)
    c = tgo.configuration_clearance(robot, scene, q)              # (B, N, U) metres
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from torch import Tensor

if TYPE_CHECKING:
    from tgo.robot.robot import Robot
    from tgo.scene.scene import Scene

__all__ = ["body_clearance", "configuration_clearance"]


def body_clearance(robot: Robot, scene: Scene, x: Tensor) -> tuple[Tensor, Tensor]:
    """Clearance of the body spheres centred at ``x`` (B, ..., U, P), with B the scene's batch
    (or either being 1). Returns the clearance (B, ..., U) and its gradient with respect to the
    centres (B, ..., U, P), which is the signed distance's (the radii are constant)."""
    d, grad = scene.signed_distance(x)
    return d - robot.radii(x), grad


def configuration_clearance(robot: Robot, scene: Scene, q: Tensor) -> Tensor:
    """Clearance (B, ..., U) of every body sphere at configurations ``q`` (B, ..., D), with B the
    scene's batch (or either being 1)."""
    x = robot.kinematic_state(q, validate=False).positions[..., 1:, :]
    return body_clearance(robot, scene, x)[0]
