"""Reading and checking users' own inputs: robots, demonstrations, contexts and obstacles.

Everything that enters tgo from a file goes through here (the ``tgo`` command-line tool uses
nothing else). Every problem is raised as :class:`InputError`, a ``ValueError`` with one message
that names the file, the item and what was expected; nothing is unpickled and no value is
evaluated. Warnings that do not stop a plan (a point cloud that looks like millimetres, a
context outside the demonstrated range) are returned as strings for the caller to show.

Example::

    import tgo
    from tgo import inputs
    robot = inputs.load_robot("panda")
    demos = inputs.load_demonstrations([tgo.data_path("panda_demos.npz")], robot)
    obstacles = inputs.load_obstacles(robot, point_clouds=["cloud.ply"], primitives=["table.yaml"])
    for hit in inputs.collisions(robot, obstacles, q_start):        # (D,) joint values
        print(hit)        # "body sphere 3 on link 'panda_link4' and box 'table' (penetration 0.012 m)"

Demonstration CSV files (one per demonstration) have a header row. One column is the time
(``time`` or ``t``, strictly increasing; the samples are resampled to a uniform grid of the same
count); columns named ``context``, ``context_*`` or ``ctx_*`` hold the demonstration's context
(constant over the rows); the remaining columns are the joints, either named exactly as the
robot's joints (any order) or, with other names, exactly ``dof`` of them in the robot's order.

Obstacle primitive files are YAML, in metres unless ``units`` says otherwise::

    units: m                 # m | cm | mm
    spheres:   [{name: ball, center: [0.5, 0.0, 0.3], radius: 0.05}]
    boxes:     [{name: table, center: [0.5, 0, -0.02], size: [1.0, 1.0, 0.04], rpy: [0, 0, 0]}]
    cylinders: [{name: can, center: [0.5, 0.2, 0.1], radius: 0.04, length: 0.2, axis: [0, 0, 1]}]

(``size`` is the full side lengths; ``half_size`` may be given instead; a box rotation is ``rpy``
(radians, URDF convention) or ``quaternion_wxyz``). The cuRobo/MotionBenchMaker world form
``{cuboid: {name: {dims, pose}}, cylinder: {name: {radius, height, pose}}}`` is read too. For a
planar robot, centres and sizes have 2 coordinates.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import yaml
from torch import Tensor

from .benchmarks import obstacle_scene, quaternion_matrix
from .demos import _CONTEXTS_KEY, Demonstrations, read_npz, uniform_in_time
from .robot import BUILTIN_ROBOTS, BodySpheres, Robot, _parse_urdf, rpy_matrix
from .scene import Scene

__all__ = [
    "InputError",
    "ObstacleSet",
    "load_robot",
    "load_demonstrations",
    "plain_npz_demonstrations",
    "duplicate_demonstrations",
    "parse_context",
    "load_obstacles",
    "collisions",
    "check_joint_limits",
    "require_joint_limits",
    "check_obstacle_units",
    "UNITS",
]

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# A point cloud (or primitive) farther than this from the robot's base, in metres, is taken as a
# sign of millimetres: no manipulator reaches 20 m.
MM_SUSPICION_M = 20.0
MANY_SPHERES = 5000  # voxel spheres of one point cloud above which a warning suggests a coarser voxel
TIME_COLUMNS = ("time", "t")
URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")  # the last two at the root only
_CONTEXT_COLUMN = re.compile(r"^(context|context_.*|ctx_.*)$", re.IGNORECASE)


class InputError(ValueError):
    """A user input that cannot be used; ``str(err)`` is the one message to show."""


def _fail(message: str) -> None:
    raise InputError(message)


def _read_bytes(path: Path, what: str) -> bytes:
    if not path.exists():
        _fail(f"{what}: file not found: {path}")
    if not path.is_file():
        _fail(f"{what}: not a file: {path}")
    try:
        return path.read_bytes()
    except OSError as exc:
        _fail(f"{what}: {path}: cannot read it ({exc.strerror})")


def _read_text(path: Path, what: str) -> str:
    try:
        return _read_bytes(path, what).decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError:
        _fail(f"{what}: {path}: not a text file (cannot decode it as UTF-8)")


def _yaml(path: Path, what: str) -> Any:
    text = _read_text(path, what)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        _fail(f"{what}: {path}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}")
    return data


# ====================================================================== robots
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
) -> Robot:
    """A built-in robot name (``planar3``, ``panda``) or a URDF file.

    For a URDF, ``end_effector`` is a link name (default: the last link of the longest chain),
    ``body_spheres`` ``"auto"`` (spheres covering the ``<collision>`` shapes), ``"none"`` (the
    end effector alone) or a YAML file (see :meth:`tgo.BodySpheres.load`), ``fixed_joints``
    ``{joint: value}`` freezes joints (e.g. a gripper's fingers), ``task_axes`` picks the world
    axes of a planar robot (default x y z), ``package_dirs`` are folders for ``package://``
    paths (:func:`tgo.robot.package_roots`), ``joint_limits`` ``{joint: (lower, upper)}``
    sets limits the URDF lacks or overrides them, and ``sphere_options`` (e.g.
    ``{"budget": 30}``, :class:`tgo.spheres.SphereFitConfig` fields) set the fit of spheres to
    the collision meshes."""
    text = str(spec)
    if text in BUILTIN_ROBOTS:
        if (any(v is not None for v in (end_effector, task_axes)) or fixed_joints or package_dirs or joint_limits
                or sphere_options):
            _fail(f"robot: options --ee-link, --task-axes, --fixed-joint, --joint-limit, --package-path, --sphere-budget "
                  f"and --sphere-fit apply to URDF "
                  f"files, not to the built-in '{text}'")
        try:
            if text == "panda" and body_spheres not in (None, "auto"):
                return Robot.builtin("panda", body_points=_existing(body_spheres, "body spheres"))
            return Robot.builtin(text)
        except ValueError as exc:
            _fail(str(exc))
    path = Path(text)
    if path.suffix.lower() != ".urdf" and not path.exists():
        _fail(f"robot: '{text}' is neither a built-in robot {list(BUILTIN_ROBOTS)} nor a URDF file")
    raw = _read_bytes(path, "robot URDF")
    try:
        root = _parse_urdf(raw)
    except ValueError as exc:
        _fail(f"robot URDF: {path}: not valid XML: {str(exc).split(': ', 2)[-1]}")
    if root.tag != "robot":
        _fail(f"robot URDF: {path}: expected a <robot> root element, got <{root.tag}>")
    links = [l.get("name") for l in root.findall("link")]
    if not links:
        xacro = b"xacro" in raw
        _fail(f"robot URDF: {path}: the file has no <link> elements"
              + ("; it is a xacro file or wrapper, not an expanded URDF: expand it with `xacro FILE.urdf.xacro > "
                 "robot.urdf` (with the arguments it needs) and pass the result" if xacro else ""))
    where = f"robot URDF: {path}"
    twice = sorted({l for l in links if links.count(l) > 1})
    if twice:
        _fail(f"{where}: link '{twice[0]}' is defined more than once")
    joint_names = [j.get("name") for j in root.findall("joint")]
    twice = sorted({j for j in joint_names if joint_names.count(j) > 1})
    if twice:
        _fail(f"{where}: joint '{twice[0]}' is defined more than once")
    parent_of: dict[str, str] = {}
    for j in root.findall("joint"):
        name, kind = j.get("name"), j.get("type")
        if kind not in URDF_JOINT_TYPES:
            _fail(f"{where}: joint '{name}' has type '{kind}'; tgo supports {', '.join(URDF_JOINT_TYPES)} joints")
        ends = {}
        for tag in ("parent", "child"):
            e = j.find(tag)
            if e is None or e.get("link") not in links:
                _fail(f"{where}: joint '{name}' names a missing {tag} link '{None if e is None else e.get('link')}'")
            ends[tag] = e.get("link")
        if ends["child"] in parent_of:
            _fail(f"{where}: link '{ends['child']}' is the child of two joints ('{parent_of[ends['child']]}' and '{name}')")
        parent_of[ends["child"]] = name
        lim = j.find("limit")
        if kind in ("revolute", "prismatic") and lim is not None and (lim.get("lower"), lim.get("upper")) != (None, None):
            try:
                lo, hi = float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0))
            except ValueError:
                _fail(f"{where}: joint '{name}': <limit> lower/upper are not numbers: {lim.get('lower')!r}, {lim.get('upper')!r}")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                _fail(f"{where}: joint '{name}': expected finite limits with lower <= upper, got [{lo}, {hi}]")
    roots = [l for l in links if l not in parent_of]
    if len(roots) != 1:
        _fail(f"{where}: expected one root link (a link that is no joint's child), got {roots or 'none (the joints form a cycle)'}")
    children: dict[str, list[str]] = {}
    for j in root.findall("joint"):
        children.setdefault(j.find("parent").get("link"), []).append(j.find("child").get("link"))
    seen, todo = set(), [roots[0]]
    while todo:
        link = todo.pop()
        if link not in seen:
            seen.add(link)
            todo += children.get(link, [])
    if len(seen) != len(links):
        _fail(f"{where}: links {sorted(set(links) - seen)} cannot be reached from the root link '{roots[0]}' "
              "(the joints form a cycle)")
    for flag, names in (("--fixed-joint", fixed_joints), ("--joint-limit", joint_limits)):
        for name in names or {}:
            if name not in joint_names:
                _fail(f"robot URDF: {path}: {flag} names an unknown joint '{name}', the URDF has {joint_names}")
    movable = [j.get("name") for j in root.findall("joint") if j.get("type") in ("revolute", "continuous", "prismatic")
               and j.get("name") not in (fixed_joints or {})]
    if not movable:
        _fail(f"{where}: the URDF has no movable (revolute, continuous or prismatic) joint"
              + (" left after --fixed-joint" if fixed_joints else "") + ": there is no joint motion to plan "
              "(tgo plans the joints of a fixed-base chain; a free-flying or wheeled base is not planned)")
    if end_effector is None:
        moved, todo = set(), [j.find("child").get("link") for j in root.findall("joint") if j.get("name") in movable]
        while todo:
            moved.add(todo[-1])
            todo += children.get(todo.pop(), [])
        end_effector = _deepest_leaf(children, roots[0], moved)
    elif end_effector not in links:
        _fail(f"robot URDF: {path}: end-effector link '{end_effector}' is not in the URDF (links: {links})")
    bodies = "auto" if body_spheres is None else body_spheres
    if bodies == "none" or (bodies == "auto" and not root.findall("link/collision")):
        bodies = None  # the end effector alone is checked
    elif bodies != "auto":
        bodies = _existing(bodies, "body spheres")
    try:
        return Robot.from_urdf(path, end_effector, bodies, task_axes=task_axes or (0, 1, 2),
                               fixed_joints=fixed_joints or None, package_dirs=list(package_dirs),
                               limits=joint_limits or None, sphere_options=sphere_options)
    except (ValueError, KeyError, IndexError, AttributeError, TypeError) as exc:
        _fail(f"robot URDF: {path}: {exc}")


def require_joint_limits(robot: Robot) -> None:
    """InputError when a joint of ``robot`` has no limits (planning keeps every joint within its
    limits); the message says how to give them."""
    try:
        robot.check_limits()
    except ValueError as exc:
        _fail(str(exc))


def _existing(path, what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        _fail(f"{what}: file not found: {p}")
    return p


def check_joint_limits(robot: Robot, q: Tensor, what: str, tol: float = 1e-9) -> None:
    """InputError naming every joint of ``q`` (D,) outside the robot's limits."""
    lo, hi = robot.limits(q)
    bad = [(robot.joint_names[j], float(q[j]), float(lo[j]), float(hi[j]))
           for j in range(robot.dof) if not (lo[j] - tol <= q[j] <= hi[j] + tol)]
    if bad:
        detail = "; ".join(f"joint '{n}' = {v:.6g} outside [{a:.6g}, {b:.6g}]" for n, v, a, b in bad)
        _fail(f"{what}: outside the joint limits of robot '{robot.name}': {detail}")


# ====================================================================== demonstrations
def duplicate_demonstrations(demos: Demonstrations, tol: float = 1e-12) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of demonstrations with identical samples (within ``tol``)."""
    out = []
    trajs = demos.trajectories
    for i in range(len(trajs)):
        for j in range(i + 1, len(trajs)):
            if trajs[i].shape == trajs[j].shape and np.max(np.abs(trajs[i] - trajs[j]), initial=0.0) <= tol:
                out.append((i, j))
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _float_cell(cell: str, path: Path, row: int, column: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        _fail(f"demonstration CSV: {path}: row {row}, column '{column}': expected a number, got {cell!r}")
    if not math.isfinite(v):
        _fail(f"demonstration CSV: {path}: row {row}, column '{column}': expected a finite number, got {cell!r}")
    return v


def _read_demo_csv(path: Path, robot: Robot) -> tuple[np.ndarray, np.ndarray | None, float]:
    """(samples (T, D) on a uniform time grid, context (S,) or None, duration) of one CSV demonstration."""
    text = _read_text(path, "demonstration CSV").lstrip("\ufeff")  # spreadsheet exports may start with a BOM
    rows = [r for r in csv.reader(text.splitlines()) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        _fail(f"demonstration CSV: {path}: the file is empty")
    header = [h.strip() for h in rows[0]]
    if all(_is_number(h) for h in header):
        _fail(f"demonstration CSV: {path}: expected a header row (time, joint names...), got numbers {header[:4]}")
    if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
        sep = next(c for c in ";\t|" if c in header[0])
        _fail(f"demonstration CSV: {path}: the columns are separated by {sep!r}; tgo reads comma-separated files")
    if len(set(header)) != len(header):
        _fail(f"demonstration CSV: {path}: repeated column names in the header {header}")
    body = rows[1:]
    if len(body) < 2:
        _fail(f"demonstration CSV: {path}: expected at least 2 samples, got {len(body)}")
    for r, row in enumerate(body, start=2):
        if len(row) != len(header):
            _fail(f"demonstration CSV: {path}: row {r} has {len(row)} values, the header has {len(header)}")
    values = np.array([[_float_cell(c, path, r, header[k]) for k, c in enumerate(row)]
                       for r, row in enumerate(body, start=2)])
    lower = [h.lower() for h in header]
    tcols = [k for k, h in enumerate(lower) if h in TIME_COLUMNS]
    if len(tcols) != 1:
        _fail(f"demonstration CSV: {path}: expected one time column named 'time' or 't', got columns {header}")
    ccols = [k for k, h in enumerate(header) if _CONTEXT_COLUMN.match(h)]
    jcols = [k for k in range(len(header)) if k not in tcols and k not in ccols]
    names = [header[k] for k in jcols]
    if set(names) == set(robot.joint_names) and len(names) == robot.dof:
        jcols = [jcols[names.index(n)] for n in robot.joint_names]
    elif len(jcols) != robot.dof:
        _fail(f"demonstration CSV: {path}: expected {robot.dof} joint columns for robot '{robot.name}' "
              f"({robot.joint_names}), got {len(jcols)}: {names}")
    elif set(names) & set(robot.joint_names):
        missing = sorted(set(robot.joint_names) - set(names))
        _fail(f"demonstration CSV: {path}: joint columns {names} name some of the robot's joints but not all "
              f"(missing {missing})")
    t = values[:, tcols[0]]
    dt = np.diff(t)
    if (dt <= 0).any():
        r = int(np.flatnonzero(dt <= 0)[0]) + 3
        _fail(f"demonstration CSV: {path}: the time column must increase strictly, it does not at row {r} "
              f"({t[r - 3]:.6g} -> {t[r - 2]:.6g})")
    q = uniform_in_time(t, values[:, jcols])
    context = None
    if ccols:
        c = values[:, ccols]
        if np.ptp(c, axis=0).max() > 1e-12 * max(1.0, np.abs(c).max()):
            _fail(f"demonstration CSV: {path}: context columns {[header[k] for k in ccols]} must be constant over the rows")
        context = c[0]
    return q, context, float(t[-1] - t[0])


_NATIVE_KEYS = ("meta", "names", "metadata_json")
DEFAULT_TRIM_STILL = 1e-3  # rad (m for prismatic joints): resting samples of a bag's demonstration


def npz_array_name(path: Path) -> tuple[Path, str | None]:
    """``demos.npz:ARRAY`` names the array of a plain ``.npz`` to read as the demonstrations."""
    head, sep, name = str(path).rpartition(":")
    if sep and name and head.lower().endswith(".npz") and not path.exists():
        return Path(head), name
    return path, None


def plain_npz_demonstrations(path: Path, data: dict[str, np.ndarray], array: str | None = None,
                             robot: Robot | None = None) -> tuple[Demonstrations, str]:
    """Demonstrations from a plain ``.npz``: one ``(M, N, D)`` array, or one ``(T_i, D)`` array per
    demonstration (in the file's order), and an optional ``(M, S)`` array named ``contexts``;
    ``array`` names the one demonstration array to read. Returns them and a line that says which
    arrays were read as what."""
    where = f"demonstrations: {path}"
    hint = f"name the demonstration array as {path}:ARRAY"
    if array is not None:
        if array not in data:
            _fail(f"{where}: no array '{array}', the file has {list(data)}")
        arrays = {array: data[array]}
    else:
        arrays = {k: v for k, v in data.items() if k != _CONTEXTS_KEY}
    for k, v in arrays.items():
        if v.dtype.kind not in "fiu":
            _fail(f"{where}: array '{k}' holds {v.dtype}, expected numbers; {hint}")
        if v.ndim not in (2, 3):
            _fail(f"{where}: array '{k}' has shape {v.shape}: expected one (M, N, D) array or one (T, D) array "
                  f"per demonstration; {hint}")
    if not arrays:
        _fail(f"{where}: the file holds no demonstration arrays")
    three = [k for k, v in arrays.items() if v.ndim == 3]
    if three and len(arrays) > 1:
        shapes = ", ".join(f"'{k}' {v.shape}" for k, v in arrays.items())
        _fail(f"{where}: ambiguous: it holds {shapes}; keep one (M, N, D) array, or {hint}")
    if three:
        (key,) = three
        trajs, names = list(arrays[key]), [f"{key}[{i}]" for i in range(len(arrays[key]))]
        read_as = f"'{key}' {arrays[key].shape} as {len(trajs)} demonstration{'s' if len(trajs) != 1 else ''}"
    else:
        trajs, names = list(arrays.values()), list(arrays)
        read_as = f"{len(trajs)} arrays {list(arrays)} as one demonstration each"
    dof = robot.dof if robot is not None else trajs[0].shape[-1]
    for name, t in zip(names, trajs):
        if t.shape[-1] != dof:
            who = f" for robot '{robot.name}'" if robot is not None else f" (as '{names[0]}')"
            _fail(f"{where}: expected {dof} joints{who}, '{name}' has {t.shape[-1]} (shape {t.shape})")
        if not np.isfinite(t).all():
            i, j = _first_nonfinite_sample(t)
            joint = f"joint '{robot.joint_names[j]}'" if robot is not None else f"joint {j}"
            _fail(f"{where}: demonstration '{name}': expected finite values, got {t[i, j]} at sample {i} ({joint})")
    if len(trajs) < 2:
        _fail(f"{where}: expected at least 2 demonstrations, got {len(trajs)} ({read_as})")
    contexts = data.get(_CONTEXTS_KEY)
    if contexts is not None:
        if contexts.dtype.kind not in "fiu" or contexts.ndim != 2 or contexts.shape[0] != len(trajs):
            _fail(f"{where}: array 'contexts' {contexts.dtype} {contexts.shape}: expected (M, S) with M={len(trajs)}")
        read_as += f", 'contexts' {contexts.shape} as their contexts"
    try:
        demos = Demonstrations(trajs, contexts, names=names, metadata={"read_as": f"{path}: read {read_as}"})
    except ValueError as exc:
        _fail(f"{where}: {exc}")
    return demos, f"{path}: read {read_as}"


def _first_nonfinite_sample(a: np.ndarray) -> tuple[int, int]:
    i, j = np.argwhere(~np.isfinite(a))[0]
    return int(i), int(j)


def _bag_demonstrations(paths: list[Path], robot: Robot, topic: str | None, split_gap: float | None,
                        trim_still: float | None) -> Demonstrations:
    from .bags import read_demonstrations

    trajs, names, durations, notes = [], [], [], []
    for p in paths:
        try:
            segments = read_demonstrations(p, robot.joint_names, topic, split_gap, trim_still)
        except ValueError as exc:
            _fail(str(exc))
        for k, seg in enumerate(segments):
            trajs.append(uniform_in_time(seg.t, seg.q))
            names.append(p.stem if len(segments) == 1 else f"{p.stem}_{k}")
            durations.append(float(seg.t[-1]))
        seg = segments[0]
        note = f"{p}: {len(segments)} demonstration(s) from '{seg.topic}' ({seg.stamps} stamps)"
        if seg.skipped:
            note += f", {seg.skipped} message(s) without all of the robot's joints skipped"
        notes.append(note)
    if len(trajs) < 2:
        _fail(f"demonstrations: expected at least 2 demonstrations, got {len(trajs)} from {[str(p) for p in paths]}; "
              "give more bags, or --split-gap to split one bag at its pauses")
    return Demonstrations(trajs, names=names, metadata={"durations_s": durations, "read_as": "; ".join(notes)})


def load_demonstrations(
    paths: Sequence[str | Path],
    robot: Robot,
    topic: str | None = None,
    split_gap: float | None = None,
    trim_still: float | None = DEFAULT_TRIM_STILL,
) -> Demonstrations:
    """Demonstrations from one ``.npz`` file, one CSV file per demonstration, or ROS bags.

    - ``.npz`` written by :meth:`tgo.Demonstrations.save` (it has ``meta``), or a plain one
      (:func:`plain_npz_demonstrations`; ``file.npz:ARRAY`` names its demonstration array);
    - CSV files, at least two (see the module docstring);
    - ROS 1 ``.bag`` / ROS 2 ``.db3``, ``.mcap`` or bag folders of ``sensor_msgs/JointState`` on
      ``topic`` (:mod:`tgo.bags`: one demonstration per bag, or per segment split by a gap in time
      longer than ``split_gap`` s; resting samples within ``trim_still`` of the ends dropped).

    Checks the joint count against ``robot``, finite values, at least 2 demonstrations, no
    duplicates, and contexts on all or none. What was read as what is in ``metadata["read_as"]``."""
    from .bags import is_bag

    paths = [Path(p) for p in paths]
    if not paths:
        _fail("demonstrations: no file given")
    bags = [p for p in paths if is_bag(p)]
    npz = [p for p in paths if npz_array_name(p)[0].suffix.lower() == ".npz"]
    if bags:
        if len(bags) != len(paths):
            _fail(f"demonstrations: give ROS bags or other files, not both, got {[str(p) for p in paths]}")
        for p in paths:
            if not p.exists():
                _fail(f"demonstrations: file not found: {p}")
        demos = _bag_demonstrations(paths, robot, topic, split_gap, trim_still)
    elif topic is not None or split_gap is not None:
        _fail(f"demonstrations: --topic and --split-gap apply to ROS bags, got {[str(p) for p in paths]}")
    elif npz:
        if len(paths) != 1:
            _fail(f"demonstrations: give one .npz file or several CSV files, got {[str(p) for p in paths]}")
        path, array = npz_array_name(paths[0])
        _existing(path, "demonstrations")
        try:
            data = read_npz(path, "demonstrations")
        except ValueError as exc:
            _fail(str(exc))
        if array is None and any(k in data for k in _NATIVE_KEYS):
            try:
                demos = Demonstrations.load(path)
            except ValueError as exc:
                _fail(str(exc))
        else:
            demos, _ = plain_npz_demonstrations(path, data, array, robot)
        if demos.dof != robot.dof:
            _fail(f"demonstrations: {paths[0]}: expected {robot.dof} joints for robot '{robot.name}', the file has {demos.dof}")
    else:
        other = [p for p in paths if p.suffix.lower() != ".csv"]
        if other:
            _fail(f"demonstrations: unsupported file type '{other[0].suffix}' ({other[0]}), expected .npz, .csv or a ROS bag (.bag, .db3, .mcap)")
        if len(paths) < 2:
            _fail(f"demonstrations: expected at least 2 demonstrations (one CSV file each), got 1 ({paths[0]})")
        read = [_read_demo_csv(p, robot) for p in paths]
        has_ctx = [c is not None for _, c, _ in read]
        if any(has_ctx) and not all(has_ctx):
            _fail(f"demonstrations: context columns in {[str(p) for p, h in zip(paths, has_ctx) if h]} but not in "
                  f"{[str(p) for p, h in zip(paths, has_ctx) if not h]}; give a context for every demonstration or none")
        if all(has_ctx):
            dims = {len(c) for _, c, _ in read}
            if len(dims) != 1:
                _fail(f"demonstrations: the CSV files have contexts of different sizes {sorted(dims)}")
        contexts = np.stack([c for _, c, _ in read]) if all(has_ctx) else None
        try:
            demos = Demonstrations([q for q, _, _ in read], contexts, names=[p.stem for p in paths],
                                   metadata={"durations_s": [d for _, _, d in read]})
        except ValueError as exc:
            _fail(str(exc))
    dups = duplicate_demonstrations(demos)
    if dups:
        i, j = dups[0]
        _fail(f"demonstrations: '{demos.names[j]}' duplicates '{demos.names[i]}' (identical samples); "
              "a repeated demonstration fakes certainty in the distribution, remove it")
    return demos


def parse_context(values: Sequence[float] | None, demos: Demonstrations) -> tuple[Tensor | None, list[str]]:
    """The conditioning context (S,) checked against the demonstrations' contexts, and warnings."""
    S = demos.context_dim
    if values is None:
        if S is not None:
            _fail(f"context: the demonstrations carry {S}-D contexts; pass --context with {S} values "
                  f"(demonstrated range {_range(demos.contexts)})")
        return None, []
    c = np.asarray(values, dtype=np.float64)
    if S is None:
        _fail("context: the demonstrations carry no contexts, so a plan cannot be conditioned on one; drop --context")
    if c.shape != (S,):
        _fail(f"context: expected {S} values (the demonstrations' context dimension), got {len(c)}")
    if not np.isfinite(c).all():
        _fail(f"context: expected finite values, got {c.tolist()}")
    lo, hi = demos.contexts.min(0), demos.contexts.max(0)
    span = np.maximum(hi - lo, 1e-9)
    warnings = []
    outside = (c < lo - 0.25 * span) | (c > hi + 0.25 * span)
    if outside.any():
        warnings.append(f"context {c.tolist()} lies outside the demonstrated range {_range(demos.contexts)}: "
                        "the conditional distribution extrapolates (it follows the nearest demonstrations)")
    return torch.as_tensor(c), warnings


def _range(c: np.ndarray) -> str:
    return "[" + ", ".join(f"{a:.4g}..{b:.4g}" for a, b in zip(c.min(0), c.max(0))) + "]"


# ====================================================================== obstacles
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
        _fail(f"{where}: expected numbers, got {value!r}")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        _fail(f"{where}: expected numbers, got {value!r}")
    if a.dtype == object or not np.isfinite(a).all():
        _fail(f"{where}: expected finite numbers, got {value!r}")
    if count is not None and a.shape != ((count,) if count > 0 else ()):
        what = "a single number" if count == 0 else f"a list of {count} number{'s' if count != 1 else ''}"
        _fail(f"{where}: expected {what}, got {value!r}")
    if positive and (a <= 0).any():
        _fail(f"{where}: expected positive values, got {value!r}")
    return a


def _entries(data: dict, key: str, where: str) -> list[dict]:
    items = data.get(key) or []
    if not isinstance(items, list):
        _fail(f"{where}: '{key}' must be a list of obstacles, got {type(items).__name__}")
    for i, e in enumerate(items):
        if not isinstance(e, dict):
            _fail(f"{where}: {key}[{i}]: expected a mapping, got {type(e).__name__}")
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
                _fail(f"{where}: {key}[{i}]: unknown key(s) {unknown}, expected some of {sorted(allowed)}")
            names.append(str(e.get("name", f"{key[:-1] if key != 'boxes' else 'box'} {i}")))
        if not items:
            continue
        w = lambda i, k: f"{where}: {key}[{i}] ('{names[i]}'): {k}"
        need = lambda i, e, k: e[k] if k in e else _fail(f"{where}: {key}[{i}] ('{names[i]}'): missing key '{k}'")
        c = np.stack([_numbers(need(i, e, "center"), w(i, "center"), P) for i, e in enumerate(items)]) * scale
        if key == "spheres":
            r = np.array([_numbers(need(i, e, "radius"), w(i, "radius"), 0, True) for i, e in enumerate(items)]) * scale
            parts.append(Scene.spheres(torch.as_tensor(c), torch.as_tensor(r)))
            labels["sphere"] = [f"sphere '{n}'" for n in names]
        elif key == "boxes":
            h, R = [], []
            for i, e in enumerate(items):
                if ("size" in e) == ("half_size" in e):
                    _fail(f"{where}: boxes[{i}] ('{names[i]}'): give one of 'size' (full side lengths) or 'half_size'")
                s = _numbers(e.get("size", e.get("half_size")), w(i, "size" if "size" in e else "half_size"), P, True)
                h.append(s / 2 if "size" in e else s)
                if "rpy" in e and "quaternion_wxyz" in e:
                    _fail(f"{where}: boxes[{i}] ('{names[i]}'): give one of 'rpy' or 'quaternion_wxyz'")
                if P == 2:
                    if "quaternion_wxyz" in e:
                        _fail(f"{where}: boxes[{i}] ('{names[i]}'): a planar box takes 'rpy: [angle]', not a quaternion")
                    a = float(_numbers(e.get("rpy", [0.0]), w(i, "rpy"), 1)[0])
                    R.append(np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]))
                elif "quaternion_wxyz" in e:
                    try:
                        R.append(quaternion_matrix(_numbers(e["quaternion_wxyz"], w(i, "quaternion_wxyz"), 4),
                                                   w(i, "quaternion_wxyz")).numpy())
                    except ValueError as exc:
                        _fail(str(exc))
                else:
                    R.append(rpy_matrix(_numbers(e.get("rpy", [0, 0, 0]), w(i, "rpy"), 3)))
            parts.append(Scene.boxes(torch.as_tensor(c), torch.as_tensor(np.stack(h) * scale), torch.as_tensor(np.stack(R))))
            labels["box"] = [f"box '{n}'" for n in names]
        else:
            if P != 3:
                _fail(f"{where}: cylinders are 3-D obstacles; robot task space is {P}-D (use spheres or boxes)")
            r = np.array([_numbers(need(i, e, "radius"), w(i, "radius"), 0, True) for i, e in enumerate(items)]) * scale
            L = np.array([_numbers(need(i, e, "length"), w(i, "length"), 0, True) for i, e in enumerate(items)]) * scale
            ax = []
            for i, e in enumerate(items):
                a = _numbers(e.get("axis", [0, 0, 1]), w(i, "axis"), 3)
                if np.linalg.norm(a) < 1e-9:
                    _fail(f"{w(i, 'axis')}: expected a nonzero direction, got {a.tolist()}")
                ax.append(a / np.linalg.norm(a))
            parts.append(Scene.cylinders(torch.as_tensor(c), torch.as_tensor(r), torch.as_tensor(L / 2), torch.as_tensor(np.stack(ax))))
            labels["cylinder"] = [f"cylinder '{n}'" for n in names]
    return parts, labels


