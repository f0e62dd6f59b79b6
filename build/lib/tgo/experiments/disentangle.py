"""The 7-DOF rope-disentangling experiment of the paper (Sec. IV-B, Fig. 5-10) on a Franka Panda.

A rope is wound around a can (a vertical cylinder) standing at the context s = [x, y, z] (eq. 32,
the centre of the can's base). The demonstrated motion approaches the can from a home pose,
circles the can's axis once with the hand (the loop, done 3.5 cm above the can's top, so the
hand and fingers clear the can while they wind the rope off it), and retreats to a drop-off
pose. Between demonstrations the loop is nearly the same relative to the can (small spread)
while the retreat's end varies a lot (large spread), as in Fig. 5 and 6.

Contents:

* demonstrations: :func:`make_demos` (a seeded "kinesthetic" generator: task-space paths turned
  into joint trajectories by damped-least-squares IK, :func:`track_poses`, warm-started along
  the path so the joint trajectory is continuous and keeps the arm's natural redundancy);
* scenes: point clouds of the can and of obstacles (:func:`scene_clouds`), their voxel sphere
  sets (:func:`build_scene`), the shipped scenes ``mid`` and ``end`` and seeded random ones;
* the task-success metric (:func:`task_metrics`): winding of the hand around the can axis during
  the loop phase, dense collision check, joint limits and end error;
* :func:`run`: the Hydra experiment behind ``scripts/disentangle.py`` (tgo and CHOMP from the same
  initial trajectory; metrics.json, trajectory.npz, run.rrd, a Fig. 8-like figure).

Example::

    from pathlib import Path
    from tgo.experiments.disentangle_config import DisentangleConfig
    from tgo.experiments.disentangle import run
    metrics = run(DisentangleConfig(), Path("out"))      # scene 'mid'
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from ..demos import Demonstrations
from ..distribution import TrajectoryDistribution
from ..metrics import deviation_profile, phase_thirds
from ..planner import PlanResult, Planner, collision_check
from ..pointcloud import load_point_cloud, save_point_cloud, voxel_spheres
from ..robot import PANDA_HOME, Robot
from ..scene import Scene
from ..trajectory import upsample

__all__ = [
    "CAN_RADIUS",
    "CAN_HEIGHT",
    "LOOP_RADIUS",
    "LOOP_CLEARANCE",
    "DEMO_FILE",
    "track_poses",
    "demo_task_path",
    "make_demos",
    "load_demos",
    "fit_guide",
    "can_points",
    "box_points",
    "cylinder_points",
    "scene_obstacles",
    "scene_clouds",
    "build_scene",
    "winding_turns",
    "task_metrics",
    "run",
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
SCENE_DIR = "panda_scenes"
OTHER = {"tgo": "chomp", "chomp": "tgo"}


def _v(x):
    return x.value if isinstance(x, enum.Enum) else x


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

    link = link or robot.end_effector_link
    serial = pk.build_serial_chain_from_urdf(robot._urdf, link).to(dtype=torch.float64)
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
    from .. import data_path

    return Demonstrations.load(path or data_path(DEMO_FILE))


def reference_index(demos: Demonstrations) -> int:
    """The demonstration with the (lower) median length, as ``Demonstrations.align`` picks it."""
    order = np.argsort(np.asarray(demos.lengths), kind="stable")
    return int(order[(demos.num_demos - 1) // 2])


ALIGN_JOINT_WEIGHT = 1e-4  # weight of the joint values appended to the DTW features


def align_demos(demos: Demonstrations, robot: Robot, features: str = "relative", reference: int | None = None) -> Demonstrations:
    """DTW time alignment (``Demonstrations.align``) on chosen features.

    ``features="joints"``: the joint trajectories themselves (as in the planar experiment).
    ``"relative"`` (default): the TCP path relative to the can, x_e(t) − s, with the joint values
    appended with weight ALIGN_JOINT_WEIGHT, so the exact DTW path is set by the task-space
    motion and the aligned joint values are carried along by the same warping (the aligned
    sample is the mean of the demo samples mapped to it, which is linear, so the joints are
    recovered exactly). Aligning raw joints warps the loop badly here: loops of different can
    positions are offset from each other, and DTW matches the nearest values instead of the
    same phase of the loop."""
    ref = reference_index(demos) if reference is None else reference
    if features == "joints":
        return demos.align(reference=ref)
    if features != "relative":
        raise ValueError(f"align: expected features 'joints' or 'relative', got {features!r}")
    if demos.contexts is None or demos.context_dim != 3:
        raise ValueError("align: relative features need (M, 3) can positions as contexts")
    w = ALIGN_JOINT_WEIGHT
    feats = []
    for q, c in zip(demos.trajectories, demos.contexts):
        x = robot.end_effector(torch.as_tensor(np.array(q)))[0].numpy() - c
        feats.append(np.hstack([x, w * q]))
    aligned = Demonstrations(feats, names=demos.names).align(reference=ref)
    q = [t[:, 3:] / w for t in aligned.trajectories]
    return Demonstrations(q, demos.contexts, demos.names, demos.metadata)


@dataclasses.dataclass
class Guide:
    """A conditioned demonstration distribution and the phases of its motion (fractions of t)."""

    demos: Demonstrations  # aligned, smoothed, resampled
    dist: TrajectoryDistribution
    cond: object  # ConditionalDistribution, batch B
    loop: tuple[float, float]  # loop phase [start, end] in normalized time


def fit_guide(cfg_or_demos, robot: Robot, contexts, waypoints: int = 64, align_smooth: float = 3.0, bandwidth: float = 0.1,
              cov_floor: float = 0.01, features: str = "relative", dtype=torch.float64, device="cpu") -> Guide:
    """Demonstrations -> DTW alignment -> smoothing -> N waypoints -> distribution conditioned
    on ``contexts`` (B, 3) (eq. 9). The loop phase is the reference demonstration's (its time
    axis is the aligned one)."""
    demos = cfg_or_demos if isinstance(cfg_or_demos, Demonstrations) else load_demos(cfg_or_demos)
    demos.check_dof(robot.dof, robot.name)
    ref = reference_index(demos)
    meta = demos.metadata
    T = demos.lengths[ref]
    loop = (meta["loop_start"][ref] / (T - 1), meta["loop_end"][ref] / (T - 1)) if "loop_start" in meta else (0.0, 1.0)
    aligned = align_demos(demos, robot, features, ref).smooth(align_smooth).resample(waypoints)
    dist = TrajectoryDistribution(robot, aligned, bandwidth=bandwidth, cov_floor=cov_floor, dtype=dtype, device=device)
    ctx = torch.as_tensor(np.asarray(contexts, dtype=np.float64), dtype=dtype, device=device).reshape(-1, 3)
    return Guide(aligned, dist, dist.condition(ctx), loop)


def phase_masks(num_waypoints: int, loop: tuple[float, float]) -> dict[str, np.ndarray]:
    """Boolean masks (N,) of the approach, loop and retreat ("end") waypoints."""
    t = np.linspace(0.0, 1.0, num_waypoints)
    in_loop = (t >= loop[0] - 1e-9) & (t <= loop[1] + 1e-9)
    return {"approach": t < loop[0] - 1e-9, "loop": in_loop, "end": t > loop[1] + 1e-9}


# ====================================================================== scenes
def _surface_grid(n_u: int, n_v: int, rng, jitter: bool = True):
    u = (np.arange(n_u) + (rng.uniform(0, 1, n_u) if jitter else 0.5)) / n_u
    v = (np.arange(n_v) + (rng.uniform(0, 1, n_v) if jitter else 0.5)) / n_v
    return np.meshgrid(u, v, indexing="ij")


def cylinder_points(base, radius: float, height: float, spacing: float, rng, noise: float = 0.0, bottom: bool = False) -> np.ndarray:
    """Points on a vertical cylinder standing on ``base`` (its side and top; the bottom too if
    ``bottom``), about ``spacing`` apart, with Gaussian ``noise`` (m)."""
    base = np.asarray(base, float)
    n_t = max(8, int(math.ceil(2 * math.pi * radius / spacing)))
    n_z = max(2, int(math.ceil(height / spacing)))
    th, z = _surface_grid(n_t, n_z, rng)
    side = np.stack([radius * np.cos(2 * math.pi * th), radius * np.sin(2 * math.pi * th), height * z], -1).reshape(-1, 3)
    caps = []
    n_r = max(1, int(math.ceil(radius / spacing)))
    for zc in ([height, 0.0] if bottom else [height]):
        for i in range(n_r + 1):
            rr = radius * i / n_r
            k = max(1, int(math.ceil(2 * math.pi * rr / spacing)))
            a = 2 * math.pi * (np.arange(k) + rng.uniform()) / k
            caps.append(np.stack([rr * np.cos(a), rr * np.sin(a), np.full(k, zc)], 1))
    pts = np.concatenate([side, *caps], 0) + base
    return pts + rng.normal(0, noise, pts.shape) if noise > 0 else pts


def box_points(center, size, yaw: float, spacing: float, rng, noise: float = 0.0, bottom: bool = True) -> np.ndarray:
    """Points on the faces of a box (``size`` full extents, rotated by ``yaw`` about z),
    about ``spacing`` apart, with Gaussian ``noise``; the bottom face only if ``bottom``."""
    size = np.asarray(size, float)
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            if axis == 2 and sign < 0 and not bottom:
                continue
            a, b = [i for i in range(3) if i != axis]
            n_a = max(2, int(math.ceil(size[a] / spacing)))
            n_b = max(2, int(math.ceil(size[b] / spacing)))
            ua, ub = _surface_grid(n_a, n_b, rng)
            f = np.zeros((ua.size, 3))
            f[:, a] = (ua.reshape(-1) - 0.5) * size[a]
            f[:, b] = (ub.reshape(-1) - 0.5) * size[b]
            f[:, axis] = sign * size[axis] / 2
            faces.append(f)
    pts = np.concatenate(faces, 0)
    c, s_ = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    pts = pts @ R.T + np.asarray(center, float)
    return pts + rng.normal(0, noise, pts.shape) if noise > 0 else pts


def can_points(context, spacing: float = 0.006, rng=None, noise: float = 0.0015) -> np.ndarray:
    """The can's point cloud (side and top) for a can whose base centre is ``context``."""
    rng = rng if rng is not None else np.random.default_rng(0)
    return cylinder_points(context, CAN_RADIUS, CAN_HEIGHT, spacing, rng, noise)


