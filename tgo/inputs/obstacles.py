"""Obstacle inputs: point clouds and YAML primitive files as one scene, and the checks on it.

Obstacle primitive files are YAML, in metres unless ``units`` says otherwise::

    units: m                 # m | cm | mm
    spheres:   [{name: ball, center: [0.5, 0.0, 0.3], radius: 0.05}]
    boxes:     [{name: table, center: [0.5, 0, -0.02], size: [1.0, 1.0, 0.04], rpy: [0, 0, 0]}]
    cylinders: [{name: can, center: [0.5, 0.2, 0.1], radius: 0.04, length: 0.2, axis: [0, 0, 1]}]

(``size`` is the full side lengths; ``half_size`` may be given instead; a box rotation is ``rpy``
(radians, URDF convention) or ``quaternion_wxyz``). The cuRobo/MotionBenchMaker world form
``{cuboid: {name: {dims, pose}}, cylinder: {name: {radius, height, pose}}}`` is read too
(:mod:`tgo.scene.world`). For a planar robot, centres and sizes have 2 coordinates.

Example::

    import torch, tgo
    from tgo.inputs import collisions, load_obstacles
    robot = tgo.Robot.builtin("panda")
    obstacles = load_obstacles(robot, primitives=["table.yaml"])
    collisions(robot, obstacles, torch.tensor(tgo.robot.builtin.PANDA_HOME, dtype=torch.float64))   # [] when clear
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from tgo.scene.clearance import body_clearance
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.core.rotations import rpy_matrix
from tgo.scene.world import obstacle_scene, quaternion_matrix
from tgo.inputs.files import existing_file, input_error, read_yaml

__all__ = [
    "ObstacleSet",
    "load_obstacles",
    "collisions",
    "check_obstacle_units",
    "millimetre_warning",
    "UNITS",
]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# A point cloud (or primitive) farther than this from the robot's base, in metres, is taken as a
# sign of millimetres: no manipulator reaches 20 m.
MM_SUSPICION_M = 20.0
MANY_SPHERES = 5000  # voxel spheres of one point cloud above which a warning suggests a coarser voxel


@dataclasses.dataclass
class ObstacleSet:
    """The obstacles of one plan: a :class:`tgo.Scene`, a label per primitive (per type, in the
    scene's order), the raw point clouds (for recordings) and the warnings met while reading."""

    scene: Scene
    labels: dict[str, list[str]]
    clouds: list[np.ndarray]
    warnings: list[str]

    @property
    def count(self) -> dict[str, int]:
        return {k: len(v) for k, v in self.labels.items()}


def _numbers(value, where: str, count: int | None = None, positive: bool = False) -> np.ndarray:
    if isinstance(value, bool) or value is None:
        input_error(f"{where}: expected numbers, got {value!r}")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        input_error(f"{where}: expected numbers, got {value!r}")
    if a.dtype == object or not np.isfinite(a).all():
        input_error(f"{where}: expected finite numbers, got {value!r}")
    if count is not None and a.shape != ((count,) if count > 0 else ()):
        what = "a single number" if count == 0 else f"a list of {count} number{'s' if count != 1 else ''}"
        input_error(f"{where}: expected {what}, got {value!r}")
    if positive and (a <= 0).any():
        input_error(f"{where}: expected positive values, got {value!r}")
    return a


def _entries(data: dict, key: str, where: str) -> list[dict]:
    items = data.get(key) or []
    if not isinstance(items, list):
        input_error(f"{where}: '{key}' must be a list of obstacles, got {type(items).__name__}")
    for i, e in enumerate(items):
        if not isinstance(e, dict):
            input_error(f"{where}: {key}[{i}]: expected a mapping, got {type(e).__name__}")
    return items


_PRIMITIVE_KEYS = {
    "spheres": {"name", "center", "radius"},
    "boxes": {"name", "center", "size", "half_size", "rpy", "quaternion_wxyz"},
    "cylinders": {"name", "center", "radius", "length", "axis"},
}


def _tgo_primitives(data: dict, where: str, P: int, scale: float) -> tuple[list[Scene], dict[str, list[str]]]:
    parts, labels = [], {}
    for key, allowed in _PRIMITIVE_KEYS.items():
        items = _entries(data, key, where)
        names = []
        for i, e in enumerate(items):
            unknown = sorted(set(e) - allowed)
            if unknown:
                input_error(f"{where}: {key}[{i}]: unknown key(s) {unknown}, expected some of {sorted(allowed)}")
            names.append(str(e.get("name", f"{key[:-1] if key != 'boxes' else 'box'} {i}")))
        if not items:
            continue
        w = lambda i, k: f"{where}: {key}[{i}] ('{names[i]}'): {k}"
        need = lambda i, e, k: e[k] if k in e else input_error(f"{where}: {key}[{i}] ('{names[i]}'): missing key '{k}'")
        c = np.stack([_numbers(need(i, e, "center"), w(i, "center"), P) for i, e in enumerate(items)]) * scale
        if key == "spheres":
            r = np.array([_numbers(need(i, e, "radius"), w(i, "radius"), 0, True) for i, e in enumerate(items)]) * scale
            parts.append(Scene.spheres(torch.as_tensor(c), torch.as_tensor(r)))
            labels["sphere"] = [f"sphere '{n}'" for n in names]
        elif key == "boxes":
            h, R = [], []
            for i, e in enumerate(items):
                if ("size" in e) == ("half_size" in e):
                    input_error(f"{where}: boxes[{i}] ('{names[i]}'): give one of 'size' (full side lengths) or 'half_size'")
                s = _numbers(e.get("size", e.get("half_size")), w(i, "size" if "size" in e else "half_size"), P, True)
                h.append(s / 2 if "size" in e else s)
                if "rpy" in e and "quaternion_wxyz" in e:
                    input_error(f"{where}: boxes[{i}] ('{names[i]}'): give one of 'rpy' or 'quaternion_wxyz'")
                if P == 2:
                    if "quaternion_wxyz" in e:
                        input_error(f"{where}: boxes[{i}] ('{names[i]}'): a planar box takes 'rpy: [angle]', not a quaternion")
                    a = float(_numbers(e.get("rpy", [0.0]), w(i, "rpy"), 1)[0])
                    R.append(np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]))
                elif "quaternion_wxyz" in e:
                    try:
                        R.append(quaternion_matrix(_numbers(e["quaternion_wxyz"], w(i, "quaternion_wxyz"), 4),
                                                   w(i, "quaternion_wxyz")).numpy())
                    except ValueError as exc:
                        input_error(str(exc))
                else:
                    R.append(rpy_matrix(_numbers(e.get("rpy", [0, 0, 0]), w(i, "rpy"), 3)))
            parts.append(Scene.boxes(torch.as_tensor(c), torch.as_tensor(np.stack(h) * scale), torch.as_tensor(np.stack(R))))
            labels["box"] = [f"box '{n}'" for n in names]
        else:
            if P != 3:
                input_error(f"{where}: cylinders are 3-D obstacles; robot task space is {P}-D (use spheres or boxes)")
            r = np.array([_numbers(need(i, e, "radius"), w(i, "radius"), 0, True) for i, e in enumerate(items)]) * scale
            L = np.array([_numbers(need(i, e, "length"), w(i, "length"), 0, True) for i, e in enumerate(items)]) * scale
            ax = []
            for i, e in enumerate(items):
                a = _numbers(e.get("axis", [0, 0, 1]), w(i, "axis"), 3)
                if np.linalg.norm(a) < 1e-9:
                    input_error(f"{w(i, 'axis')}: expected a nonzero direction, got {a.tolist()}")
                ax.append(a / np.linalg.norm(a))
            parts.append(Scene.cylinders(torch.as_tensor(c), torch.as_tensor(r), torch.as_tensor(L / 2), torch.as_tensor(np.stack(ax))))
            labels["cylinder"] = [f"cylinder '{n}'" for n in names]
    return parts, labels


