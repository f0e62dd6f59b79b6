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


def readme_plan():
    """The README's ten-line planar example: (robot, scene, result)."""
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().smooth(3.0).resample(60)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    scene = tgo.Scene.spheres(guide.mean_ee[0, 48][None], torch.tensor([0.1], dtype=torch.float64))
    cfg = tgo.PlannerConfig(method="tgo", weights=tgo.Weights(smooth=1.0, obs=1000.0, demo=0.01, man=0.0))
    return robot, scene, tgo.Planner(robot, cfg).plan(guide.mean_q, scene, guide)


def check_written_timing(out, velocity, acceleration, tolerance: float = 0.01, active: float = 0.02,
                         timing: dict | None = None) -> dict:
    """Checks of a timed trajectory written into ``out`` (trajectory.csv, metrics.json), from the
    CSV's positions alone: finite differences at its rate stay within ``velocity`` and
    ``acceleration`` (D,) (+ ``tolerance``, relative), some limit is reached within ``active``
    over part of the motion, and the duration is at least the lower bound the metrics report
    (``timing``, default: metrics.json's ``timing`` in ``out``). Returns that timing."""
    import json

    import numpy as np

    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    data = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    D = len(velocity)
    assert header[0] == "time" and len(header) == 1 + 3 * D
    t, q = data[:, 0], data[:, 1 : 1 + D]
    dt = float(np.median(np.diff(t)))
    assert np.allclose(np.diff(t), dt, rtol=0, atol=1e-9)
    v = np.diff(q, axis=0) / dt
    a = np.diff(q, 2, axis=0) / dt**2
    v_frac, a_frac = np.abs(v) / velocity, np.abs(a) / acceleration
    assert v_frac.max() <= 1 + tolerance, v_frac.max(0)
    assert a_frac.max() <= 1 + tolerance, a_frac.max(0)
    at_limit = (v_frac[1:] >= 1 - active) | (a_frac >= 1 - active)
    assert at_limit.any(), (v_frac.max(0), a_frac.max(0))
    timing = json.loads((out / "metrics.json").read_text())["timing"] if timing is None else timing
    assert timing["duration_s"] == t[-1] and timing["duration_s"] >= timing["lower_bound_s"] > 0
    return timing
