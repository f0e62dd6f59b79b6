"""Synthetic "kinesthetic" demonstrations of the rope-disentangling motion on a Franka Panda.

This generator makes the shipped ``tgo/data/panda_demos.npz`` (``scripts/make_panda_demos.py``):
task-space paths of the hand (approach, one loop around the can's axis, retreat) at seeded can
positions, turned into joint trajectories by :func:`track_poses`. It keeps its own IK rather than
:func:`tgo.inverse_kinematics`: that one reaches positions only, from the rest posture for every
target, while the demonstrations need the hand's full pose (a fixed orientation) tracked sample by
sample from the previous solution, and the shipped data must stay bit-identical to this generator.

Example::

    from tgo.experiments.disentangle.demos import load_demos, make_demos
    demos = make_demos(num=2, seed=5)        # two fresh demonstrations
    shipped = load_demos()                   # tgo/data/panda_demos.npz
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from tgo.demos.demonstrations import Demonstrations
from tgo.demos.distribution import TrajectoryDistribution
from tgo.robot.builtin import PANDA_HOME
from tgo.robot.robot import Robot

__all__ = [
    "DemonstrationModel",
    "CAN_RADIUS",
    "CAN_HEIGHT",
    "LOOP_RADIUS",
    "LOOP_CLEARANCE",
    "DEMO_HOME",
    "DEMO_FILE",
    "CONTEXT_LOW",
    "CONTEXT_HIGH",
    "track_poses",
    "demo_task_path",
    "make_demos",
    "load_demos",
]

CAN_RADIUS = 0.033  # m, a soda can
CAN_HEIGHT = 0.12
LOOP_RADIUS = 0.11  # m, radius of the hand's (TCP's) loop around the can axis
LOOP_CLEARANCE = 0.035  # m, height of the loop's plane above the can's top
DROP_OFF = np.array([0.42, 0.42, 0.24])  # m, mean end of the retreat
DROP_OFF_SPREAD = np.array([0.08, 0.09, 0.06])  # m, its standard deviation over demonstrations
# Start of every demonstration: PANDA_HOME with the hand turned by 90° about its axis (q7 = -π/4),
# so the gripper's long side (15 cm + 2 × 5 cm across the fingers) lies along x, across the
# sideways retreat. The hand keeps this orientation (pointing down) through the whole motion.
DEMO_HOME = (*PANDA_HOME[:6], -0.785398)
DEMO_FILE = "panda_demos.npz"


# ====================================================================== inverse kinematics
def _rotation_error(R_target: Tensor, R: Tensor) -> Tensor:
    """Axis-angle vector (…, 3) of R_target Rᵀ (the rotation that takes R to R_target)."""
    E = R_target @ R.transpose(-1, -2)
    w = torch.stack([E[..., 2, 1] - E[..., 1, 2], E[..., 0, 2] - E[..., 2, 0], E[..., 1, 0] - E[..., 0, 1]], -1)
    s = 0.5 * torch.linalg.vector_norm(w, dim=-1)
    c = 0.5 * (E[..., 0, 0] + E[..., 1, 1] + E[..., 2, 2] - 1)
    angle = torch.atan2(s, c)
    scale = torch.where(s > 1e-9, angle / (2 * s.clamp_min(1e-12)), torch.full_like(s, 0.5))
    return w * scale[..., None]


def track_poses(
    robot: Robot,
    positions: np.ndarray,
    rotation: np.ndarray,
    q0: Sequence[float],
    link: str | None = None,
    iterations: int = 30,
    damping: float = 0.02,
    tolerance: float = 1e-5,
    rest: Sequence[float] | None = None,
    rest_gain: float = 0.0,
) -> tuple[np.ndarray, float]:
    """Joint trajectory (T, D) that follows end-effector positions (T, 3) with a fixed hand
    ``rotation`` (3, 3), by damped-least-squares IK on pytorch-kinematics' 6-D Jacobian.

    Every sample is solved from the previous sample's solution (``q0`` for the first), so the
    joint trajectory is continuous and the redundant DOF moves only as little as the task needs
    (the arm's "natural" redundancy; ``rest_gain`` > 0 adds a null-space pull towards ``rest``).
    Joint limits are enforced by clamping. Returns the trajectory and the largest position
    error (m)."""
    import pytorch_kinematics as pk

    from tgo.robot.pk_chain import build_chain

    link = link or robot.end_effector_link
    serial = pk.SerialChain(build_chain(robot.urdf), link, "").to(dtype=torch.float64)
    lo, hi = robot.lower.numpy() + 1e-3, robot.upper.numpy() - 1e-3
    q = torch.tensor(np.clip(np.asarray(q0, dtype=np.float64), lo, hi))[None]
    lo_t, hi_t = torch.tensor(lo), torch.tensor(hi)
    R_t = torch.tensor(rotation, dtype=torch.float64)
    rest_t = torch.tensor(rest if rest is not None else q0, dtype=torch.float64)
    D = robot.dof
    eye6 = torch.eye(6, dtype=torch.float64)
    out = np.empty((len(positions), D))
    worst = 0.0
    for t, p in enumerate(torch.tensor(np.asarray(positions, dtype=np.float64))):
        for _ in range(iterations):
            J, T = serial.jacobian(q, ret_eef_pose=True)
            e = torch.cat([p - T[0, :3, 3], _rotation_error(R_t, T[0, :3, :3])])
            if float(e.norm()) < tolerance:
                break
            J = J[0]
            dq = J.T @ torch.linalg.solve(J @ J.T + damping**2 * eye6, e)
            if rest_gain > 0:
                null = torch.eye(D, dtype=torch.float64) - torch.linalg.pinv(J) @ J
                dq = dq + rest_gain * null @ (rest_t - q[0])
            q = torch.minimum(torch.maximum(q + dq, lo_t), hi_t)
        T = serial.forward_kinematics(q).get_matrix()[0]
        worst = max(worst, float((p - T[:3, 3]).norm()))
        out[t] = q[0].numpy()
    return out, worst


# ====================================================================== demonstrations
def _minjerk(u: np.ndarray) -> np.ndarray:
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def _bezier(p0, p1, p2, s):
    s = s[:, None]
    return (1 - s) ** 2 * p0 + 2 * (1 - s) * s * p1 + s**2 * p2


def demo_task_path(context, rng: np.random.Generator, start: np.ndarray, length: int) -> tuple[np.ndarray, int, int]:
    """One demonstration's TCP path (T, 3) for a can at ``context`` and the sample indices where
    its loop starts and ends.

    approach: from ``start`` over a randomly displaced via point down to the loop's entry, the
    point of the loop nearest to the robot (min-jerk timing); loop: one full counter-clockwise
    turn around the can axis at radius LOOP_RADIUS and LOOP_CLEARANCE above the can's top, with
    millimetre-scale variation; retreat: up and to the side to a drop-off point that varies by about
    10 cm from demonstration to demonstration."""
    cx, cy, cz = (float(v) for v in context)
    radius = LOOP_RADIUS + rng.normal(0, 0.003)
    height = cz + CAN_HEIGHT + LOOP_CLEARANCE + rng.normal(0, 0.003)
    theta0 = math.pi + rng.normal(0, 0.03)
    entry = np.array([cx + radius * math.cos(theta0), cy + radius * math.sin(theta0), height])
    frac_a = rng.uniform(0.22, 0.27)
    frac_l = rng.uniform(0.36, 0.42)
    n_a = int(round(frac_a * length))
    n_l = int(round(frac_l * length))
    n_r = length - n_a - n_l
    # approach (n_a samples, entry excluded)
    via = 0.5 * (start + entry) + np.array([0.0, 0.0, 0.04]) + rng.normal(0, 0.03, 3)
    s = _minjerk(np.linspace(0, 1, n_a + 1))[:-1]
    approach = _bezier(start, via, entry, s)
    # loop (n_l samples from the entry, the exit = entry excluded), a mildly uneven angular speed
    u = np.linspace(0, 1, n_l + 1)[:-1]
    warp = rng.uniform(-0.05, 0.05)
    phase = _minjerk(u + warp * np.sin(np.pi * u) ** 2 * np.sin(2 * np.pi * u))
    theta = theta0 + 2 * math.pi * phase
    loop = np.stack([cx + radius * np.cos(theta), cy + radius * np.sin(theta), np.full(n_l, height)], 1)
    # retreat (n_r samples, end included): up and to the side, towards a drop-off point
    end = DROP_OFF + rng.normal(0, 1, 3) * DROP_OFF_SPREAD
    via2 = 0.5 * (entry + end) + np.array([0.0, 0.0, 0.10]) + rng.normal(0, 0.04, 3)
    s = _minjerk(np.linspace(0, 1, n_r))
    retreat = _bezier(entry, via2, end, s)
    return np.concatenate([approach, loop, retreat], 0), n_a, n_a + n_l


def _latin_hypercube(num: int, low, high, rng) -> np.ndarray:
    low, high = np.asarray(low, float), np.asarray(high, float)
    u = np.stack([(rng.permutation(num) + rng.uniform(0.2, 0.8, num)) / num for _ in range(len(low))], 1)
    return low + u * (high - low)


CONTEXT_LOW = (0.44, -0.12, 0.0)
CONTEXT_HIGH = (0.56, 0.12, 0.04)


def make_demos(num: int = 8, seed: int = 5, robot: Robot | None = None, contexts=None) -> Demonstrations:
    """``num`` seeded demonstrations of the disentangling motion at ``num`` can positions
    (a Latin hypercube over CONTEXT_LOW..CONTEXT_HIGH unless ``contexts`` (M, 3) is given),
    each from the home pose DEMO_HOME, with its own duration (160-240 samples) and timing.
    The metadata records each demo's loop start and end sample."""
    robot = robot or Robot.builtin("panda")
    rng = np.random.default_rng(seed)
    ctx = _latin_hypercube(num, CONTEXT_LOW, CONTEXT_HIGH, rng) if contexts is None else np.asarray(contexts, float)
    home = np.asarray(DEMO_HOME)
    start = robot.end_effector(torch.tensor(home))[0].numpy()
    rotation = robot.link_frames(torch.tensor(home))[robot.end_effector_link][:3, :3].numpy()
    trajs, starts, ends, errors = [], [], [], []
    for s in ctx:
        length = int(rng.integers(160, 241))
        path, ls, le = demo_task_path(s, rng, start, length)
        q, err = track_poses(robot, path, rotation, home)
        trajs.append(q)
        starts.append(ls)
        ends.append(le)
        errors.append(err)
    meta = {
        "generator": "scripts/make_panda_demos.py",
        "seed": seed,
        "robot": "panda",
        "end_effector": robot.end_effector_link,
        "loop_start": starts,
        "loop_end": ends,
        "can_radius": CAN_RADIUS,
        "can_height": CAN_HEIGHT,
        "loop_radius": LOOP_RADIUS,
        "loop_clearance": LOOP_CLEARANCE,
        "context": "centre of the can's base [x, y, z] in the robot base frame (m)",
        "ik_max_error_m": float(max(errors)),
    }
    return Demonstrations(trajs, contexts=ctx, metadata=meta)


def load_demos(path: str | Path | None = None) -> Demonstrations:
    """The shipped demonstration set (``tgo/data/panda_demos.npz``) or the one at ``path``."""
    from tgo.core.package_data import data_path

    return Demonstrations.load(path or data_path(DEMO_FILE))


@dataclasses.dataclass
class DemonstrationModel:
    """A conditioned demonstration distribution and the phases of its motion (fractions of t)."""

    demos: Demonstrations  # aligned, smoothed, resampled
    dist: TrajectoryDistribution
    cond: object  # ConditionalDistribution, batch B
    loop: tuple[float, float]  # loop phase [start, end] in normalized time
