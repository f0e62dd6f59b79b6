"""Robot inputs: a built-in robot name or a URDF file, checked before a :class:`tgo.Robot` is built.

The checks read the URDF's structure (:func:`tgo.robot.urdf.urdf_outline`): one root link, joints of
supported types between existing links, no link defined twice, limits that are numbers, at least
one movable joint. Each problem is one :class:`tgo.inputs.InputError`.

Example::

    from tgo.inputs import load_robot, require_joint_limits
    robot = load_robot("panda")                         # or a URDF file, with its options
    require_joint_limits(robot)                         # InputError if a joint has no limits
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

from torch import Tensor

from tgo.robot.builtin import BUILTIN_ROBOTS
from tgo.robot.robot import Robot
from tgo.robot.urdf import urdf_outline
from tgo.inputs.files import existing_file, input_error, read_bytes_file

__all__ = ["load_robot", "require_joint_limits", "check_joint_limits", "URDF_JOINT_TYPES"]

URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")  # the last two at the root only


def _deepest_leaf(children: dict[str, list[str]], link: str, moved: set[str] = frozenset()) -> str:
    """The last link of the longest chain below ``link`` (a default end effector), among the
    links in ``moved`` (those a joint moves) when there are any."""
    depth, best, todo = {link: 0}, link, [link]
    while todo:
        here = todo.pop()
        for c in children.get(here, []):
            depth[c] = depth[here] + 1
            if (c in moved) >= (best in moved) and ((c in moved) > (best in moved) or depth[c] > depth[best]):
                best = c
            todo.append(c)
    return best


def load_robot(
    spec: str | Path,
    end_effector: str | None = None,
    body_spheres: str | Path | None = "auto",
    fixed_joints: dict[str, float] | None = None,
    task_axes: Sequence[int] | None = None,
    package_dirs: Sequence[str | Path] = (),
    joint_limits: dict[str, tuple[float, float]] | None = None,
    sphere_options: dict | None = None,
    sphere_cache: bool | str | Path = False,
) -> Robot:
    """A built-in robot name (``planar3``, ``panda``) or a URDF file.

    For a URDF, ``end_effector`` is a link name (default: the last link of the longest chain),
    ``body_spheres`` ``"auto"`` (spheres covering the ``<collision>`` shapes), ``"none"`` (the
    end effector alone) or a YAML file (see :meth:`tgo.BodySpheres.load`), ``fixed_joints``
    ``{joint: value}`` freezes joints (e.g. a gripper's fingers), ``task_axes`` picks the world
    axes of a planar robot (default x y z), ``package_dirs`` are folders for ``package://``
    paths (:func:`tgo.robot.packages.package_roots`), ``joint_limits`` ``{joint: (lower, upper)}``
    sets limits the URDF lacks or overrides them, and ``sphere_options`` (e.g.
    ``{"budget": 30}``, :class:`tgo.robot.spheres.fit.SphereFitConfig` fields) set the fit of spheres to
    the collision meshes."""
    text = str(spec)
    if text in BUILTIN_ROBOTS:
        if (any(v is not None for v in (end_effector, task_axes)) or fixed_joints or package_dirs or joint_limits
                or sphere_options):
            input_error(f"robot: options --ee-link, --task-axes, --fixed-joint, --joint-limit, --package-path, --sphere-budget "
                  f"and --sphere-fit apply to URDF "
                  f"files, not to the built-in '{text}'")
        try:
            if text == "panda" and body_spheres not in (None, "auto"):
                return Robot.builtin("panda", body_spheres=existing_file(body_spheres, "body spheres"))
            return Robot.builtin(text)
        except ValueError as exc:
            input_error(str(exc))
    path = Path(text)
    if path.suffix.lower() != ".urdf" and not path.exists():
        input_error(f"robot: '{text}' is neither a built-in robot {list(BUILTIN_ROBOTS)} nor a URDF file")
    raw = read_bytes_file(path, "robot URDF")
    try:
        outline = urdf_outline(raw)
    except ValueError as exc:
        input_error(f"robot URDF: {path}: not valid XML: {str(exc).split(': ', 2)[-1]}")
    if outline.tag != "robot":
        input_error(f"robot URDF: {path}: expected a <robot> root element, got <{outline.tag}>")
    links = outline.links
    if not links:
        xacro = b"xacro" in raw
        input_error(f"robot URDF: {path}: the file has no <link> elements"
              + ("; it is a xacro file or wrapper, not an expanded URDF: expand it with `xacro FILE.urdf.xacro > "
                 "robot.urdf` (with the arguments it needs) and pass the result" if xacro else ""))
    where = f"robot URDF: {path}"
    twice = sorted({l for l in links if links.count(l) > 1})
    if twice:
        input_error(f"{where}: link '{twice[0]}' is defined more than once")
    joint_names = [j.name for j in outline.joints]
    twice = sorted({j for j in joint_names if joint_names.count(j) > 1})
    if twice:
        input_error(f"{where}: joint '{twice[0]}' is defined more than once")
    parent_of: dict[str, str] = {}
    for j in outline.joints:
        name, kind = j.name, j.type
        if kind not in URDF_JOINT_TYPES:
            input_error(f"{where}: joint '{name}' has type '{kind}'; tgo supports {', '.join(URDF_JOINT_TYPES)} joints")
        ends = {"parent": j.parent, "child": j.child}
        for tag, link in ends.items():
            if link not in links:
                input_error(f"{where}: joint '{name}' names a missing {tag} link '{link}'")
        if ends["child"] in parent_of:
            input_error(f"{where}: link '{ends['child']}' is the child of two joints ('{parent_of[ends['child']]}' and '{name}')")
        parent_of[ends["child"]] = name
        if kind in ("revolute", "prismatic") and j.limit is not None and j.limit != (None, None):
            lower, upper = j.limit
            try:
                lo, hi = float(0.0 if lower is None else lower), float(0.0 if upper is None else upper)
            except ValueError:
                input_error(f"{where}: joint '{name}': <limit> lower/upper are not numbers: {lower!r}, {upper!r}")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                input_error(f"{where}: joint '{name}': expected finite limits with lower <= upper, got [{lo}, {hi}]")
    roots = [l for l in links if l not in parent_of]
    if len(roots) != 1:
        input_error(f"{where}: expected one root link (a link that is no joint's child), got {roots or 'none (the joints form a cycle)'}")
    children: dict[str, list[str]] = {}
    for j in outline.joints:
        children.setdefault(j.parent, []).append(j.child)
    seen, todo = set(), [roots[0]]
    while todo:
        link = todo.pop()
        if link not in seen:
            seen.add(link)
            todo += children.get(link, [])
    if len(seen) != len(links):
        input_error(f"{where}: links {sorted(set(links) - seen)} cannot be reached from the root link '{roots[0]}' "
              "(the joints form a cycle)")
    for flag, names in (("--fixed-joint", fixed_joints), ("--joint-limit", joint_limits)):
        for name in names or {}:
            if name not in joint_names:
                input_error(f"robot URDF: {path}: {flag} names an unknown joint '{name}', the URDF has {joint_names}")
    movable = [j.name for j in outline.joints if j.type in ("revolute", "continuous", "prismatic")
               and j.name not in (fixed_joints or {})]
    if not movable:
        input_error(f"{where}: the URDF has no movable (revolute, continuous or prismatic) joint"
              + (" left after --fixed-joint" if fixed_joints else "") + ": there is no joint motion to plan "
              "(tgo plans the joints of a fixed-base chain; a free-flying or wheeled base is not planned)")
    if end_effector is None:
        moved, todo = set(), [j.child for j in outline.joints if j.name in movable]
        while todo:
            moved.add(todo[-1])
            todo += children.get(todo.pop(), [])
        end_effector = _deepest_leaf(children, roots[0], moved)
    elif end_effector not in links:
        input_error(f"robot URDF: {path}: end-effector link '{end_effector}' is not in the URDF (links: {links})")
    bodies = "auto" if body_spheres is None else body_spheres
    if bodies == "none" or (bodies == "auto" and not outline.has_collision):
        bodies = None  # the end effector alone is checked
    elif bodies != "auto":
        bodies = existing_file(bodies, "body spheres")
    try:
        return Robot.from_urdf(path, end_effector, bodies, task_axes=task_axes or (0, 1, 2),
                               fixed_joints=fixed_joints or None, package_dirs=list(package_dirs),
                               limits=joint_limits or None, sphere_options=sphere_options, sphere_cache=sphere_cache)
    except (ValueError, KeyError, IndexError, AttributeError, TypeError) as exc:
        input_error(f"robot URDF: {path}: {exc}")


def require_joint_limits(robot: Robot) -> None:
    """InputError when a joint of ``robot`` has no limits (planning keeps every joint within its
    limits); the message says how to give them."""
    try:
        robot.check_limits()
    except ValueError as exc:
        input_error(str(exc))


def check_joint_limits(robot: Robot, q: Tensor, what: str, tol: float = 1e-9) -> None:
    """InputError naming every joint of ``q`` (D,) outside the robot's limits."""
    lo, hi = robot.limits(q)
    bad = [(robot.joint_names[j], float(q[j]), float(lo[j]), float(hi[j]))
           for j in range(robot.dof) if not (lo[j] - tol <= q[j] <= hi[j] + tol)]
    if bad:
        detail = "; ".join(f"joint '{n}' = {v:.6g} outside [{a:.6g}, {b:.6g}]" for n, v, a, b in bad)
        input_error(f"{what}: outside the joint limits of robot '{robot.name}': {detail}")
