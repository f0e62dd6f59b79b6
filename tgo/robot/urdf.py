"""A URDF's XML: the one module that reads and edits it.

tgo reads a URDF (text or bytes, any XML encoding declaration) here:

* :func:`planning_urdf`, :func:`fix_joints`, :func:`set_joint_limits` edit the text that a
  :class:`tgo.Robot` is built from (what planning reads, frozen joints, joint limits);
* :func:`parse_urdf_joints` (float64 joints, for :class:`tgo.robot.kinematic_tree.KinematicTree`),
  :func:`joint_limits`, :func:`joint_velocity_limits`, :func:`collision_shapes`, :func:`static_links` and :func:`urdf_outline`
  (the structure the input checks of :func:`tgo.inputs.load_robot` look at) read it;
* pytorch-kinematics' chain of it, whose frame and joint orders tgo follows, is built by
  :func:`tgo.robot.pk_chain.build_chain`.

Example::

    from tgo.robot import urdf
    from tgo.robot.builtin import panda_urdf_path
    text = urdf.fix_joints(panda_urdf_path().read_text(), {"panda_finger_joint1": 0.01})
    text, notes = urdf.planning_urdf(text)
    joints, link_origins = urdf.parse_urdf_joints(text)   # {child link: JointSpec}, {link: (4, 4)}
    urdf.joint_limits(text, ["panda_joint1"])              # ([-2.8973], [2.8973], [])
    urdf.joint_velocity_limits(text, ["panda_joint1"])     # [2.175] (rad/s)
    [s.kind for s in urdf.collision_shapes(text)][:3]      # ['cylinder', 'sphere', 'sphere']
"""

from __future__ import annotations

import dataclasses
import math
import re
import xml.etree.ElementTree as ET
from typing import Mapping, Sequence

import numpy as np

from tgo.core.rotations import matrix_rpy, rpy_matrix


__all__ = [
    "parse_urdf",
    "JointSpec",
    "parse_urdf_joints",
    "CollisionShape",
    "collision_shapes",
    "planning_urdf",
    "joint_limits",
    "joint_velocity_limits",
    "set_joint_limits",
    "fix_joints",
    "static_links",
    "UrdfJoint",
    "UrdfOutline",
    "urdf_outline",
]

_JOINT_KINDS = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic", "fixed": "fixed"}


# ---------------------------------------------------------------------- text, numbers, poses
def parse_urdf(urdf: str | bytes, what: str = "robot"):
    """The root element of a URDF given as text or bytes (any XML encoding declaration); a
    ValueError that starts with ``what`` when it is not XML."""
    if isinstance(urdf, str) and urdf.lstrip().startswith("<?xml"):
        urdf = urdf.encode("utf-8")  # the parser reads the declaration's encoding only from bytes
        urdf = re.sub(rb"^\s*<\?xml[^>]*\?>", b'<?xml version="1.0" encoding="utf-8"?>', urdf)
    try:
        return ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise ValueError(f"{what}: could not parse URDF: {exc}") from exc


def _vector(elem, attr: str, default: Sequence[float], what: str | None = None) -> np.ndarray:
    """The numbers of attribute ``attr`` of ``elem`` (``default`` without it). With ``what``, three
    finite numbers are required (a ValueError that names ``what`` otherwise); without it the
    numbers are read as they are."""
    text = None if elem is None else elem.get(attr)
    if text is None:
        return np.asarray(default, dtype=np.float64)
    if what is None:
        return np.asarray([float(v) for v in text.split()], dtype=np.float64)
    try:
        v = np.asarray([float(s) for s in text.split()], dtype=np.float64)
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"kinematics: {what}: expected 3 finite numbers in {attr}=\"{text}\"")
    return v


def _origin(elem, what: str | None = None) -> np.ndarray:
    """(4, 4) transform of the ``<origin>`` child of ``elem`` (identity without one); ``what``
    as in :func:`_vector`."""
    T = np.eye(4)
    o = elem.find("origin") if elem is not None else None
    if o is not None:
        T[:3, :3] = rpy_matrix(_vector(o, "rpy", (0.0, 0.0, 0.0), what))
        T[:3, 3] = _vector(o, "xyz", (0.0, 0.0, 0.0), what)
    return T


