"""Shared constants and builders for the test suite."""

from __future__ import annotations

import math

import torch

import tgo

BATCH_SIZES = (1, 7)
DTYPE = torch.float64
SEED = 1234

# A 5-joint arm that mixes revolute and prismatic joints with non-trivial axes and origins.
MIXED_URDF = """<robot name="mixed">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.2 0 0" rpy="0.3 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0.3 0" rpy="0 0.4 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j4" type="prismatic"><parent link="l3"/><child link="l4"/><origin xyz="0 0 0.25" rpy="0 0 0.2"/>
    <axis xyz="0 0.6 0.8"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="tool"/><origin xyz="0.1 0 0.2" rpy="0.1 0.2 0.3"/>
    <axis xyz="1 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""

# Weights and settings the planar tests plan with (the same for every scene).
PLANAR_WEIGHTS = tgo.Weights(smooth=1.0, obs=1000.0, demo=0.1, man=0.0)
PLANAR_WAYPOINTS = 60


def generator(seed: int = SEED) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def smooth_trajectory(N: int, B: int = 1, dtype=DTYPE) -> torch.Tensor:
    """A smooth planar3 joint trajectory (B, N, 3) with a bend, inside the joint limits."""
    t = torch.linspace(0, 1, N, dtype=dtype)[None, :, None]
    q0 = torch.tensor([0.3, 0.8, 0.6], dtype=dtype)
    q1 = torch.tensor([1.8, -0.5, 0.4], dtype=dtype)
    bend = torch.tensor([1.0, -0.5, 0.7], dtype=dtype)
    traj = q0 + (q1 - q0) * t + 0.3 * torch.sin(math.pi * t) * bend
    return traj.expand(B, -1, -1).clone()


def planar_guide(N: int = PLANAR_WAYPOINTS):
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(N)
    return robot, tgo.TrajectoryDistribution(robot, demos).condition()


def obstacle_on_mean(guide, phase: float, radius: float = 0.1) -> tgo.Scene:
    """A circle centred on the demo mean's EE path at ``phase`` in [0, 1]."""
    i = round(phase * (guide.mean_ee.shape[1] - 1))
    return tgo.Scene.spheres(guide.mean_ee[0, i][None], torch.tensor([radius], dtype=guide.mean_ee.dtype))