def _world_primitives(data: dict, where: str, P: int, scale: float) -> tuple[list[Scene], dict[str, list[str]]]:
    """The cuRobo / MotionBenchMaker world form {cuboid: {name: {dims, pose}}, cylinder: {...}}."""

    if P != 3:
        input_error(f"{where}: the cuboid/cylinder world form is 3-D; robot task space is {P}-D")
    try:
        scene, names = obstacle_scene(data, where)
    except ValueError as exc:
        input_error(str(exc))
    if scale != 1.0:
        scene = _scaled(scene, scale)
    labels, k = {}, 0
    for kind, key in (("box", "cuboid"), ("cylinder", "cylinder")):
        group = data.get(key) or {}
        if group:
            labels[kind] = [f"{key} '{n}'" for n in names[k : k + len(group)]]
            k += len(group)
    return [scene], labels


def _scaled(scene: Scene, s: float) -> Scene:
    lengths = {"centers", "radii", "half_sizes", "half_lengths"}
    return Scene({k: {n: t * s if n in lengths else t for n, t in p.items()} for k, p in scene.primitives.items()}, scene.dim)


def load_primitives(path: Path, P: int, units: str | None) -> tuple[list[Scene], dict[str, list[str]], float]:
    where = f"obstacles: {path}"
    data = read_yaml(path, "obstacles")
    if data is None:
        input_error(f"{where}: the file is empty")
    if not isinstance(data, dict):
        input_error(f"{where}: expected a mapping with 'spheres', 'boxes' and/or 'cylinders', got {type(data).__name__}")
    unit = data.get("units", units or "m")
    if unit not in UNITS:
        input_error(f"{where}: units: expected one of {list(UNITS)}, got {unit!r}")
    scale = UNITS[unit]
    keys = set(data) - {"units"}
    world = {"cuboid", "cylinder", "mesh", "sphere", "capsule"}
    if keys & world and not keys & set(_PRIMITIVE_KEYS):
        if keys - {"cuboid", "cylinder"}:
            input_error(f"{where}: unsupported obstacle type(s) {sorted(keys - {'cuboid', 'cylinder'})}, expected 'cuboid' and 'cylinder'")
        parts, labels = _world_primitives(data, where, P, scale)
    else:
        unknown = sorted(keys - set(_PRIMITIVE_KEYS))
        if unknown:
            input_error(f"{where}: unknown key(s) {unknown}, expected 'units', 'spheres', 'boxes', 'cylinders'")
        parts, labels = _tgo_primitives(data, where, P, scale)
    if not parts:
        input_error(f"{where}: the file lists no obstacles")
    return parts, labels, scale