# ---------------------------------------------------------------------- float64 joints
@dataclasses.dataclass(frozen=True)
class JointSpec:
    """One URDF joint in float64: ``kind`` in revolute/prismatic/fixed (continuous -> revolute),
    ``origin`` (4, 4) of the child link in the parent link's frame, unit ``axis`` (3,) in the
    child link's frame, ``mimic`` ``(leader joint, multiplier, offset)`` of its ``<mimic>`` tag or
    None."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    mimic: tuple[str, float, float] | None


def parse_urdf_joints(urdf: str) -> tuple[dict[str, JointSpec], dict[str, np.ndarray]]:
    """Parse a URDF text in float64: ``{child link: JointSpec}`` and ``{link: (4, 4)}`` for links
    that carry a (non-standard) ``<origin>`` of their own, which pytorch-kinematics applies
    before the joint origin."""
    root = parse_urdf(urdf, "kinematics")
    if root.tag != "robot":
        raise ValueError(f"kinematics: expected a URDF <robot> element, got <{root.tag}>")
    joints: dict[str, JointSpec] = {}
    for j in root.findall("joint"):
        name = j.get("name")
        what = f"joint '{name}'"
        raw = j.get("type")
        if raw not in _JOINT_KINDS:
            raise ValueError(f"kinematics: {what}: unsupported joint type '{raw}', expected one of {sorted(_JOINT_KINDS)}")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None or parent.get("link") is None or child.get("link") is None:
            raise ValueError(f"kinematics: {what}: expected <parent link=...> and <child link=...>")
        axis = _vector(j.find("axis"), "xyz", (1.0, 0.0, 0.0), what)  # URDF default axis: x
        norm = float(np.linalg.norm(axis))
        if _JOINT_KINDS[raw] != "fixed" and not norm > 0:
            raise ValueError(f"kinematics: {what}: the joint axis must not be zero")
        spec = JointSpec(
            name=name,
            kind=_JOINT_KINDS[raw],
            parent=parent.get("link"),
            child=child.get("link"),
            origin=_origin(j, what),
            axis=axis / norm if norm > 0 else axis,
            mimic=_mimic_tag(j.find("mimic"), what),
        )
        if spec.child in joints:
            other = joints[spec.child].name
            raise ValueError(f"kinematics: link '{spec.child}' is the child of two joints ('{other}', '{name}')")
        joints[spec.child] = spec
    link_origins = {
        l.get("name"): _origin(l, f"link '{l.get('name')}'") for l in root.findall("link") if l.find("origin") is not None
    }
    return joints, link_origins


def _mimic_tag(elem, what: str) -> tuple[str, float, float] | None:
    if elem is None:
        return None
    try:
        mult, off = float(elem.get("multiplier", 1.0)), float(elem.get("offset", 0.0))
    except ValueError:
        raise ValueError(f"kinematics: {what}: <mimic> multiplier/offset are not numbers") from None
    if elem.get("joint") is None or not (math.isfinite(mult) and math.isfinite(off)):
        raise ValueError(f"kinematics: {what}: expected <mimic joint=... multiplier=... offset=...> with finite numbers")
    return elem.get("joint"), mult, off


# ---------------------------------------------------------------------- collision shapes
@dataclasses.dataclass(frozen=True)
class CollisionShape:
    """One ``<collision>`` element: ``kind`` in sphere/cylinder/box/mesh, ``transform`` (4, 4) of
    the shape in its link's frame, and its parameters (``radius``, ``length``, ``size``,
    ``filename``, ``scale``). Cylinders are along the shape's z axis, centred at its origin."""

    link: str
    kind: str
    transform: np.ndarray
    params: dict


def collision_shapes(urdf: str) -> list[CollisionShape]:
    """Every ``<collision>`` shape of a URDF given as text, in document order."""
    root = parse_urdf(urdf)
    shapes = []
    for link in root.findall("link"):
        name = link.get("name")
        for col in link.findall("collision"):
            geom = col.find("geometry")
            if geom is None or len(geom) == 0:
                continue
            g = geom[0]
            T = _origin(col)
            if g.tag == "sphere":
                params = {"radius": float(g.get("radius"))}
            elif g.tag == "cylinder":
                params = {"radius": float(g.get("radius")), "length": float(g.get("length"))}
            elif g.tag == "box":
                params = {"size": _vector(g, "size", (0, 0, 0))}
            elif g.tag == "mesh":
                params = {"filename": g.get("filename"), "scale": _vector(g, "scale", (1, 1, 1))}
            else:
                raise ValueError(f"robot: link '{name}': unsupported collision geometry <{g.tag}>")
            shapes.append(CollisionShape(name, g.tag, T, params))
    return shapes


# ---------------------------------------------------------------------- editing the text
# What planning reads of a URDF: links (their frames and <collision> shapes) and joints. Visuals,
# materials and textures, inertia, transmissions, sensors and simulator tags are dropped.
_LINK_KEEP = ("collision", "origin")
# Joint types whose motion tgo cannot plan for; at the root link they are fixed (a floating base).
_BASE_JOINT_TYPES = ("floating", "planar")


