"""MotionBenchMaker problems (the robometrics / cuRobo YAML form) as tgo scenes.

A MotionBenchMaker file maps a problem-set name to a list of problems; each problem has a
``start`` joint configuration, a list ``goal_ik`` of joint goals that reach ``goal_pose``
(``position_xyz`` and ``quaternion_wxyz`` of the hand) and ``obstacles`` in the cuRobo world form
(:mod:`tgo.scene.world`), in the robot's base frame. :func:`load_motionbenchmaker` turns every problem
into a :class:`BenchmarkProblem` whose ``scene`` is that world as one :class:`tgo.Scene`.

Links that cannot move (the Panda's ``panda_link0``, which rests on ``cube_robot_stand``) carry no
body spheres in :class:`tgo.Robot`. The Panda's ``panda_link1`` moves, but only spins about
joint 1's axis, and every sphere tgo derives for it lies on that axis (as does the sphere at the
origin of ``panda_link2``): those spheres never move either, and the lowest ones reach 9 cm into
``cube_robot_stand`` in every configuration. :func:`without_immobile_spheres` drops spheres whose
position no joint can change, the same rule applied per sphere instead of per link; use that
robot for these benchmarks, or every problem is in collision from the start.

Example::

    import torch, tgo
    from tgo.scene.motionbenchmaker import load_motionbenchmaker, without_immobile_spheres
    from tgo.core.trajectory import straight_line
    problems = load_motionbenchmaker(tgo.data_path("motionbenchmaker/bookshelf_small_panda.yaml"))
    p = problems[0]                                   # p.name == "bookshelf_small_panda/0"
    robot = without_immobile_spheres(tgo.Robot.builtin("panda"))
    init = straight_line(p.start, p.goal_ik[0], 64)   # (1, 64, 7)
    result = tgo.Planner(robot, tgo.PlannerConfig(method="chomp")).plan(init, p.scene)
    success = bool(result.collision_free & result.within_limits)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch
import yaml
from torch import Tensor

from tgo.scene.clearance import configuration_clearance
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.scene.world import finite_numbers, obstacle_scene, quaternion_matrix, required

__all__ = [
    "BenchmarkProblem",
    "load_motionbenchmaker",
    "immobile_spheres",
    "without_immobile_spheres",
    "clamp_to_limits",
    "clearest_goal",
]


@dataclasses.dataclass
class BenchmarkProblem:
    """One planning problem: go from ``start`` to any configuration of ``goal_ik`` in ``scene``."""

    name: str  # "<set>/<index>", e.g. "bookshelf_small_panda/0"
    start: Tensor  # (D,) radians
    goal_ik: Tensor  # (G, D) joint goals reaching goal_pose
    goal_pose: Tensor  # (7,) x y z qw qx qy qz of the goal frame (quaternion normalized)
    scene: Scene  # batch 1, 3-D: boxes and cylinders
    obstacle_names: tuple[str, ...] = ()  # boxes first, then cylinders, in the scene's order
    goal_frame: str | None = None
    world_frame: str | None = None


def immobile_spheres(robot: Robot, samples: int = 64, tol: float = 1e-9, seed: int = 0):
    """Boolean mask (U,) numpy of the body spheres whose centre stays within ``tol`` metres of
    one point over ``samples`` random configurations inside the joint limits (spheres on a
    joint's axis whose link no other joint moves): they cannot react to an obstacle."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.limits(torch.zeros((), dtype=torch.float64))
    q = lo + (hi - lo) * torch.rand(int(samples), robot.dof, generator=g, dtype=torch.float64)
    x, _ = robot.sphere_centers(q)  # (S, U, P)
    spread = torch.linalg.vector_norm(x - x[:1], dim=-1).amax(0)  # (U,)
    return (spread <= tol).numpy()


def without_immobile_spheres(robot: Robot, **options) -> Robot:
    """The same robot without the spheres of :func:`immobile_spheres` (``options`` go there);
    the robot itself if there are none."""
    mask = immobile_spheres(robot, **options)
    if not mask.any():
        return robot
    if mask.all():
        raise ValueError(f"robot '{robot.name}': every body sphere is immobile")
    return Robot(robot.urdf, robot.end_effector_link, robot.body.subset(~mask), robot.task_axes, robot.ee_offset, robot.name)


def _problem(set_name: str, index: int, entry: Any) -> BenchmarkProblem:
    name = f"{set_name}/{index}"
    where = f"motionbenchmaker {name}"
    start = finite_numbers(required(entry, "start", where), f"{where}: start")
    if start.ndim != 1 or start.numel() == 0:
        raise ValueError(f"{where}: start: expected a list of joint values, got shape {tuple(start.shape)}")
    goals = required(entry, "goal_ik", where)
    if not isinstance(goals, list) or not goals:
        raise ValueError(f"{where}: goal_ik: expected a non-empty list of joint configurations, got {goals!r}")
    goal_ik = torch.stack([finite_numbers(g, f"{where}: goal_ik[{i}]", start.numel()) for i, g in enumerate(goals)])

    gp = required(entry, "goal_pose", where)
    pos = finite_numbers(required(gp, "position_xyz", f"{where}: goal_pose"), f"{where}: goal_pose.position_xyz", 3)
    quat = finite_numbers(required(gp, "quaternion_wxyz", f"{where}: goal_pose"), f"{where}: goal_pose.quaternion_wxyz", 4)
    quaternion_matrix(quat, f"{where}: goal_pose.quaternion_wxyz")  # validates the norm
    goal_pose = torch.cat([pos, quat / torch.linalg.vector_norm(quat)])

    scene, names = obstacle_scene(required(entry, "obstacles", where) or {}, where)
    frame = gp.get("frame") if isinstance(gp, dict) else None
    return BenchmarkProblem(name, start, goal_ik, goal_pose, scene, tuple(names), frame, entry.get("world_frame"))


def load_motionbenchmaker(path: str | Path) -> list[BenchmarkProblem]:
    """Every problem of a MotionBenchMaker YAML file (``{set name: [problem, ...]}``, read with
    ``yaml.safe_load``), in file order, as :class:`BenchmarkProblem` s named ``"<set>/<index>"``.
    Tensors are float64 on the CPU. Raises ValueError for a missing file, a missing key, a
    quaternion whose norm is off 1 by more than :data:`tgo.scene.world.QUATERNION_TOLERANCE`, or an obstacle type
    other than ``cuboid`` and ``cylinder``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"motionbenchmaker: file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"motionbenchmaker: {path}: not valid YAML ({e})") from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f"motionbenchmaker: {path}: expected a mapping {{set name: [problems]}}, got {type(data).__name__}")
    problems = []
    for set_name, entries in data.items():
        if not isinstance(entries, list):
            raise ValueError(f"motionbenchmaker: {path}: set '{set_name}': expected a list of problems, got {type(entries).__name__}")
        problems += [_problem(str(set_name), i, e) for i, e in enumerate(entries)]
    return problems


def clamp_to_limits(q: Tensor, robot: Robot, tol: float = 1e-6) -> Tensor:
    """``q`` (..., D) clamped into the robot's joint limits where it lies outside by at most
    ``tol`` rad (the YAML files store float32 values, which can round past a limit by ~5e-9);
    a larger violation is left alone, so the planner reports it."""
    lo, hi = robot.limits(q)
    near = ((q >= lo - tol) & (q <= hi + tol)).all(-1, keepdim=True)
    return torch.where(near, torch.maximum(torch.minimum(q, hi), lo), q)


def clearest_goal(problem: "BenchmarkProblem", robot: Robot) -> tuple[int, float]:
    """Index of the ``goal_ik`` configuration with the largest body-sphere clearance in the
    problem's scene, and that clearance (m; negative if every goal is in collision)."""
    q = problem.goal_ik.to(robot.lower)
    clearance = configuration_clearance(robot, problem.scene.to(dtype=q.dtype), q[None])[0].amin(-1)  # (G,)
    i = int(clearance.argmax())
    return i, float(clearance[i])