def millimetre_warning(points: np.ndarray, what: str, hint: str) -> str | None:
    """A warning when coordinates said to be metres reach farther than MM_SUSPICION_M from the
    origin (no manipulator reaches 20 m, a millimetre cloud of a table top does)."""
    far = float(np.abs(points).max()) if points.size else 0.0
    if far <= MM_SUSPICION_M:
        return None
    return f"{what} reach{'es' if what.startswith('point cloud') else ''} {far:.4g} m from the origin: it looks like millimetres; {hint}"


def load_obstacles(
    robot: Robot,
    point_clouds: Sequence[str | Path] = (),
    primitives: Sequence[str | Path] = (),
    voxel: float = 0.02,
    units: str = "m",
) -> ObstacleSet:
    """One scene from point-cloud files (``.ply``, ``.pcd``, ``.xyz``/``.txt``/``.csv``, each
    covered by voxel spheres of side ``voxel`` m) and YAML primitive files. ``units`` is the
    point clouds' unit (and the primitive files' default); a cloud or primitive more than
    20 m from the origin with ``units="m"`` gets a warning that it looks like millimetres."""
    from tgo.scene.pointcloud import load_point_cloud, voxel_spheres

    if units not in UNITS:
        input_error(f"obstacles: units: expected one of {list(UNITS)}, got {units!r}")
    if not (isinstance(voxel, (int, float)) and math.isfinite(voxel) and voxel > 0):
        input_error(f"obstacles: expected a voxel size > 0 (m), got {voxel!r}")
    P = robot.task_dim
    parts: list[Scene] = []
    labels: dict[str, list[str]] = {}
    clouds, warnings = [], []

    def add(kind_labels: dict[str, list[str]]):
        for k, v in kind_labels.items():
            labels.setdefault(k, []).extend(v)

    for p in map(Path, point_clouds):
        existing_file(p, "point cloud")
        try:
            pts = load_point_cloud(p)
        except ValueError as exc:
            if str(exc).startswith("point cloud:"):
                input_error(str(exc))
            input_error(f"point cloud: {p}: cannot read it ({exc})")
        except Exception as exc:  # numpy, trimesh and the PCD reader raise many kinds
            input_error(f"point cloud: {p}: cannot read it ({type(exc).__name__}: {exc})")
        if len(pts) == 0:
            input_error(f"point cloud: {p}: the file holds no (finite) points")
        pts = pts * UNITS[units]
        if units == "m" and (w := millimetre_warning(pts, f"point cloud {p}", "pass --units mm if it is")):
            warnings.append(w)
        pts = pts[:, list(robot.task_axes)]
        centers, radii = voxel_spheres(pts, voxel)
        if len(radii) > MANY_SPHERES:
            warnings.append(f"point cloud {p} becomes {len(radii)} voxel spheres at --voxel {voxel:g}: planning time grows "
                            "with the sphere count; crop the cloud to the workspace or use a larger --voxel")
        parts.append(Scene.spheres(torch.as_tensor(centers), torch.as_tensor(radii)))
        add({"sphere": [f"point-cloud sphere {i} of {p.name} at {np.round(c, 3).tolist()}" for i, c in enumerate(centers)]})
        clouds.append(pts)
    for p in map(Path, primitives):
        sc, lb, scale = load_primitives(p, P, None if units == "m" else units)
        centres = np.concatenate([prm["centers"].reshape(-1, P).numpy() for sc_ in sc for prm in sc_.primitives.values()])
        if scale == 1.0 and (w := millimetre_warning(centres, f"obstacles {p}", "add 'units: mm' to the file if they are")):
            warnings.append(w)
        parts += sc
        add(lb)
    if not parts:
        scene = Scene.empty(P)
    else:
        scene = Scene.merge(parts)
    return ObstacleSet(scene, labels, clouds, warnings)


