"""MotionBenchMaker problems (the robometrics / cuRobo YAML form) as tgo scenes.

A MotionBenchMaker file maps a problem-set name to a list of problems; each problem has a
``start`` joint configuration, a list ``goal_ik`` of joint goals that reach ``goal_pose``
(``position_xyz`` and ``quaternion_wxyz`` of the hand) and ``obstacles``: ``cuboid`` entries
(``dims`` = full side lengths, ``pose`` = x y z qw qx qy qz) and ``cylinder`` entries
(``radius``, ``height`` = full length along the local z axis, same ``pose`` form), all in the
robot's base frame. :func:`load_motionbenchmaker` turns every problem into a
:class:`BenchmarkProblem` whose ``scene`` holds the cuboids as oriented boxes (half sizes
``dims / 2``, rotation columns = box axes) and the cylinders with ``half_lengths = height / 2``
and axis = the rotated +z, merged into one :class:`tgo.Scene`.

Links that cannot move (the Panda's ``panda_link0``, which rests on ``cube_robot_stand``) carry no
body spheres in :class:`tgo.Robot`. The Panda's ``panda_link1`` moves, but only spins about
joint 1's axis, and every sphere tgo derives for it lies on that axis (as does the sphere at the
origin of ``panda_link2``): those spheres never move either, and the lowest ones reach 9 cm into
``cube_robot_stand`` in every configuration. :func:`without_immobile_spheres` drops spheres whose
position no joint can change, the same rule applied per sphere instead of per link; use that
robot for these benchmarks, or every problem is in collision from the start.

Example::

    import torch, tgo
    from tgo.benchmarks import load_motionbenchmaker, straight_line, without_immobile_spheres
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

from .robot import Robot
from .scene import Scene

__all__ = [
    "BenchmarkProblem",
    "load_motionbenchmaker",
    "quaternion_matrix",
    "straight_line",
    "immobile_spheres",
    "without_immobile_spheres",
    "QUATERNION_TOLERANCE",
    "clamp_to_limits",
    "clearest_goal",
]

QUATERNION_TOLERANCE = 1e-3  # |‖q‖ − 1| above this is an error; below it q is normalized
OBSTACLE_TYPES = ("cuboid", "cylinder")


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


def quaternion_matrix(wxyz, what: str = "quaternion") -> Tensor:
    """Rotation matrix (3, 3) float64 of a quaternion (w, x, y, z); its columns are the rotated
    x, y, z axes. A norm off 1 by more than :data:`QUATERNION_TOLERANCE` raises ValueError;
    smaller deviations are normalized away."""
    q = torch.as_tensor(wxyz, dtype=torch.float64).reshape(-1)
    if q.numel() != 4 or not torch.isfinite(q).all():
        raise ValueError(f"{what}: expected 4 finite values (w, x, y, z), got {q.tolist()}")
    n = float(torch.linalg.vector_norm(q))
    if abs(n - 1.0) > QUATERNION_TOLERANCE:
        raise ValueError(
            f"{what}: expected a unit quaternion (w, x, y, z), got norm {n:.6g} "
            f"(|norm - 1| = {abs(n - 1):.3g} > tolerance {QUATERNION_TOLERANCE:g}): {q.tolist()}"
        )
    w, x, y, z = (q / n).tolist()
    return torch.tensor(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        dtype=torch.float64,
    )


def straight_line(start: Tensor, goal: Tensor, num_waypoints: int) -> Tensor:
    """Joint-space straight line (1, N, D) from ``start`` (D,) to ``goal`` (D,), endpoints
    included (a (1, D) start and goal are accepted too)."""
    start, goal = torch.as_tensor(start), torch.as_tensor(goal)
    start = start.reshape(-1)
    goal = goal.reshape(-1).to(start)
    if start.shape != goal.shape:
        raise ValueError(f"straight_line: expected start and goal of one shape (D,), got {tuple(start.shape)}, {tuple(goal.shape)}")
    if int(num_waypoints) < 2:
        raise ValueError(f"straight_line: expected num_waypoints >= 2, got {num_waypoints}")
    s = torch.linspace(0.0, 1.0, int(num_waypoints), dtype=start.dtype, device=start.device)
    return (start[None, :] + s[:, None] * (goal - start)[None, :])[None]


def immobile_spheres(robot: Robot, samples: int = 64, tol: float = 1e-9, seed: int = 0):
    """Boolean mask (U,) numpy of the body spheres whose centre stays within ``tol`` metres of
    one point over ``samples`` random configurations inside the joint limits (spheres on a
    joint's axis whose link no other joint moves): they cannot react to an obstacle."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.limits(torch.zeros((), dtype=torch.float64))
    q = lo + (hi - lo) * torch.rand(int(samples), robot.dof, generator=g, dtype=torch.float64)
    x, _ = robot.body_points(q)  # (S, U, P)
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
    ee_offset = robot._point_offsets[0].tolist()  # row 0 of the point offsets is the end effector's
    return Robot(robot._urdf, robot.end_effector_link, robot.body.subset(~mask), robot.task_axes, ee_offset, robot.name)


# ---------------------------------------------------------------------- parsing helpers
def _get(d: Any, key: str, where: str):
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping with key '{key}', got {type(d).__name__}")
    if key not in d:
        raise ValueError(f"{where}: missing key '{key}' (has {sorted(map(str, d))})")
    return d[key]


def _floats(value, where: str, count: int | None = None) -> Tensor:
    try:
        t = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{where}: expected numbers, got {value!r}") from None
    if not torch.isfinite(t).all():
        raise ValueError(f"{where}: expected finite numbers, got {value!r}")
    if count is not None and (t.ndim != 1 or t.numel() != count):
        raise ValueError(f"{where}: expected {count} numbers, got {value!r}")
    return t


def _pose(value, where: str) -> tuple[Tensor, Tensor]:
    """(position (3,), rotation (3, 3)) of a 'x y z qw qx qy qz' pose."""
    p = _floats(value, f"{where}: pose (x y z qw qx qy qz)", 7)
    return p[:3], quaternion_matrix(p[3:], f"{where}: pose quaternion (w x y z)")


def _positive(value, where: str, count: int | None = None) -> Tensor:
    t = _floats(value, where, count)
    if (t <= 0).any():
        raise ValueError(f"{where}: expected positive lengths, got {t.tolist()}")
    return t


def obstacle_scene(obstacles: Any, where: str) -> tuple[Scene, list[str]]:
    """A :class:`tgo.Scene` and the obstacle names (cuboids first, then cylinders, in file
    order) of a world mapping ``{cuboid: {name: {dims, pose}}, cylinder: {name: {radius,
    height, pose}}}`` (cuRobo / MotionBenchMaker form; poses are x y z qw qx qy qz)."""
    if not isinstance(obstacles, dict):
        raise ValueError(f"{where}: obstacles: expected a mapping type -> {{name: spec}}, got {type(obstacles).__name__}")
    unknown = sorted(str(k) for k in obstacles if k not in OBSTACLE_TYPES)
    if unknown:
        raise ValueError(f"{where}: unknown obstacle type(s) {unknown}, expected one of {list(OBSTACLE_TYPES)}")

    parts, names = [], []
    cuboids = obstacles.get("cuboid") or {}
    cylinders = obstacles.get("cylinder") or {}
    for kind, group in (("cuboid", cuboids), ("cylinder", cylinders)):
        if not isinstance(group, dict):
            raise ValueError(f"{where}: obstacles.{kind}: expected a mapping name -> spec, got {type(group).__name__}")
    if cuboids:
        c, h, R = [], [], []
        for oname, spec in cuboids.items():
            w = f"{where}: cuboid '{oname}'"
            dims = _positive(_get(spec, "dims", w), f"{w}: dims", 3)
            p, rot = _pose(_get(spec, "pose", w), w)
            c.append(p)
            h.append(dims / 2)
            R.append(rot)
            names.append(str(oname))
        parts.append(Scene.boxes(torch.stack(c), torch.stack(h), torch.stack(R)))
    if cylinders:
        c, r, hl, ax = [], [], [], []
        for oname, spec in cylinders.items():
            w = f"{where}: cylinder '{oname}'"
            radius = _positive(_get(spec, "radius", w), f"{w}: radius")
            height = _positive(_get(spec, "height", w), f"{w}: height")
            if radius.ndim or height.ndim:
                raise ValueError(f"{w}: expected a single radius and height, got {radius.tolist()}, {height.tolist()}")
            p, rot = _pose(_get(spec, "pose", w), w)
            c.append(p)
            r.append(radius)
            hl.append(height / 2)
            ax.append(rot[:, 2])
            names.append(str(oname))
        parts.append(Scene.cylinders(torch.stack(c), torch.stack(r), torch.stack(hl), torch.stack(ax)))
    scene = Scene.merge(parts) if parts else Scene.empty(3)
    return scene, names


def _problem(set_name: str, index: int, entry: Any) -> BenchmarkProblem:
    name = f"{set_name}/{index}"
    where = f"motionbenchmaker {name}"
    start = _floats(_get(entry, "start", where), f"{where}: start")
    if start.ndim != 1 or start.numel() == 0:
        raise ValueError(f"{where}: start: expected a list of joint values, got shape {tuple(start.shape)}")
    goals = _get(entry, "goal_ik", where)
    if not isinstance(goals, list) or not goals:
        raise ValueError(f"{where}: goal_ik: expected a non-empty list of joint configurations, got {goals!r}")
    goal_ik = torch.stack([_floats(g, f"{where}: goal_ik[{i}]", start.numel()) for i, g in enumerate(goals)])

    gp = _get(entry, "goal_pose", where)
    pos = _floats(_get(gp, "position_xyz", f"{where}: goal_pose"), f"{where}: goal_pose.position_xyz", 3)
    quat = _floats(_get(gp, "quaternion_wxyz", f"{where}: goal_pose"), f"{where}: goal_pose.quaternion_wxyz", 4)
    quaternion_matrix(quat, f"{where}: goal_pose.quaternion_wxyz")  # validates the norm
    goal_pose = torch.cat([pos, quat / torch.linalg.vector_norm(quat)])

    scene, names = obstacle_scene(_get(entry, "obstacles", where) or {}, where)
    frame = gp.get("frame") if isinstance(gp, dict) else None
    return BenchmarkProblem(name, start, goal_ik, goal_pose, scene, tuple(names), frame, entry.get("world_frame"))


def load_motionbenchmaker(path: str | Path) -> list[BenchmarkProblem]:
    """Every problem of a MotionBenchMaker YAML file (``{set name: [problem, ...]}``, read with
    ``yaml.safe_load``), in file order, as :class:`BenchmarkProblem` s named ``"<set>/<index>"``.
    Tensors are float64 on the CPU. Raises ValueError for a missing file, a missing key, a
    quaternion whose norm is off 1 by more than :data:`QUATERNION_TOLERANCE`, or an obstacle type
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
    x = robot.kinematics(problem.goal_ik.to(robot.lower), validate=False).positions[:, 1:]  # (G, U, 3)
    d, _ = problem.scene.to(dtype=x.dtype).signed_distance(x[None])
    clearance = (d[0] - robot.radii(x)).amin(-1)  # (G,)
    i = int(clearance.argmax())
    return i, float(clearance[i])