def _at_phase(path: np.ndarray, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent of a path (N, 3) at normalized time ``phase``."""
    N = len(path)
    s = phase * (N - 1)
    i = min(int(s), N - 2)
    a = s - i
    p = (1 - a) * path[i] + a * path[i + 1]
    t = path[min(i + 2, N - 1)] - path[max(i - 1, 0)]
    return p, t / max(np.linalg.norm(t), 1e-12)


def scene_obstacles(kind: str, context, mean_ee: np.ndarray, loop: tuple[float, float], params: dict | None = None) -> list[dict]:
    """Obstacle descriptions placed relative to the predicted TCP path ``mean_ee`` (N, 3).

    ``mid`` (the paper's Fig. 7(a)): a box standing next to the can where the loop is at
    ``params["loop_fraction"]`` of its way round (default 0.5, the middle of the motion); its top
    is ``top`` above the loop plane and it reaches ``depth`` inside the loop radius, so the
    predicted fingers pass through it. ``end`` (Fig. 7(b)): a bottle and a tall box on the table
    beside the retreat (on the side away from the robot), at motion phases ``phases``, each
    reaching ``depth`` across the predicted TCP path (0: touching it; the hand is 5 cm wide
    around the TCP) and ``above`` over its height. Every obstacle is ``{"type": "box", center, size, yaw}`` or ``{"type": "cylinder",
    base, radius, height}``."""
    params = dict(params or {})
    c = np.asarray(context, float)
    if kind == "mid":
        frac = params.get("loop_fraction", 0.5)
        phase = loop[0] + frac * (loop[1] - loop[0])
        p, _ = _at_phase(mean_ee, phase)
        radial = p[:2] - c[:2]
        ang = math.atan2(radial[1], radial[0])
        r_path = float(np.linalg.norm(radial))
        depth = params.get("depth", 0.02)
        thick = params.get("thickness", 0.06)
        width = params.get("width", 0.12)
        top = p[2] + params.get("top", 0.01)
        rc = r_path - depth + thick / 2
        centre = np.array([c[0] + rc * math.cos(ang), c[1] + rc * math.sin(ang), top / 2])
        return [{"type": "box", "center": centre.tolist(), "size": [thick, width, float(top)], "yaw": ang, "phase": phase}]
    if kind == "end":
        phases = params.get("phases", [0.84, 0.9])
        depth = params.get("depth", [0.0, 0.0])
        above = params.get("above", 0.0)
        out = []
        for j, ph in enumerate(phases):
            p, t = _at_phase(mean_ee, ph)
            horiz = np.array([-t[1], t[0]])
            horiz = horiz / max(np.linalg.norm(horiz), 1e-9)
            if horiz @ p[:2] < 0:  # on the side away from the robot's base
                horiz = -horiz
            dep = depth[j % len(depth)] if isinstance(depth, (list, tuple)) else depth
            if j % 2 == 1:  # a tall box (a cereal box), its wide side facing the path
                size = np.array(params.get("box_size", [0.07, 0.08, 0.0]), float)
                size[2] = p[2] + above
                off = size[0] / 2 - dep
                ctr = np.array([p[0] + off * horiz[0], p[1] + off * horiz[1], size[2] / 2])
                out.append({"type": "box", "center": ctr.tolist(), "size": size.tolist(), "yaw": math.atan2(horiz[1], horiz[0]), "phase": ph})
            else:  # a bottle
                rad = params.get("bottle_radius", 0.04)
                off = rad - dep
                base = [float(p[0] + off * horiz[0]), float(p[1] + off * horiz[1]), 0.0]
                out.append({"type": "cylinder", "base": base, "radius": rad, "height": float(p[2] + above), "phase": ph})
        return out
    raise ValueError(f"scene: unknown obstacle layout '{kind}', expected 'mid' or 'end'")


def obstacle_points(obstacles: list[dict], spacing: float = 0.006, rng=None, noise: float = 0.0015) -> np.ndarray:
    """One point cloud (K, 3) of all obstacles (boxes and bottles standing on the table)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    parts = []
    for ob in obstacles:
        if ob["type"] == "box":
            on_table = ob["center"][2] - ob["size"][2] / 2 <= 1e-6
            parts.append(box_points(ob["center"], ob["size"], ob.get("yaw", 0.0), spacing, rng, noise, bottom=not on_table))
        elif ob["type"] == "cylinder":
            parts.append(cylinder_points(ob["base"], ob["radius"], ob["height"], spacing, rng, noise, bottom=ob["base"][2] > 1e-6))
        else:
            raise ValueError(f"scene: unknown obstacle type {ob['type']!r}")
    return np.concatenate(parts, 0) if parts else np.zeros((0, 3))


def scene_clouds(kind: str, context, mean_ee, loop, params=None, seed: int = 0, spacing: float = 0.006, noise: float = 0.0015):
    """(can points, obstacle points, obstacle descriptions) of one scene, as a depth camera would
    give them (``noise``: Gaussian, m)."""
    rng = np.random.default_rng(seed)
    obstacles = scene_obstacles(kind, context, mean_ee, loop, params)
    return can_points(context, spacing, rng, noise), obstacle_points(obstacles, spacing, rng, noise), obstacles


@dataclasses.dataclass
class SceneData:
    """One problem's scene: the point clouds and their sphere sets, and the planner's Scene."""

    can: np.ndarray  # (Kc, 3) can points
    obstacles: np.ndarray  # (Ko, 3) obstacle points
    can_spheres: tuple[np.ndarray, np.ndarray]
    obstacle_spheres: tuple[np.ndarray, np.ndarray]
    scene: Scene
    info: dict


def build_scene(can: np.ndarray, obstacles: np.ndarray, resolution: float, radius: float | None = None,
                padding: float = 0.0, info: dict | None = None, dtype=torch.float64) -> SceneData:
    """Voxel sphere sets of the can's and the obstacles' point clouds, one sphere Scene (P = 3)."""
    cs = voxel_spheres(can, resolution, radius, padding)
    os_ = voxel_spheres(obstacles, resolution, radius, padding) if len(obstacles) else (np.zeros((0, 3)), np.zeros(0))
    centres = np.concatenate([cs[0], os_[0]], 0)
    radii = np.concatenate([cs[1], os_[1]], 0)
    scene = Scene.spheres(torch.as_tensor(centres, dtype=dtype), torch.as_tensor(radii, dtype=dtype))
    return SceneData(can, obstacles, cs, os_, scene, dict(info or {}))


def _find_data(name: str | Path) -> Path:
    from .. import data_path

    p = Path(name)
    return p if p.is_file() or p.is_absolute() else data_path(SCENE_DIR) / p


def load_scene_files(can_file: str | Path, obstacle_file: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Point clouds of a shipped scene; relative names are looked up in ``tgo/data/panda_scenes``."""
    return load_point_cloud(_find_data(can_file)), load_point_cloud(_find_data(obstacle_file))


def estimate_can_position(points: np.ndarray) -> np.ndarray:
    """Context s = [x, y, z] from a can's point cloud: the axis from the centroid of its side
    points in x-y, the base from its lowest points (what the paper's Kinect measured)."""
    z0 = float(np.quantile(points[:, 2], 0.01))
    return np.array([points[:, 0].mean(), points[:, 1].mean(), max(z0, 0.0)])


# ====================================================================== metrics
def winding_turns(ee_path: Tensor, axis_xy: Tensor) -> Tensor:
    """Signed angle (in turns) swept by the path's (x, y) around a vertical axis.

    ee_path (B, T, 3) or (B, T, 2); axis_xy (B, 2). Sum of the wrapped angle increments."""
    rel = ee_path[..., :2] - axis_xy[:, None, :]
    ang = torch.atan2(rel[..., 1], rel[..., 0])
    d = torch.diff(ang, dim=1)
    d = torch.remainder(d + math.pi, 2 * math.pi) - math.pi
    return d.sum(1) / (2 * math.pi)


def loop_window(traj: Tensor, loop: tuple[float, float], resolution: int) -> Tensor:
    """The trajectory (B, N, D) upsampled ``resolution`` times, restricted to the loop phase."""
    N = traj.shape[1]
    fine = upsample(traj, resolution)
    t = torch.linspace(0.0, 1.0, fine.shape[1], dtype=torch.float64)
    keep = (t >= loop[0] - 1e-9) & (t <= loop[1] + 1e-9)
    return fine[:, keep]


def task_metrics(robot: Robot, res: PlanResult, guide: Guide, contexts: Tensor, scene: Scene, winding_min: float = 0.9,
                 end_tolerance: float = 0.05, resolution: int = 10) -> dict:
    """Task success of each problem (lists of length B):

    * ``winding_turns``: angle swept by the TCP's (x, y) around the can axis during the loop
      phase (the trajectory upsampled ``resolution`` times, joint-linear), in turns (absolute);
    * ``collision_free`` / ``min_clearance_m``: the dense check of every body sphere against the
      can's and the obstacles' sphere sets (``resolution`` samples per segment);
    * ``joint_limits_ok``; ``end_error_m``: distance of the final TCP from the predicted
      (conditional mean) end;
    * ``deviation_loop`` / ``deviation_end`` / ``deviation_approach``: Σ‖x_e − E[x_e]‖² (m²) over
      the loop, the retreat after it, and the approach;
    * ``success``: winding ≥ ``winding_min``, collision-free, within limits, end error ≤
      ``end_tolerance``."""
    traj = res.trajectory
    cond = guide.cond
    fine = loop_window(traj, guide.loop, resolution)
    ee_fine = robot.kinematics(fine, validate=False).positions[..., 0, :]
    turns = winding_turns(ee_fine, contexts[:, :2].to(ee_fine)).abs()
    free, clearance = collision_check(robot, scene.to(dtype=traj.dtype), traj, resolution)
    ee = robot.kinematics(traj, validate=False).positions[..., 0, :]
    end_err = (ee[:, -1] - cond.mean_ee[:, -1].to(ee)).norm(dim=-1)
    prof = deviation_profile(robot, traj, cond.mean_ee)
    masks = {k: torch.as_tensor(v) for k, v in phase_masks(traj.shape[1], guide.loop).items()}
    limits = robot.within_limits(traj).all(-1)
    success = (turns >= winding_min) & free & limits & (end_err <= end_tolerance)
    return {
        "winding_turns": turns.tolist(),
        "success": success.tolist(),
        "deviation_loop": prof[:, masks["loop"]].sum(1).tolist(),
        "deviation_end": prof[:, masks["end"]].sum(1).tolist(),
        "deviation_approach": prof[:, masks["approach"]].sum(1).tolist(),
        "end_error_m": end_err.tolist(),
        "collision_free_dense": free.tolist(),
        "min_clearance_dense_m": clearance.tolist(),
    }


# ====================================================================== random scenes (benchmark)
def _draw_layout(layout: str, rng: np.random.Generator) -> dict:
    if layout == "mid":
        return {
            "loop_fraction": float(rng.uniform(0.3, 0.7)),
            "depth": float(rng.uniform(0.0, 0.04)),
            "top": float(rng.uniform(0.0, 0.02)),
            "width": float(rng.uniform(0.08, 0.16)),
            "thickness": float(rng.uniform(0.04, 0.08)),
        }
    p1 = float(rng.uniform(0.82, 0.86))
    return {
        "phases": [p1, p1 + float(rng.uniform(0.05, 0.07))],
        "depth": [float(rng.uniform(-0.01, 0.02)), float(rng.uniform(-0.01, 0.02))],
        "above": float(rng.uniform(-0.02, 0.02)),
        "bottle_radius": float(rng.uniform(0.03, 0.05)),
        "box_size": [float(rng.uniform(0.05, 0.08)), float(rng.uniform(0.06, 0.10)), 0.0],
    }


def endpoint_clearance(robot: Robot, scene: Scene, q: Tensor) -> float:
    """Smallest clearance (m) of the body spheres at configurations q (K, D)."""
    x = robot.kinematics(q, validate=False).positions[..., 1:, :]
    d, _ = scene.signed_distance(x[None])
    return float((d - robot.radii(x)).min())


def random_scenes(scene_cfg, robot: Robot, dist: TrajectoryDistribution, loop, voxel, seed: int, dtype=torch.float64,
                  max_draws: int = 2000):
    """``scene_cfg.trials`` seeded random problems: can positions uniform in the configured box,
    obstacle layouts alternating ``mid``/``end`` with random parameters (:func:`_draw_layout`).
    A draw is kept when the start and goal poses clear every obstacle and the can by
    ``endpoint_clearance`` and the predicted trajectory collides. Returns contexts (B, 3), the
    conditioned distributions (batch B) and the SceneData of each trial."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(scene_cfg.can_low, float), np.asarray(scene_cfg.can_high, float)
    contexts, conds, scenes = [], [], []
    draws = 0
    while len(scenes) < scene_cfg.trials:
        draws += 1
        if draws > max_draws:
            raise RuntimeError(f"random scenes: only {len(scenes)} of {scene_cfg.trials} accepted after {max_draws} draws")
        layout = "mid" if len(scenes) % 2 == 0 else "end"
        ctx = lo + rng.uniform(0, 1, 3) * (hi - lo)
        cond = dist.condition(torch.tensor(ctx[None], dtype=dist.dtype))
        params = _draw_layout(layout, rng)
        can, obs, info = scene_clouds(layout, ctx, cond.mean_ee[0].numpy(), loop, params, seed=int(rng.integers(2**31)))
        sd = build_scene(can, obs, voxel.resolution, voxel.radius, voxel.padding, {"layout": layout, "params": params, "obstacles": info}, dtype)
        ends = torch.stack([cond.mean_q[0, 0], cond.mean_q[0, -1]]).to(dtype)
        if endpoint_clearance(robot, sd.scene, ends) < scene_cfg.endpoint_clearance:
            continue
        if bool(collision_check(robot, sd.scene, cond.mean_q.to(dtype))[0].all()):
            continue
        sd.info["can"] = ctx.tolist()
        contexts.append(ctx)
        conds.append(cond)
        scenes.append(sd)
    from ..distribution import ConditionalDistribution

    return np.stack(contexts), ConditionalDistribution.cat(conds), scenes


# ====================================================================== the experiment
def _np(t: Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


def _single(m: dict) -> dict:
    return {k: (v[0] if isinstance(v, list) else v) for k, v in m.items()}


def _summary(m: dict, winding_min: float, layouts: list[str] | None = None) -> dict:
    from .planar import convergence_summary

    med = lambda k: float(np.median(m[k]))
    out = {
        "trials": len(m["success"]),
        "success_rate": float(np.mean(m["success"])),
        "collision_free_rate": float(np.mean(m["collision_free"])),
        "winding_ok_rate": float(np.mean(np.asarray(m["winding_turns"]) >= winding_min)),
        "joint_limits_ok_rate": float(np.mean(m["joint_limits_ok"])),
        "winding_turns_median": med("winding_turns"),
        "deviation_loop_median": med("deviation_loop"),
        "deviation_end_median": med("deviation_end"),
        "end_error_m_median": med("end_error_m"),
        "smoothness_median": med("smoothness"),
        "min_clearance_m_median": med("min_clearance_m"),
        **convergence_summary(m),
        "wall_time_s": m["wall_time_s"],
    }
    if layouts is not None:
        for lay in sorted(set(layouts)):
            sel = [i for i, l in enumerate(layouts) if l == lay]
            out[f"success_rate_{lay}"] = float(np.mean([m["success"][i] for i in sel]))
            out[f"trials_{lay}"] = len(sel)
    return out


def _plan_batches(robot, cfg_planner, init, scene_list, cond, batch: int, record: bool):
    """Plan B problems in chunks of ``batch``; returns one PlanResult for all (histories padded)."""
    B = init.shape[0]
    parts = []
    for s in range(0, B, batch):
        e = min(B, s + batch)
        scene = scene_list[0].scene if len(scene_list) == 1 else Scene.stack([sd.scene for sd in scene_list[s:e]])
        parts.append(Planner(robot, cfg_planner).plan(init[s:e], scene, cond[s:e], record=record))
    return PlanResult.concat(parts)


def build_problems(cfg, robot: Robot, dtype, device):
    """The experiment's problems: (guide, contexts (B, 3), scene descriptions, initial
    trajectories (B, N, 7): the conditional means)."""
    demos = load_demos(cfg.demos)
    sc = cfg.panda_scene
    kind = _v(sc.kind)
    vox = cfg.voxel
    fit = dict(waypoints=cfg.waypoints, align_smooth=cfg.align_smooth, bandwidth=cfg.bandwidth, cov_floor=cfg.cov_floor,
               features=cfg.align_features, dtype=dtype)
    if kind == "random":
        guide = fit_guide(demos, robot, [list(sc.can_low)], **fit)
        contexts, cond, scenes = random_scenes(sc, robot, guide.dist, guide.loop, vox, cfg.seed, dtype)
        guide = Guide(guide.demos, guide.dist, cond, guide.loop)
    else:
        guide = fit_guide(demos, robot, [list(sc.can)], **fit)
        contexts = np.asarray([list(sc.can)], dtype=np.float64)
        can, obs = load_scene_files(sc.can_cloud, sc.obstacle_cloud)
        info = {"layout": kind, "can": list(sc.can), "can_cloud": sc.can_cloud, "obstacle_cloud": sc.obstacle_cloud}
        described = _find_data(str(sc.obstacle_cloud)).with_suffix(".json")
        if described.is_file():  # written next to the clouds by scripts/make_panda_scenes.py
            info["obstacles"] = json.loads(described.read_text())["obstacles"]
        scenes = [build_scene(can, obs, vox.resolution, vox.radius, vox.padding, info, dtype)]
    init = guide.cond.mean_q.to(device=device, dtype=dtype).contiguous()
    return guide, contexts, scenes, init


def run(cfg, out: Path, progress: bool = True) -> dict:
    """Run the disentangling experiment described by ``cfg`` (a :class:`DisentangleConfig` or its
    DictConfig) and write metrics.json, trajectory.npz, run.rrd and figures into ``out``."""
    from .config import planner_config
    from .planar import plan_metrics, prepare_run, progress_line

    t_start = time.perf_counter()
    out, dtype, device = prepare_run(cfg, out)
    robot = Robot.builtin("panda", finger_opening=cfg.finger_opening)
    guide, contexts, scenes, init = build_problems(cfg, robot, dtype, device)
    sc = cfg.panda_scene
    kind = _v(sc.kind)
    cond = guide.cond
    B = cond.batch_size
    ctx_t = torch.as_tensor(contexts, dtype=dtype)
    main = _v(cfg.planner.method)
    methods = [main] + ([OTHER[main]] if cfg.compare else [])
    record = B == 1 and cfg.rerun
    batch = sc.batch if kind == "random" else 1
    full_scene = scenes[0].scene if B == 1 else Scene.stack([sd.scene for sd in scenes])

    results, metrics = {}, {}
    for m in methods:
        t0 = time.perf_counter()
        res = _plan_batches(robot, planner_config(cfg, m), init, scenes, cond, batch, record)
        wall = time.perf_counter() - t0
        results[m] = res
        met = plan_metrics(robot, res, cond, wall)
        met.update(task_metrics(robot, res, guide, ctx_t, full_scene, cfg.success.winding_min, cfg.success.end_tolerance,
                                cfg.success.check_resolution))
        metrics[m] = met
        if progress:
            print(f"[disentangle] {m:5s} scene={kind} B={B}: success {np.mean(met['success']):.0%}, "
                  f"winding {np.median(met['winding_turns']):.2f} turns, collision-free {np.mean(met['collision_free']):.0%}, "
                  f"{progress_line(met)}, {wall:.1f} s")
    init_met = task_metrics(robot, _as_result(init), guide, ctx_t, full_scene, cfg.success.winding_min, cfg.success.end_tolerance,
                            cfg.success.check_resolution)

    w = cfg.weights
    out_metrics: dict = {
        "planner": main,
        "scene": kind,
        "weights": {"smooth": w.smooth, "obs": w.obs, "demo": w.demo, "man": w.man},
        "loop_phase": list(guide.loop),
        "contexts": contexts.tolist(),
        "obstacles": [sd.info for sd in scenes] if B > 1 else scenes[0].info,
        "spheres": {"can": [len(sd.can_spheres[1]) for sd in scenes], "obstacles": [len(sd.obstacle_spheres[1]) for sd in scenes]},
    }
    if B == 1:
        out_metrics.update(_single(metrics[main]))
        out_metrics["deviation_end_fraction"] = out_metrics["deviation_end"] / max(out_metrics["deviation"], 1e-12)
        out_metrics["initial"] = _single(init_met)
        if cfg.compare:
            other = OTHER[main]
            oth = _single(metrics[other])
            oth["deviation_end_fraction"] = oth["deviation_end"] / max(oth["deviation"], 1e-12)
            out_metrics["comparison"] = {other: oth}
            t, c = _single(metrics["tgo"]), _single(metrics["chomp"])
            # None where CHOMP's value vanishes (its smoothness is ~0 once the loop has collapsed to a straight line)
            out_metrics["ratios_tgo_over_chomp"] = {
                k: (t[k] / c[k] if c[k] > 1e-9 else None) for k in ("deviation", "deviation_loop", "deviation_end", "smoothness")
            }
    else:
        layouts = [sd.info["layout"] for sd in scenes]
        out_metrics.update(metrics[main])
        out_metrics["layouts"] = layouts
        summary = {m: _summary(metrics[m], cfg.success.winding_min, layouts) for m in methods}
        if cfg.compare:
            summary["success_rate_tgo_minus_chomp"] = summary["tgo"]["success_rate"] - summary["chomp"]["success_rate"]
        summary["initial"] = {
            "success_rate": float(np.mean(init_met["success"])),
            "collision_free_rate": float(np.mean(init_met["collision_free_dense"])),
        }
        out_metrics["summary"] = summary
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        if cfg.compare:
            out_metrics["comparison"] = {OTHER[main]: metrics[OTHER[main]]}

    _write_trajectories(out / "trajectory.npz", robot, results, main, guide, contexts)
    if cfg.figures:
        _write_figures(out, robot, guide, scenes[0], results, metrics, kind, contexts[0])
    if cfg.rerun:
        _write_recording(out / "run.rrd", robot, guide, scenes[0], results, contexts[0])
    out_metrics["total_wall_time_s"] = time.perf_counter() - t_start
    (out / "metrics.json").write_text(json.dumps(out_metrics, indent=2))
    return out_metrics


def _as_result(traj: Tensor):
    """A minimal stand-in with ``trajectory`` for :func:`task_metrics` on an unplanned trajectory."""
    return type("Trajectory", (), {"trajectory": traj})()


def _write_trajectories(path: Path, robot: Robot, results: dict, main: str, guide: Guide, contexts) -> None:
    from .planar import write_trajectories

    extra = {"loop_phase": np.asarray(guide.loop), "contexts": np.asarray(contexts), "mean_ee": _np(guide.cond.mean_ee),
             "var_max_ee": _np(guide.cond.var_max_ee)}
    write_trajectories(path, robot, results, main, extra)


def _ee(robot: Robot, traj: Tensor) -> np.ndarray:
    return _np(robot.kinematics(traj, validate=False).positions[..., 0, :])


def plot_fig8(path: Path, paths: dict, can: np.ndarray, obstacles: np.ndarray, context, title: str = "",
              max_points: int = 4000) -> Path:
    """Fig. 8-like figure: TCP paths (tgo red, CHOMP blue, initial prediction magenta) with the
    obstacle (green) and can (orange) point clouds, in a 3-D view and a top view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"tgo": "tab:red", "chomp": "tab:blue", "initial": "m"}
    rng = np.random.default_rng(0)

    def thin(p):
        return p if len(p) <= max_points else p[rng.choice(len(p), max_points, replace=False)]

    obs, cn = thin(obstacles), thin(can)
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if len(obs):
        ax.scatter(obs[:, 0], obs[:, 1], obs[:, 2], s=1, c="tab:green", alpha=0.35, label="obstacles")
    ax.scatter(cn[:, 0], cn[:, 1], cn[:, 2], s=1, c="tab:orange", alpha=0.5, label="can")
    for name, p in paths.items():
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colors.get(name), lw=2 if name != "initial" else 1.5,
                ls="-" if name != "initial" else "--", label=name)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.view_init(elev=28, azim=-130)
    allp = np.concatenate([*paths.values(), cn], 0)
    mid = 0.5 * (allp.min(0) + allp.max(0))
    half = 0.5 * float((allp.max(0) - allp.min(0)).max())
    ax.set_xlim(mid[0] - half, mid[0] + half), ax.set_ylim(mid[1] - half, mid[1] + half), ax.set_zlim(0, 2 * half)
    ax.set_title("(a) 3-D view")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    if len(obs):
        ax2.scatter(obs[:, 0], obs[:, 1], s=1, c="tab:green", alpha=0.3)
    ax2.scatter(cn[:, 0], cn[:, 1], s=1, c="tab:orange", alpha=0.5)
    for name, p in paths.items():
        ax2.plot(p[:, 0], p[:, 1], color=colors.get(name), lw=2 if name != "initial" else 1.5,
                 ls="-" if name != "initial" else "--", label=name)
    ax2.plot(*np.asarray(context)[:2], "k+", ms=10, label="can axis")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]"), ax2.set_ylabel("y [m]")
    ax2.set_title("(b) top view")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _write_figures(out: Path, robot, guide: Guide, sd: SceneData, results: dict, metrics: dict, kind: str, context) -> None:
    from .. import figures

    b = 0
    paths = {m: _ee(robot, r.trajectory[b : b + 1])[0] for m, r in results.items()}
    paths["initial"] = _np(guide.cond.mean_ee[b])
    paths = {k: paths[k] for k in ("initial", *results)}
    title = f"scene '{kind}'" + (" (trial 0)" if kind == "random" else "")
    plot_fig8(out / f"fig8_{kind}.png", paths, sd.can, sd.obstacles, context, title)
    sigma = _np(guide.cond.var_max_ee[b].sqrt())
    figures.plot_deviation_profiles(
        out / f"deviation_{kind}.png", {m: np.asarray(v["deviation_profile"][b]) for m, v in metrics.items()}, sigma,
        title=f"TCP deviation from the prediction, scene '{kind}' (loop phase {guide.loop[0]:.2f}-{guide.loop[1]:.2f})",
    )
    figures.plot_convergence(out / "costs.png", {m: _np(r.cost[b]) for m, r in results.items()}, ylabel="total cost")


def _write_recording(path: Path, robot: Robot, guide: Guide, sd: SceneData, results: dict, context) -> None:
    from ..recording import COLORS, Recording

    demo_ee = _ee(robot, guide.demos.as_tensor(guide.cond.mean_q.dtype))
    with Recording(path, application_id="tgo_disentangle") as rec:
        rec.log_demonstrations(demo_ee)
        rec.log_distribution(guide.cond.mean_ee[0], guide.cond.cov_ee[0], n_sigma=2.0)
        rec.log_points(sd.can, "world/pointcloud/can", color=(240, 150, 20, 255), radii=0.002)
        if len(sd.obstacles):
            rec.log_points(sd.obstacles, "world/pointcloud/obstacles", color=COLORS["points"], radii=0.002)
        rec.log_spheres(*sd.can_spheres, entity="world/spheres/can", color=(245, 200, 140, 255))
        if len(sd.obstacle_spheres[1]):
            rec.log_spheres(*sd.obstacle_spheres, entity="world/spheres/obstacles", color=(150, 210, 160, 255))
        rec.log_path("initial", _np(guide.cond.mean_ee[0]))
        for m, res in results.items():
            rec.log_plan(m, robot, res)
