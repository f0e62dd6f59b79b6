"""The robots that ship with tgo or are found offline: the planar arm ``planar3`` (``tgo/robots``) and
the Franka Panda of the ``example-robot-data`` package, as the arguments of :class:`tgo.Robot`.

Example::

    from tgo.robot.builtin import PANDA_HOME, builtin_arguments, panda_urdf_path
    urdf, end_effector, body, task_axes, ee_offset, name = builtin_arguments("planar3")
    panda_urdf_path().name        # 'panda_collision.urdf'
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Mapping, Sequence

import yaml

from tgo.robot.packages import find_example_robot_data
from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.robot.spheres.fit import fit_urdf, split_options
from tgo.robot.urdf import fix_joints

__all__ = ["BUILTIN_ROBOTS", "PANDA_HOME", "PANDA_SPEC", "builtin_arguments", "panda_arguments", "panda_urdf_path"]

BUILTIN_ROBOTS = ("planar3", "panda")

# The Franka Panda of example-robot-data (BSD-3): only the 7 arm joints are degrees of freedom;
# the two finger joints (prismatic, the second a mimic of the first) are fixed at
# ``finger_opening`` metres each. The end effector is ``panda_hand_tcp``, the point between the
# fingertips (the paper tracks its robot's middle finger).
PANDA_SPEC = {
    "name": "panda",
    "urdf": "panda_description/urdf/panda_collision.urdf",
    "end_effector": "panda_hand_tcp",
    "ee_offset": (0.0, 0.0, 0.0),
    "task_axes": (0, 1, 2),
    "finger_joints": ("panda_finger_joint1", "panda_finger_joint2"),
    "finger_opening": 0.01,
}
# A comfortable configuration (hand pointing down in front of the robot), radians.
PANDA_HOME = (0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785398)


def panda_urdf_path() -> Path:
    """Path of example-robot-data's ``panda_collision.urdf`` (collision shapes are primitives)."""
    path = find_example_robot_data() / "robots" / PANDA_SPEC["urdf"]
    if not path.is_file():
        raise ValueError(f"robot 'panda': {path} is missing from the example-robot-data installation")
    return path


def builtin_arguments(name: str, **options) -> tuple:
    """``(urdf, end_effector, body, task_axes, ee_offset, name)`` of a built-in robot (see
    :meth:`tgo.Robot.builtin`; ``options`` only for the Panda, :func:`panda_arguments`)."""
    if name not in BUILTIN_ROBOTS:
        raise ValueError(f"robot: unknown built-in robot '{name}', expected one of {list(BUILTIN_ROBOTS)}")
    if name == "panda":
        return panda_arguments(**options)
    if options:
        raise ValueError(f"robot '{name}': unexpected options {sorted(options)}")
    root = resources.files("tgo") / "robots"
    spec = yaml.safe_load((root / f"{name}.yaml").read_text())
    body = BodySpheres.from_spec(spec["body_spheres"])
    return (
        (root / spec["urdf"]).read_text(),
        spec["end_effector"],
        body,
        spec.get("task_axes", (0, 1, 2)),
        spec.get("ee_offset", (0.0, 0.0, 0.0)),
        spec.get("name", name),
    )


def panda_arguments(
    body_spheres: str | Path | BodySpheres | None = None,
    finger_opening: float | None = None,
    end_effector: str | None = None,
    ee_offset: Sequence[float] | None = None,
    sphere_options: Mapping | None = None,
) -> tuple:
    """The :class:`tgo.Robot` arguments of the Franka Panda from example-robot-data's
``panda_collision.urdf`` (offline).

    The 7 arm joints are the degrees of freedom; the finger joints are fixed at
    ``finger_opening`` (m per finger, default 0.01). Body spheres come from the collision
    primitives (:meth:`BodySpheres.from_urdf`, ``sphere_options``); the base ``panda_link0``
    cannot move and is left out. ``body_spheres`` overrides them: a YAML file or
    :class:`BodySpheres`; a YAML mapping ``{link: [spheres]}`` replaces the spheres of the
    links it names and keeps the others, a YAML list replaces all of them."""
    spec = PANDA_SPEC
    path = panda_urdf_path()
    opening = spec["finger_opening"] if finger_opening is None else float(finger_opening)
    if not 0.0 <= opening <= 0.04:
        raise ValueError(f"robot 'panda': expected finger_opening in [0, 0.04] m, got {opening}")
    urdf = fix_joints(path.read_text(), {j: opening for j in spec["finger_joints"]})
    options = dict(sphere_options or {})
    if options.get("fit", "none") != "none":  # fitted to the meshes, primitives covered as below
        cfg, cover = split_options(options)
        body = fit_urdf(urdf, base_dir=path.parent, config=cfg, **cover).body
    else:
        options.pop("fit", None)
        body = BodySpheres.from_urdf(urdf, base_dir=path.parent, **options)
    if isinstance(body_spheres, BodySpheres):
        body = body_spheres
    elif body_spheres is not None:
        raw = yaml.safe_load(Path(body_spheres).read_text()) if Path(body_spheres).is_file() else None
        override = BodySpheres.load(body_spheres)
        per_link = isinstance(raw, dict) and "body_spheres" not in raw
        body = body.replace_links(override) if per_link else override
    return (
        urdf,
        end_effector or spec["end_effector"],
        body,
        spec["task_axes"],
        spec["ee_offset"] if ee_offset is None else ee_offset,
        spec["name"],
    )