def _world_primitives(data: dict, where: str, P: int, scale: float) -> tuple[list[Scene], dict[str, list[str]]]:
    """The cuRobo / MotionBenchMaker world form {cuboid: {name: {dims, pose}}, cylinder: {...}}."""

    if P != 3:
        _fail(f"{where}: the cuboid/cylinder world form is 3-D; robot task space is {P}-D")
    try:
        scene, names = obstacle_scene(data, where)
    except ValueError as exc:
        _fail(str(exc))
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


def _load_primitives(path: Path, P: int, units: str | None) -> tuple[list[Scene], dict[str, list[str]], float]:
    where = f"obstacles: {path}"
    data = _yaml(path, "obstacles")
    if data is None:
        _fail(f"{where}: the file is empty")
    if not isinstance(data, dict):
        _fail(f"{where}: expected a mapping with 'spheres', 'boxes' and/or 'cylinders', got {type(data).__name__}")
    unit = data.get("units", units or "m")
    if unit not in UNITS:
        _fail(f"{where}: units: expected one of {list(UNITS)}, got {unit!r}")
    scale = UNITS[unit]
    keys = set(data) - {"units"}
    world = {"cuboid", "cylinder", "mesh", "sphere", "capsule"}
    if keys & world and not keys & set(_PRIMITIVE_KEYS):
        if keys - {"cuboid", "cylinder"}:
            _fail(f"{where}: unsupported obstacle type(s) {sorted(keys - {'cuboid', 'cylinder'})}, expected 'cuboid' and 'cylinder'")
        parts, labels = _world_primitives(data, where, P, scale)
    else:
        unknown = sorted(keys - set(_PRIMITIVE_KEYS))
        if unknown:
            _fail(f"{where}: unknown key(s) {unknown}, expected 'units', 'spheres', 'boxes', 'cylinders'")
        parts, labels = _tgo_primitives(data, where, P, scale)
    if not parts:
        _fail(f"{where}: the file lists no obstacles")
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
    from .pointcloud import load_point_cloud, voxel_spheres

    if units not in UNITS:
        _fail(f"obstacles: units: expected one of {list(UNITS)}, got {units!r}")
    if not (isinstance(voxel, (int, float)) and math.isfinite(voxel) and voxel > 0):
        _fail(f"obstacles: expected a voxel size > 0 (m), got {voxel!r}")
    P = robot.task_dim
    parts: list[Scene] = []
    labels: dict[str, list[str]] = {}
    clouds, warnings = [], []

    def add(kind_labels: dict[str, list[str]]):
        for k, v in kind_labels.items():
            labels.setdefault(k, []).extend(v)

    for p in map(Path, point_clouds):
        _existing(p, "point cloud")
        try:
            pts = load_point_cloud(p)
        except ValueError as exc:
            if str(exc).startswith("point cloud:"):
                _fail(str(exc))
            _fail(f"point cloud: {p}: cannot read it ({exc})")
        except Exception as exc:  # numpy, trimesh and the PCD reader raise many kinds
            _fail(f"point cloud: {p}: cannot read it ({type(exc).__name__}: {exc})")
        if len(pts) == 0:
            _fail(f"point cloud: {p}: the file holds no (finite) points")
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
        sc, lb, scale = _load_primitives(p, P, None if units == "m" else units)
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
    base = robot._tree.origins[0, :3, 3].to(torch.float64)[list(robot.task_axes)]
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
    _fail(f"obstacles: the nearest obstacle ({' and '.join(sources)}) is {nearest:.4g} m from the base of robot "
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
    x = robot.kinematics(q.reshape(1, -1).to(torch.float64), validate=False).positions[0, 1:]  # (U, P)
    radii = robot.radii(x)
    hits = []
    for kind, params in scene.primitives.items():
        K = params["valid"].shape[1]
        if K == 0:
            continue
        per = Scene({kind: _one_per_batch(params)}, scene.dim)
        d, _ = per.signed_distance(x[None].expand(K, -1, -1))  # (K, U)
        pen = d - radii  # (K, U)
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