def planning_urdf(urdf: str | bytes) -> tuple[str, list[str]]:
    """The URDF reduced to what planning reads, as text without an XML declaration, and notes
    on what was changed. Accepts text or bytes with any encoding declaration. A ``floating`` or
    ``planar`` joint from the root link is made fixed (the robot is planned with its base fixed
    where the URDF puts it); one deeper in the tree is an error. A ``<mimic>`` tag that names a
    joint the URDF does not have is dropped (the joint becomes a DOF of its own)."""
    root = parse_urdf(urdf)
    if root.tag != "robot":
        raise ValueError(f"robot: expected a URDF <robot> root element, got <{root.tag}>")
    notes = []
    for e in list(root):
        if e.tag not in ("link", "joint"):
            root.remove(e)
    for link in root.findall("link"):
        for e in list(link):
            if e.tag not in _LINK_KEEP:
                link.remove(e)
    joints = root.findall("joint")
    names = {j.get("name") for j in joints}
    for j in joints:
        m = j.find("mimic")
        if m is not None and m.get("joint") not in names:
            j.remove(m)
            notes.append(f"joint '{j.get('name')}': its <mimic> names a joint '{m.get('joint')}' the URDF does not have; "
                         "it is planned as a joint of its own")
    children = {j.find("child").get("link") for j in joints if j.find("child") is not None}
    roots = [l.get("name") for l in root.findall("link") if l.get("name") not in children]
    for j in joints:
        if j.get("type") in _BASE_JOINT_TYPES:
            parent = j.find("parent")
            if parent is None or parent.get("link") not in roots:
                raise ValueError(f"robot: joint '{j.get('name')}' has type '{j.get('type')}' inside the tree; tgo plans "
                                 "for chains of revolute, continuous and prismatic joints: make it 'fixed' in the URDF")
            notes.append(f"{j.get('type')} joint '{j.get('name')}' from the root link '{parent.get('link')}' treated as "
                         "fixed: the base stays where the URDF puts it")
            j.set("type", "fixed")
    return ET.tostring(root, encoding="unicode"), notes


def joint_limits(urdf: str, joints: Sequence[str]) -> tuple[list[float], list[float], list[str]]:
    """Lower and upper limits of ``joints`` (rad or m) from their ``<limit>`` tags, ±inf for
    continuous joints, NaN for a revolute or prismatic joint without limits; and the names of
    those joints (planning needs their limits: pass them with :func:`set_joint_limits`)."""
    by_name = {j.get("name"): j for j in parse_urdf(urdf).findall("joint")}
    low, high, missing = [], [], []
    for name in joints:
        j = by_name[name]
        if j.get("type") == "continuous":
            low.append(-math.inf), high.append(math.inf)
            continue
        lim = j.find("limit")
        if lim is None or lim.get("lower") is None and lim.get("upper") is None:
            low.append(math.nan), high.append(math.nan), missing.append(name)
            continue
        try:
            lo, hi = float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0))  # URDF defaults: 0
        except ValueError:
            raise ValueError(f"robot: joint '{name}': <limit> lower/upper are not numbers: "
                             f"{lim.get('lower')!r}, {lim.get('upper')!r}") from None
        if not (lo <= hi) or math.isnan(lo) or math.isnan(hi):
            raise ValueError(f"robot: joint '{name}': expected limits with lower <= upper, got [{lo}, {hi}]")
        low.append(lo), high.append(hi)
    return low, high, missing


def joint_velocity_limits(urdf: str, joints: Sequence[str]) -> list[float]:
    """The ``<limit velocity=...>`` of ``joints`` (rad/s or m/s), NaN where the tag or the attribute is
    missing or not positive (the URDF specification requires it, but zero stands in for "unknown" in
    many files, and in the tag that :func:`set_joint_limits` adds)."""
    by_name = {j.get("name"): j for j in parse_urdf(urdf).findall("joint")}
    out = []
    for name in joints:
        lim = by_name[name].find("limit")
        text = None if lim is None else lim.get("velocity")
        try:
            v = math.nan if text is None else float(text)
        except ValueError:
            raise ValueError(f"robot: joint '{name}': <limit velocity> is not a number: {text!r}") from None
        out.append(v if math.isfinite(v) and v > 0 else math.nan)
    return out


def set_joint_limits(urdf: str | bytes, limits: Mapping[str, Sequence[float]]) -> str:
    """The URDF text with ``<limit lower upper>`` of the named joints set to ``limits``
    ``{joint: (lower, upper)}`` (rad or m); other attributes of the tag are kept."""
    root = parse_urdf(urdf)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name, (lo, hi) in limits.items():
        if name not in joints:
            raise ValueError(f"robot: joint limits for unknown joint '{name}', expected one of {sorted(joints)}")
        lo, hi = float(lo), float(hi)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"robot: joint '{name}': expected finite limits with lower <= upper, got [{lo}, {hi}]")
        lim = joints[name].find("limit")
        if lim is None:
            lim = ET.SubElement(joints[name], "limit", {"effort": "0", "velocity": "0"})
        lim.set("lower", repr(lo))
        lim.set("upper", repr(hi))
    return ET.tostring(root, encoding="unicode")


