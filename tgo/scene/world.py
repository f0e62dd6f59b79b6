"""The cuRobo / MotionBenchMaker world form of obstacles, read into a :class:`tgo.Scene`.

A world maps an obstacle type to ``{name: spec}``: ``cuboid`` entries (``dims`` = full side
lengths, ``pose`` = x y z qw qx qy qz) and ``cylinder`` entries (``radius``, ``height`` = full length
along the local z axis, same ``pose`` form). :func:`obstacle_scene` holds the cuboids as oriented
boxes (half sizes ``dims / 2``, rotation columns = box axes) and the cylinders with
``half_lengths = height / 2`` and axis = the rotated +z, merged into one scene. MotionBenchMaker
problems (:mod:`tgo.scene.motionbenchmaker`) and obstacle files (:mod:`tgo.inputs`) both read it.

Example::

    from tgo.scene.world import obstacle_scene, quaternion_matrix
    world = {"cuboid": {"table": {"dims": [1.0, 1.0, 0.04], "pose": [0.5, 0, -0.02, 1, 0, 0, 0]}},
             "cylinder": {"can": {"radius": 0.04, "height": 0.2, "pose": [0.5, 0.2, 0.1, 1, 0, 0, 0]}}}
    scene, names = obstacle_scene(world, "example")      # names == ["table", "can"]
    quaternion_matrix([1.0, 0.0, 0.0, 0.0])              # identity (3, 3)
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from tgo.scene.scene import Scene

__all__ = ["obstacle_scene", "quaternion_matrix", "required", "finite_numbers", "QUATERNION_TOLERANCE", "OBSTACLE_TYPES"]

QUATERNION_TOLERANCE = 1e-3  # |‖q‖ − 1| above this is an error; below it q is normalized
OBSTACLE_TYPES = ("cuboid", "cylinder")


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


def required(d: Any, key: str, where: str):
    """``d[key]``; a ValueError naming ``where`` when ``d`` is not a mapping or lacks ``key``."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping with key '{key}', got {type(d).__name__}")
    if key not in d:
        raise ValueError(f"{where}: missing key '{key}' (has {sorted(map(str, d))})")
    return d[key]


def finite_numbers(value, where: str, count: int | None = None) -> Tensor:
    """``value`` as a float64 tensor of finite numbers (``count`` of them in one row, if given)."""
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
    p = finite_numbers(value, f"{where}: pose (x y z qw qx qy qz)", 7)
    return p[:3], quaternion_matrix(p[3:], f"{where}: pose quaternion (w x y z)")


def _positive(value, where: str, count: int | None = None) -> Tensor:
    t = finite_numbers(value, where, count)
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
            dims = _positive(required(spec, "dims", w), f"{w}: dims", 3)
            p, rot = _pose(required(spec, "pose", w), w)
            c.append(p)
            h.append(dims / 2)
            R.append(rot)
            names.append(str(oname))
        parts.append(Scene.boxes(torch.stack(c), torch.stack(h), torch.stack(R)))
    if cylinders:
        c, r, hl, ax = [], [], [], []
        for oname, spec in cylinders.items():
            w = f"{where}: cylinder '{oname}'"
            radius = _positive(required(spec, "radius", w), f"{w}: radius")
            height = _positive(required(spec, "height", w), f"{w}: height")
            if radius.ndim or height.ndim:
                raise ValueError(f"{w}: expected a single radius and height, got {radius.tolist()}, {height.tolist()}")
            p, rot = _pose(required(spec, "pose", w), w)
            c.append(p)
            r.append(radius)
            hl.append(height / 2)
            ax.append(rot[:, 2])
            names.append(str(oname))
        parts.append(Scene.cylinders(torch.stack(c), torch.stack(r), torch.stack(hl), torch.stack(ax)))
    scene = Scene.merge(parts) if parts else Scene.empty(3)
    return scene, names