# A scene whose nearest obstacle lies farther than this many reaches of the robot from its base
# cannot touch the robot: taken as a unit mistake unless the user gave --units.
UNIT_CHECK_REACHES = 2.0


def check_obstacle_units(robot: Robot, obstacles: ObstacleSet, point_clouds: Sequence[str | Path] = (),
                         primitives: Sequence[str | Path] = ()) -> None:
    """InputError when obstacles were given but none lies within ``UNIT_CHECK_REACHES`` times
    the robot's reach (:meth:`tgo.Robot.reach`) of its base: such a scene cannot touch the robot,
    which is the mark of coordinates in millimetres or centimetres read as metres. The message
    names the likely unit and the flag or key that fixes it (the CLI skips this check when
    ``--units`` is given explicitly)."""
    if not any(obstacles.count.values()):
        return
    base = robot.tree.origins[0, :3, 3].to(torch.float64)[list(robot.task_axes)]
    d, _ = obstacles.scene.to(dtype=torch.float64).signed_distance(base.reshape(1, 1, -1))
    nearest, reach = float(d.min()), robot.reach()
    if nearest <= UNIT_CHECK_REACHES * reach:
        return
    ratio = nearest / reach
    unit = "millimetres" if ratio >= 100 else "centimetres" if ratio >= 10 else None
    sources = [f"point cloud{'s' if len(point_clouds) > 1 else ''} {', '.join(str(p) for p in point_clouds)}"] if point_clouds else []
    sources += [f"obstacle file{'s' if len(primitives) > 1 else ''} {', '.join(str(p) for p in primitives)}"] if primitives else []
    guess = (f"the coordinates look like {unit} read as metres: pass --units {'mm' if unit == 'millimetres' else 'cm'} "
             f"for a point cloud, or write 'units: {'mm' if unit == 'millimetres' else 'cm'}' in an obstacle YAML"
             if unit else "the obstacles may be given in another frame than the robot's base")
    input_error(f"obstacles: the nearest obstacle ({' and '.join(sources)}) is {nearest:.4g} m from the base of robot "
          f"'{robot.name}', more than {UNIT_CHECK_REACHES:g}x its reach ({reach:.3g} m), so none can touch the robot; "
          f"{guess}; pass --units m to plan with them as they are")


# ====================================================================== collisions
def _one_per_batch(params: dict[str, Tensor]) -> dict[str, Tensor]:
    """(1, K, ...) primitive parameters -> (K, 1, ...): a batch of K one-primitive scenes."""
    return {n: t.transpose(0, 1) for n, t in params.items()}


def collisions(robot: Robot, obstacles: ObstacleSet, q: Tensor, limit: int = 5) -> list[str]:
    """Descriptions of the body spheres of configuration ``q`` (D,) that touch or penetrate an
    obstacle (signed distance minus sphere radius <= 0), deepest first, at most ``limit``."""
    scene = obstacles.scene
    x = robot.kinematic_state(q.reshape(1, -1).to(torch.float64), validate=False).positions[0, 1:]  # (U, P)
    radii = robot.radii(x)
    hits = []
    for kind, params in scene.primitives.items():
        K = params["valid"].shape[1]
        if K == 0:
            continue
        per = Scene({kind: _one_per_batch(params)}, scene.dim)
        pen, _ = body_clearance(robot, per, x[None].expand(K, -1, -1))  # (K, U)
        for k, u in (pen <= 0).nonzero().tolist():
            hits.append((float(pen[k, u]), k, u, kind))
    hits.sort()
    out = []
    for depth, k, u, kind in hits[:limit]:
        link = robot.body.links[u]
        index = u - robot.body.links.index(link)
        out.append(f"body sphere {index} on link '{link}' (radius {float(radii[u]):.3g} m) and "
                   f"{obstacles.labels[kind][k]} (penetration {-depth:.3g} m)")
    if len(hits) > limit:
        out.append(f"... and {len(hits) - limit} more contacts")
    return out