def fix_joints(urdf: str, values: Mapping[str, float]) -> str:
    """The URDF text with the named joints turned into fixed joints at ``values`` (m or rad):
    the joint motion is folded into the joint's origin; ``<mimic>`` joints of a fixed joint
    are fixed as well (at multiplier·value + offset)."""
    root = parse_urdf(urdf)
    joints = {j.get("name"): j for j in root.findall("joint")}
    values = dict(values)
    for name in values:
        if name not in joints:
            raise ValueError(f"robot: cannot fix unknown joint '{name}', expected one of {sorted(joints)}")
    for name, j in joints.items():  # mimics of fixed joints
        m = j.find("mimic")
        if m is not None and m.get("joint") in values and name not in values:
            values[name] = float(m.get("multiplier", 1.0)) * values[m.get("joint")] + float(m.get("offset", 0.0))
    for name, v in values.items():
        j = joints[name]
        kind = j.get("type")
        T = _origin(j)
        axis = _vector(j.find("axis"), "xyz", (1, 0, 0))
        axis = axis / np.linalg.norm(axis)
        if kind == "prismatic":
            T[:3, 3] = T[:3, 3] + T[:3, :3] @ axis * v
        elif kind in ("revolute", "continuous"):
            K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            R = np.eye(3) + math.sin(v) * K + (1 - math.cos(v)) * K @ K
            T[:3, :3] = T[:3, :3] @ R
        elif kind != "fixed":
            raise ValueError(f"robot: cannot fix joint '{name}' of type '{kind}'")
        j.set("type", "fixed")
        for tag in ("axis", "limit", "mimic", "safety_controller", "dynamics", "calibration", "origin"):
            for e in j.findall(tag):
                j.remove(e)
        o = ET.SubElement(j, "origin")
        o.set("xyz", " ".join(repr(float(x)) for x in T[:3, 3]))
        o.set("rpy", " ".join(repr(float(x)) for x in matrix_rpy(T[:3, :3])))
    return ET.tostring(root, encoding="unicode")


# ---------------------------------------------------------------------- structure
def static_links(urdf: str) -> list[str]:
    """Links that no joint moves: the root link and those fixed to it (text URDF)."""
    root = parse_urdf(urdf)
    joints = [(j.find("parent"), j.find("child"), j.get("type")) for j in root.findall("joint")]
    joints = [(p.get("link"), c.get("link"), t) for p, c, t in joints if p is not None and c is not None]
    children = {c for _, c, _ in joints}
    static = [l.get("name") for l in root.findall("link") if l.get("name") not in children][:1]
    grew = True
    while grew:
        grew = False
        for p, c, t in joints:
            if t == "fixed" and p in static and c not in static:
                static.append(c)
                grew = True
    return static


@dataclasses.dataclass(frozen=True)
class UrdfJoint:
    """One ``<joint>`` as written: its ``name`` and ``type``, the ``link`` of its ``<parent>`` and
    ``<child>`` (None where the tag or the attribute is missing) and the ``lower`` and ``upper``
    texts of its ``<limit>`` (``limit`` None without the tag)."""

    name: str | None
    type: str | None
    parent: str | None
    child: str | None
    limit: tuple[str | None, str | None] | None


@dataclasses.dataclass(frozen=True)
class UrdfOutline:
    """A URDF's structure as written, before any check: the root element's ``tag``, the link
    names and the joints in document order, and whether any link has a ``<collision>``."""

    tag: str
    links: list[str]
    joints: list[UrdfJoint]
    has_collision: bool


def urdf_outline(urdf: str | bytes) -> UrdfOutline:
    """The :class:`UrdfOutline` of a URDF (text or bytes); a ValueError when it is not XML."""
    root = parse_urdf(urdf)

    def link_of(j, tag):
        e = j.find(tag)
        return None if e is None else e.get("link")

    joints = []
    for j in root.findall("joint"):
        lim = j.find("limit")
        joints.append(UrdfJoint(j.get("name"), j.get("type"), link_of(j, "parent"), link_of(j, "child"),
                                None if lim is None else (lim.get("lower"), lim.get("upper"))))
    return UrdfOutline(root.tag, [l.get("name") for l in root.findall("link")], joints, bool(root.findall("link/collision")))
