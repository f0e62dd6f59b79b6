"""Robot models: a URDF through pytorch-kinematics, an end effector, and body spheres.

One forward-kinematics pass gives every link frame; end-effector and body-point positions,
their Jacobians and the vector-Jacobian products that cost gradients need all come from
those frames, for joint configurations of any leading batch shape.

Body spheres are given explicitly (a list of spheres/segments per link, or a YAML file of them)
or derived automatically from a URDF's ``<collision>`` shapes (:meth:`BodySpheres.from_urdf`):
spheres stay spheres, cylinders become chains of spheres, boxes are covered by a grid of
spheres and meshes are covered through trimesh (voxels). Spheres on links that no joint moves
(the base) are left out of the body: they cannot react to an obstacle.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    q = torch.zeros(4, 50, robot.dof, dtype=torch.float64)   # (B, N, D)
    x, J = robot.end_effector(q)                             # (B, N, P), (B, N, P, D)
    xb, Jb = robot.body_points(q)                            # (B, N, U, P), (B, N, U, P, D)

    panda = tgo.Robot.builtin("panda")     # example-robot-data's panda_collision.urdf, 7 DOF
    panda.num_body_points                  # spheres derived from the collision primitives
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import torch
import yaml
from torch import Tensor

import pytorch_kinematics as pk
from pytorch_kinematics.urdf_parser_py.xml_reflection import core as _urdf_core
from .kinematics import KinematicTree

__all__ = [
    "Robot",
    "BodySpheres",
    "KinematicState",
    "CollisionShape",
    "collision_shapes",
    "fix_joints",
    "planning_urdf",
    "joint_limits",
    "set_joint_limits",
    "find_example_robot_data",
    "panda_urdf_path",
    "PANDA_HOME",
]

# pytorch-kinematics' URDF parser prints a warning for every tag it does not know.
_urdf_core.on_error = lambda message: None

BUILTIN_ROBOTS = ("planar3", "panda")
# Cells of the voxel grid over one collision mesh's bounding box, at most (the pitch grows for a
# larger mesh): bounds the memory and time of ``body_points="auto"`` whatever the mesh.
MESH_MAX_VOXELS = 8192
MESH_QUERY_BLOCK = 256  # grid cells per nearest-surface query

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


@dataclasses.dataclass(frozen=True)
class BodySpheres:
    """Spheres fixed in link frames: ``links[u]``, ``offsets[u]`` (3,) in metres, ``radii[u]``."""

    links: tuple[str, ...]
    offsets: np.ndarray  # (U, 3)
    radii: np.ndarray  # (U,)

    def __post_init__(self):
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        radii = np.asarray(self.radii, dtype=np.float64).reshape(-1)
        if not (len(self.links) == offsets.shape[0] == radii.shape[0]):
            raise ValueError(
                f"body points: expected equal counts of links, offsets and radii, got "
                f"{len(self.links)}, {offsets.shape[0]}, {radii.shape[0]}"
            )
        if not np.all(np.isfinite(offsets)) or not np.all(np.isfinite(radii)):
            raise ValueError("body points: offsets and radii must be finite")
        if np.any(radii < 0):
            bad = int(np.flatnonzero(radii < 0)[0])
            raise ValueError(f"body points: expected radii >= 0, got radius {radii[bad]} for point {bad} on '{self.links[bad]}'")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "radii", radii)

    @classmethod
    def from_spec(cls, spec: Sequence[dict]) -> "BodySpheres":
        """Build from a list of entries, each either a single sphere
        ``{link, offset: [x, y, z], radius}`` or a segment ``{link, start, end, count, radius}``
        that places ``count`` spheres evenly on (start, end]."""
        links, offsets, radii = [], [], []
        for i, entry in enumerate(spec):
            if "link" not in entry or "radius" not in entry:
                raise ValueError(f"body points entry {i}: expected keys 'link' and 'radius', got {sorted(entry)}")
            if "offset" in entry:
                pts = np.asarray(entry["offset"], dtype=np.float64).reshape(1, 3)
            elif {"start", "end", "count"} <= set(entry):
                start = np.asarray(entry["start"], dtype=np.float64)
                end = np.asarray(entry["end"], dtype=np.float64)
                count = int(entry["count"])
                if count < 1:
                    raise ValueError(f"body points entry {i}: expected count >= 1, got {count}")
                frac = np.arange(1, count + 1, dtype=np.float64)[:, None] / count
                pts = start + frac * (end - start)
            else:
                raise ValueError(f"body points entry {i}: expected 'offset' or 'start'/'end'/'count', got {sorted(entry)}")
            links += [str(entry["link"])] * len(pts)
            offsets.append(pts)
            radii += [float(entry["radius"])] * len(pts)
        return cls(tuple(links), np.concatenate(offsets, 0), np.asarray(radii))

    @classmethod
    def from_link_spheres(cls, mapping: Mapping[str, Sequence[dict]]) -> "BodySpheres":
        """Build from ``{link: [entry, ...]}`` where each entry is ``{offset, radius}`` or a segment
        ``{start, end, count, radius}`` (as in :meth:`from_spec`, without the ``link`` key)."""
        spec = []
        for link, entries in mapping.items():
            if not isinstance(entries, (list, tuple)):
                raise ValueError(f"body points: expected a list of spheres for link '{link}', got {type(entries).__name__}")
            spec += [{**dict(e), "link": link} for e in entries]
        if not spec:
            raise ValueError("body points: expected at least one sphere, got an empty mapping")
        return cls.from_spec(spec)

    @classmethod
    def load(cls, path: str | Path) -> "BodySpheres":
        """Read a YAML file: a list of :meth:`from_spec` entries, a dict with key ``body_points``
        holding such a list, or a mapping ``{link: [spheres]}`` (:meth:`from_link_spheres`)."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"body points: YAML file not found: {path}")
        spec = yaml.safe_load(path.read_text())
        if isinstance(spec, dict) and "body_points" in spec:
            spec = spec["body_points"]
        if isinstance(spec, dict):
            return cls.from_link_spheres(spec)
        if isinstance(spec, list):
            return cls.from_spec(spec)
        raise ValueError(f"body points: {path}: expected a list of spheres or a mapping link -> spheres, got {type(spec).__name__}")

    @classmethod
    def from_urdf(
        cls,
        urdf: str,
        links: Sequence[str] | None = None,
        spacing: float = 0.5,
        box_cells: int = 2,
        mesh_pitch: float = 0.02,
        base_dir: str | Path | None = None,
        package_dirs: Mapping[str, str | Path] | Sequence[str | Path] | None = None,
        prune: bool = True,
        fit: str = "none",
        fit_options: Mapping | None = None,
    ) -> "BodySpheres":
        """Spheres covering every ``<collision>`` shape of a URDF (text), in link frames.

        * ``sphere``: kept as is;
        * ``cylinder`` (radius r, length L): a chain of n = ceil(L / (spacing·r)) spheres on the
          axis at the centres of n equal slices, radius sqrt(r² + (L/2n)²), so every slice (and
          thus the whole cylinder, caps included) lies inside its sphere;
        * ``box``: a grid of cells (at most ``box_cells`` per unit of the smallest side along each
          axis), one sphere per cell centred on it with the cell's half-diagonal as radius;
        * ``mesh``: loaded with trimesh and covered by cubic voxels of side ``mesh_pitch``: a voxel
          is kept if its centre is inside the mesh or within the half-diagonal of the surface, and
          gets a sphere of the half-diagonal's radius (every point of the solid lies in such a
          voxel; the grid has at most ``MESH_MAX_VOXELS`` cells, a coarser pitch for a larger
          mesh). Mesh files are found relative to ``base_dir``; ``package://name/...`` through
          :func:`package_roots` (``package_dirs``: ``{name: folder}`` or a list of folders).

        ``links`` restricts the result to those links. With ``prune``, spheres that lie inside
        another sphere of the same link are dropped. Links that cannot move are not dropped here
        (:class:`Robot` does that).

        ``fit`` ``"auto"`` or ``"all"`` fits a compact set of spheres to the links with a mesh or
        box (``"auto"``) or to every link (``"all"``) instead (:func:`tgo.spheres.fit_urdf`, with
        ``fit_options`` as :class:`tgo.spheres.SphereFitConfig` fields, e.g. ``budget``)."""
        if fit != "none":
            from .spheres import SphereFitConfig, fit_urdf

            cfg = SphereFitConfig.from_mapping({**dict(fit_options or {}), "fit": fit})
            return fit_urdf(urdf, base_dir, package_dirs, cfg, links, spacing=spacing, box_cells=box_cells,
                            mesh_pitch=mesh_pitch, prune=prune).body
        if not spacing > 0:
            raise ValueError(f"body points: expected spacing > 0, got {spacing}")
        shapes = collision_shapes(urdf)
        if links is not None:
            shapes = [sh for sh in shapes if sh.link in set(links)]
        out_links, centres, radii = [], [], []
        for sh in shapes:
            c, r = _cover_shape(sh, spacing, box_cells, mesh_pitch, base_dir, package_dirs)
            out_links += [sh.link] * len(r)
            centres.append(c)
            radii.append(r)
        if not out_links:
            raise ValueError("body points: the URDF has no collision shapes" + (f" on links {list(links)}" if links else ""))
        body = cls(tuple(out_links), np.concatenate(centres, 0), np.concatenate(radii, 0))
        return body.pruned() if prune else body

    def pruned(self, tol: float = 1e-9) -> "BodySpheres":
        """Drop spheres contained in another sphere of the same link (the first of equal ones stays).
        Pairs are compared a block of rows at a time (about 4M pairs), so memory stays bounded."""
        keep = np.ones(len(self.links), dtype=bool)
        links = np.asarray(self.links)
        for link in dict.fromkeys(self.links):
            idx = np.flatnonzero(links == link)
            c, r = self.offsets[idx], self.radii[idx]
            rows = max(1, (1 << 22) // len(idx))
            for start in range(0, len(idx), rows):
                ca, ra = c[start : start + rows], r[start : start + rows]
                dist = np.sqrt(np.maximum(((ca[:, None] - c[None]) ** 2).sum(-1), 0.0))  # (rows, n)
                inside = dist + ra[:, None] <= r[None, :] + tol  # [i, j]: sphere start+i inside sphere j
                inside[np.arange(len(ca)), start + np.arange(len(ca))] = False
                rows_inside = [np.flatnonzero(row) for row in inside]
                for a, hits in enumerate(rows_inside, start):
                    for b in hits:
                        # i inside j: drop i, unless they are equal (j inside i too) and i comes first
                        equal = np.linalg.norm(c[a] - c[b]) + r[b] <= r[a] + tol
                        if keep[idx[b]] and not (equal and a < b):
                            keep[idx[a]] = False
                            break
        return self.subset(keep)

    def subset(self, mask) -> "BodySpheres":
        """The spheres selected by a boolean mask (U,) or index array."""
        idx = np.arange(len(self.links))[np.asarray(mask)]
        return BodySpheres(tuple(self.links[i] for i in idx), self.offsets[idx], self.radii[idx])

    def replace_links(self, other: "BodySpheres") -> "BodySpheres":
        """These spheres with every link that ``other`` names replaced by ``other``'s spheres."""
        mine = [i for i, l in enumerate(self.links) if l not in set(other.links)]
        kept = self.subset(np.asarray(mine, dtype=np.int64))
        return BodySpheres(
            kept.links + other.links, np.concatenate([kept.offsets, other.offsets]), np.concatenate([kept.radii, other.radii])
        )

    def to_spec(self) -> dict[str, list[dict]]:
        """``{link: [{offset, radius}, ...]}``, the YAML override format of :meth:`load`."""
        out: dict[str, list[dict]] = {}
        for l, o, r in zip(self.links, self.offsets, self.radii):
            out.setdefault(l, []).append({"offset": [float(v) for v in o], "radius": float(r)})
        return out


# ---------------------------------------------------------------------- URDF collision geometry
@dataclasses.dataclass(frozen=True)
class CollisionShape:
    """One ``<collision>`` element: ``kind`` in sphere/cylinder/box/mesh, ``transform`` (4, 4) of
    the shape in its link's frame, and its parameters (``radius``, ``length``, ``size``,
    ``filename``, ``scale``). Cylinders are along the shape's z axis, centred at its origin."""

    link: str
    kind: str
    transform: np.ndarray
    params: dict


def _floats(text: str | None, default: Sequence[float]) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=np.float64)
    return np.asarray([float(v) for v in text.split()], dtype=np.float64)


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw -> rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_matrix` (pitch in [-π/2, π/2])."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def _origin(elem) -> np.ndarray:
    T = np.eye(4)
    o = elem.find("origin") if elem is not None else None
    if o is not None:
        T[:3, :3] = rpy_matrix(_floats(o.get("rpy"), (0, 0, 0)))
        T[:3, 3] = _floats(o.get("xyz"), (0, 0, 0))
    return T


def _parse_urdf(urdf: str | bytes):
    """The root element of a URDF given as text or bytes (any XML encoding declaration)."""
    if isinstance(urdf, str) and urdf.lstrip().startswith("<?xml"):
        urdf = urdf.encode("utf-8")  # the parser reads the declaration's encoding only from bytes
        urdf = re.sub(rb"^\s*<\?xml[^>]*\?>", b'<?xml version="1.0" encoding="utf-8"?>', urdf)
    try:
        return ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise ValueError(f"robot: could not parse URDF: {exc}") from exc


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
    root = _parse_urdf(urdf)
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
    by_name = {j.get("name"): j for j in _parse_urdf(urdf).findall("joint")}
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


def set_joint_limits(urdf: str | bytes, limits: Mapping[str, Sequence[float]]) -> str:
    """The URDF text with ``<limit lower upper>`` of the named joints set to ``limits``
    ``{joint: (lower, upper)}`` (rad or m); other attributes of the tag are kept."""
    root = _parse_urdf(urdf)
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


def collision_shapes(urdf: str) -> list[CollisionShape]:
    """Every ``<collision>`` shape of a URDF given as text, in document order."""
    root = _parse_urdf(urdf)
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
                params = {"size": _floats(g.get("size"), (0, 0, 0))}
            elif g.tag == "mesh":
                params = {"filename": g.get("filename"), "scale": _floats(g.get("scale"), (1, 1, 1))}
            else:
                raise ValueError(f"robot: link '{name}': unsupported collision geometry <{g.tag}>")
            shapes.append(CollisionShape(name, g.tag, T, params))
    return shapes


def package_roots(package: str, base_dir=None, package_dirs=None) -> list[Path]:
    """Folders that may hold ROS package ``package`` (for ``package://package/...`` paths), in
    order: ``package_dirs`` (a mapping ``{name: folder}`` or folders that are packages or hold
    them, as ``--package-path`` gives), ``$ROS_PACKAGE_PATH``, ``share/`` of every prefix in
    ``$AMENT_PREFIX_PATH`` and ``$CMAKE_PREFIX_PATH``, the share folders of the example-robot-data
    package, and the folders above ``base_dir`` (the URDF's) named ``package``."""
    dirs: list[Path] = []
    if isinstance(package_dirs, Mapping):
        if package in package_dirs:
            dirs.append(Path(package_dirs[package]))
        search = []
    else:
        search = [Path(d) for d in package_dirs or ()]
    search += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        search += [Path(d) / "share" for d in os.environ.get(var, "").split(os.pathsep) if d]
    try:
        erd = find_example_robot_data()
        search += [erd.parent, erd, erd / "robots"]  # share/, share/example-robot-data, its robots/
    except ValueError:
        pass
    for d in search:
        dirs += [d] if d.name == package else [d / package]
    if base_dir is not None:  # a package folder above the URDF
        dirs += [p for p in [Path(base_dir), *Path(base_dir).parents] if p.name == package]
    return list(dict.fromkeys(dirs))


def _resolve_mesh(filename: str, base_dir, package_dirs) -> Path:
    if filename.startswith("package://"):
        rest = filename[len("package://") :].lstrip("/")  # package:///name/... (an empty host) is package://name/...
        pkg, _, rest = rest.partition("/")
        roots = package_roots(pkg, base_dir, package_dirs)
        for root in roots:
            if (root / rest).is_file():
                return root / rest
        raise ValueError(f"robot: mesh '{filename}' not found: no folder of package '{pkg}' holds {rest}; pass "
                         f"--package-path DIR (package_dirs=[DIR]) with DIR the folder '{pkg}' or a folder that holds it")
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    path = Path(filename)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    if not path.is_file():
        raise ValueError(f"robot: mesh file not found: {path}")
    return path


def load_collision_mesh(sh: CollisionShape, base_dir, package_dirs):
    """The trimesh mesh of a ``mesh`` collision shape, in its own frame with the URDF's scale
    applied; an unreadable or empty file is a ValueError that names the link and the file."""
    import trimesh

    path = _resolve_mesh(sh.params["filename"], base_dir, package_dirs)
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh and its format readers raise many kinds
        raise ValueError(f"robot: link '{sh.link}': cannot read collision mesh {path} ({type(exc).__name__}: {exc})") from None
    if not hasattr(mesh, "vertices") or len(mesh.vertices) == 0 or len(getattr(mesh, "faces", ())) == 0:
        raise ValueError(f"robot: link '{sh.link}': collision mesh {path} holds no triangles")
    mesh.apply_transform(np.diag([*sh.params["scale"], 1.0]))  # URDF scale, per axis
    return mesh


def _cover_shape(sh: CollisionShape, spacing, box_cells, mesh_pitch, base_dir, package_dirs) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (n, 3) in the link frame and radii (n,) covering one collision shape."""
    if sh.kind == "sphere":
        local, radii = np.zeros((1, 3)), np.array([sh.params["radius"]])
    elif sh.kind == "cylinder":
        r, L = sh.params["radius"], sh.params["length"]
        n = max(1, int(math.ceil(L / (spacing * r) - 1e-9))) if r > 0 else 1
        z = -L / 2 + (np.arange(n) + 0.5) * L / n
        local = np.stack([np.zeros(n), np.zeros(n), z], 1)
        radii = np.full(n, math.sqrt(r * r + (L / (2 * n)) ** 2))
    elif sh.kind == "box":
        size = np.abs(sh.params["size"])
        cell = max(size.min(), 1e-9) / max(int(box_cells), 1)
        cell = max(cell, size.max() / 16)  # at most 16 cells along any axis
        counts = np.maximum(1, np.ceil(size / cell - 1e-9)).astype(int)
        axes = [(-s / 2 + (np.arange(k) + 0.5) * s / k) for s, k in zip(size, counts)]
        local = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        radii = np.full(len(local), 0.5 * float(np.linalg.norm(size / counts)))
    elif sh.kind == "mesh":
        local, radii = mesh_spheres(load_collision_mesh(sh, base_dir, package_dirs), mesh_pitch)
    else:  # pragma: no cover - collision_shapes rejects others
        raise ValueError(f"robot: unsupported collision shape '{sh.kind}'")
    centres = local @ sh.transform[:3, :3].T + sh.transform[:3, 3]
    return centres, radii


def mesh_spheres(mesh, pitch: float, max_voxels: int = MESH_MAX_VOXELS) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (n, 3), radii (n,)) covering a trimesh mesh: cubic voxels of side
    ``pitch`` whose centre is inside the mesh or within the voxel's half-diagonal of its surface,
    each with a sphere of that half-diagonal's radius. For a mesh that is not watertight only the
    surface is covered. The grid over the mesh's bounding box has at most ``max_voxels`` cells:
    for a larger mesh the pitch grows until it fits, so memory and time stay bounded."""
    import trimesh

    if not pitch > 0:
        raise ValueError(f"mesh spheres: expected pitch > 0, got {pitch}")
    lo, hi = mesh.bounds
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("mesh spheres: the mesh has no finite vertices")
    while np.prod(np.floor((hi - lo) / pitch) + 2) > max_voxels:
        pitch *= 1.1
    half = pitch * math.sqrt(3.0) / 2
    axes = [np.arange(a - pitch / 2, b + pitch, pitch) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    # nearest surface points a block of cells at a time: trimesh's query holds every
    # (cell, candidate triangle) pair at once, gigabytes for a fine mesh
    dist = np.concatenate([trimesh.proximity.closest_point(mesh, grid[i : i + MESH_QUERY_BLOCK])[1]
                           for i in range(0, len(grid), MESH_QUERY_BLOCK)])
    keep = dist <= half
    if mesh.is_watertight:
        keep |= mesh.contains(grid)
    centres = grid[keep]
    return centres, np.full(len(centres), half)


def fix_joints(urdf: str, values: Mapping[str, float]) -> str:
    """The URDF text with the named joints turned into fixed joints at ``values`` (m or rad):
    the joint motion is folded into the joint's origin; ``<mimic>`` joints of a fixed joint
    are fixed as well (at multiplier·value + offset)."""
    root = _parse_urdf(urdf)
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
        axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else None, (1, 0, 0))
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


# ---------------------------------------------------------------------- example-robot-data
def find_example_robot_data() -> Path:
    """The ``share/example-robot-data`` folder of the ``example-robot-data`` package (its
    ``robots/`` holds the URDFs). Looked up, in order, in ``$TGO_EXAMPLE_ROBOT_DATA``, the
    installed distribution's file list, and ``cmeel.prefix/share/example-robot-data`` under every
    site-packages folder; raises ValueError with the install command if none is found."""
    tried = []
    env = os.environ.get("TGO_EXAMPLE_ROBOT_DATA")
    candidates: list[Path] = [Path(env)] if env else []
    try:
        from importlib import metadata

        dist = metadata.distribution("example-robot-data")
        for f in dist.files or ():
            parts = Path(str(f)).parts
            if "example-robot-data" in parts and "robots" in parts:
                i = parts.index("example-robot-data")
                candidates.append(Path(dist.locate_file(Path(*parts[: i + 1]))))
                break
    except Exception:  # not installed, or no RECORD
        pass
    import site
    import sysconfig

    dirs = [sysconfig.get_paths().get(k) for k in ("purelib", "platlib")] + list(sys.path)
    try:
        dirs += site.getsitepackages() + [site.getusersitepackages()]
    except Exception:
        pass
    for d in dirs:
        if d:
            candidates.append(Path(d) / "cmeel.prefix" / "share" / "example-robot-data")
    for c in candidates:
        tried.append(str(c))
        if (c / "robots").is_dir():
            return c
    raise ValueError(
        "robot 'panda': the example-robot-data package was not found (looked in "
        f"{', '.join(dict.fromkeys(tried)) or 'nothing'}); install it with `pip install example-robot-data` "
        "or set TGO_EXAMPLE_ROBOT_DATA to the folder that holds its robots/"
    )


def panda_urdf_path() -> Path:
    """Path of example-robot-data's ``panda_collision.urdf`` (collision shapes are primitives)."""
    path = find_example_robot_data() / "robots" / PANDA_SPEC["urdf"]
    if not path.is_file():
        raise ValueError(f"robot 'panda': {path} is missing from the example-robot-data installation")
    return path


@dataclasses.dataclass
class KinematicState:
    """Link frames from one FK pass and the points derived from them.

    Points are ordered ``[end effector, body point 0, ..., body point U-1]`` (K = U + 1)
    and already reduced to the robot's P task axes.
    """

    positions: Tensor  # (..., K, P)
    joint_axes: Tensor  # (M, Bf, 3) world axes of the motions (M = D without mimic joints)
    joint_origins: Tensor  # (M, Bf, 3) world origins of the motions
    points_world: Tensor  # (K, Bf, 3) world point positions
    robot: "Robot"
    batch_shape: torch.Size

    def jacobians(self) -> Tensor:
        """Positional Jacobians of every point, (..., K, P, D)."""
        r = self.robot._consts(self.points_world)
        z, o, p = self.joint_axes, self.joint_origins, self.points_world
        lever = p[:, None] - o[None]  # (K, D, Bf, 3)
        rev = torch.linalg.cross(z[None].expand_as(lever), lever, dim=-1)
        cols = torch.where(r["is_revolute"][None, :, None, None], rev, z[None].expand_as(lever))
        cols = cols * r["point_mask"][:, :, None, None]  # (K, D, Bf, 3)
        cols = cols[..., r["task_axes"]]  # (K, M, Bf, P)
        J = self.to_joints(cols.permute(2, 0, 3, 1))  # (Bf, K, P, D)
        return J.reshape(*self.batch_shape, *J.shape[1:])

    def to_joints(self, x: Tensor) -> Tensor:
        """Per-motion values (..., M) -> per-joint values (..., D): a mimic frame's column is added
        to its leader's, times the multiplier (no-op without mimic joints)."""
        A = self.robot._consts(self.points_world)["motion_map"]
        return x if A is None else x @ A

    def from_joints(self, x: Tensor) -> Tensor:
        """Per-joint (..., D) -> per-motion (..., M) values, the transpose of :meth:`to_joints`."""
        A = self.robot._consts(self.points_world)["motion_map"]
        return x if A is None else x @ A.T

    def every(self, step: int) -> "KinematicState":
        """This state at every ``step``-th sample of the last batch dimension (e.g. the waypoints
        of an upsampled trajectory), without recomputing FK."""
        if step == 1:
            return self
        *lead, n = self.batch_shape

        def pick(t: Tensor) -> Tensor:  # (X, Bf, 3) -> (X, B'·n', 3)
            t = t.reshape(t.shape[0], *lead, n, t.shape[-1])[..., ::step, :]
            return t.reshape(t.shape[0], -1, t.shape[-1])

        pos = self.positions[..., ::step, :, :]
        return KinematicState(pos, pick(self.joint_axes), pick(self.joint_origins), pick(self.points_world),
                              self.robot, pos.shape[:-2])

    def jacobian_world(self, point: int = 0, per_motion: bool = False) -> Tensor:
        """Full 3-D positional Jacobian of one point, (..., 3, D) in world coordinates (rows not
        reduced to the task axes); columns of joints that do not move the point are zero.
        ``per_motion``: (..., 3, M), one column per motion (see :meth:`to_joints`)."""
        r = self.robot._consts(self.points_world)
        z, o = self.joint_axes, self.joint_origins  # (D, Bf, 3)
        p = self.points_world[point]  # (Bf, 3)
        rev = torch.linalg.cross(z, p[None] - o, dim=-1)
        cols = torch.where(r["is_revolute"][:, None, None], rev, z) * r["point_mask"][point][:, None, None]
        J = cols.permute(1, 2, 0)  # (Bf, 3, M)
        if not per_motion:
            J = self.to_joints(J)
        return J.reshape(*self.batch_shape, *J.shape[1:])

    def vjp(self, point_grads: Tensor) -> Tensor:
        """Σ_k J_kᵀ g_k for task-space gradients ``point_grads`` (..., K, P) -> (..., D),
        without forming the Jacobians.

        For a revolute joint j with world axis z_j through o_j, J_kᵀ g_k summed over the points
        it moves is z_j · (Σ_k p_k × g_k − o_j × Σ_k g_k); for a prismatic one z_j · Σ_k g_k.
        The six per-point sums [g_k, p_k × g_k] are stacked as (Bf, 6, K) and contracted with the
        (K, D) point-joint mask in one GEMM."""
        r = self.robot._consts(self.points_world)
        Bf, K = self.points_world.shape[1], self.points_world.shape[0]
        g = point_grads.reshape(Bf, K, point_grads.shape[-1])  # (Bf, K, P)
        if g.shape[-1] == 3 and self.robot.task_axes == (0, 1, 2):
            p = self.positions.reshape(Bf, K, 3)  # the world points, (Bf, K, 3)
        else:
            g3 = g.new_zeros(Bf, K, 3)
            g3[..., r["task_axes"]] = g
            g, p = g3, self.points_world.transpose(0, 1)
        gx, gy, gz = g.unbind(-1)
        px, py, pz = p.unbind(-1)
        six = torch.stack([gx, gy, gz, py * gz - pz * gy, pz * gx - px * gz, px * gy - py * gx], 1)  # (Bf, 6, K)
        sums = (six.reshape(Bf * 6, K) @ r["point_mask"]).reshape(Bf, 6, -1)  # (Bf, 6, D)
        sum_g, sum_pxg = sums[:, :3], sums[:, 3:]
        z = self.joint_axes.permute(1, 2, 0)  # (Bf, 3, D)
        o = self.joint_origins.permute(1, 2, 0)
        pris = (z * sum_g).sum(1)  # (Bf, D)
        rev = (z * (sum_pxg - torch.linalg.cross(o, sum_g, dim=1))).sum(1)
        out = self.to_joints(torch.where(r["is_revolute"], rev, pris))  # (Bf, D)
        return out.reshape(*self.batch_shape, -1)

    def point_vjp(self, point_vectors: Tensor, first: int = 0) -> Tensor:
        """J_kᵀ a_k for every point separately (not summed): task-space vectors ``point_vectors``
        (..., K', P) on the points ``first .. first+K'-1`` -> (..., K', D), without forming the
        Jacobians. These are the rows of a residual's joint-space Jacobian, from which a
        Gauss–Newton curvature Σ_k w_k (J_kᵀ a_k)(J_kᵀ a_k)ᵀ is built.

        For a revolute joint j (axis z_j through o_j), a_k · (z_j × (p_k − o_j)) =
        z_j · (p_k × a_k) − (z_j × o_j) · a_k; for a prismatic one z_j · a_k. With the per-point
        [a_k, p_k × a_k] (Bf, K', 6) and the per-joint screw columns (Bf, 6, D) this is one
        batched matrix product, masked by the point-joint ancestry."""
        r = self.robot._consts(self.points_world)
        K = point_vectors.shape[-2]
        pts = slice(first, first + K)
        Bf = self.points_world.shape[1]
        a = point_vectors.reshape(Bf, K, point_vectors.shape[-1])
        if a.shape[-1] != 3 or self.robot.task_axes != (0, 1, 2):
            a3 = a.new_zeros(Bf, K, 3)
            a3[..., r["task_axes"]] = a
            a = a3
        p = self.points_world[pts].transpose(0, 1)  # (Bf, K', 3)
        six = torch.cat([a, torch.linalg.cross(p, a, dim=-1)], -1)  # (Bf, K', 6)
        z = self.joint_axes.transpose(0, 1)  # (Bf, D, 3)
        o = self.joint_origins.transpose(0, 1)
        rev = r["is_revolute"][None, :, None]
        top = torch.where(rev, -torch.linalg.cross(z, o, dim=-1), z)  # (Bf, D, 3): multiplies a
        bottom = torch.where(rev, z, torch.zeros_like(z))  # multiplies p × a
        screws = torch.cat([top, bottom], -1).transpose(1, 2)  # (Bf, 6, D)
        out = self.to_joints((six @ screws) * r["point_mask"][pts])  # (Bf, K', D)
        return out.reshape(*self.batch_shape, K, -1)


class Robot:
    """A kinematic chain from a URDF with an end effector and body spheres.

    Use :meth:`builtin` or :meth:`from_urdf`; the URDF may also be given as text or bytes in
    any encoding (:func:`planning_urdf`). Joint values follow ``joint_names`` (the URDF's
    movable joints in pytorch-kinematics order, without mimic joints, which follow their
    leader). Positions live in ``task_dim`` = P coordinates (``task_axes`` of the world frame):
    2 for the planar arm, 3 for spatial arms. The root link stays fixed in the world (a floating
    base is fixed; ``notes`` says so). ``unlimited_joints`` names the joints whose URDF gives no
    limits (NaN in ``lower``/``upper``): a :class:`tgo.Planner` refuses the robot until they
    are given.
    """

    def __init__(
        self,
        urdf: str | bytes,
        end_effector: str,
        body: BodySpheres,
        task_axes: Sequence[int] = (0, 1, 2),
        ee_offset: Sequence[float] = (0.0, 0.0, 0.0),
        name: str = "robot",
    ):
        self.name = name
        urdf, self.notes = planning_urdf(urdf)
        self._urdf = urdf
        self.sphere_fit = None  # the tgo.spheres.SphereFit that gave the body spheres, if any
        try:
            chain = pk.build_chain_from_urdf(urdf)
        except Exception as exc:  # the parser raises many kinds of errors
            raise ValueError(f"robot '{name}': could not parse URDF: {exc}") from exc
        self._chain64 = chain
        try:  # the FK that tgo runs: float64 URDF constants, one pass over the tree
            self._tree = KinematicTree.from_urdf(urdf)
        except ValueError as exc:
            raise ValueError(f"robot '{name}': {exc}") from None
        tree = self._tree
        self.joint_names: list[str] = list(tree.joint_names)  # mimic joints follow their leader: not DOFs
        self.link_names: list[str] = list(chain.get_frame_names(exclude_fixed=False))
        self.dof = len(self.joint_names)
        if self.dof == 0:
            raise ValueError(f"robot '{name}': expected at least one movable joint, the URDF has none")
        for link in (end_effector, *body.links):
            if link not in chain.frame_to_idx:
                raise ValueError(f"robot '{name}': unknown link '{link}', expected one of {self.link_names}")
        # Links that no joint moves (the base) are left out of the body: their spheres would add
        # a constant to the obstacle cost and could never be moved out of a collision.
        moving = tree.ancestor_mask.any(0)  # (F,) frame has a movable ancestor joint
        self.static_links = tuple(l for l in self.link_names if not bool(moving[chain.frame_to_idx[l]]))
        keep = np.array([bool(moving[chain.frame_to_idx[l]]) for l in body.links], dtype=bool)
        if body.links and not keep.any():
            raise ValueError(f"robot '{name}': every body sphere is on a link that cannot move ({sorted(set(body.links))}), "
                             "so none would react to an obstacle: give spheres on the moving links with --body-spheres FILE")
        if not keep.all():
            body = body.subset(keep)
        task_axes = tuple(int(a) for a in task_axes)
        if not task_axes or any(a not in (0, 1, 2) for a in task_axes) or len(set(task_axes)) != len(task_axes):
            raise ValueError(f"robot '{name}': expected task_axes as distinct values in (0, 1, 2), got {task_axes}")
        self.task_axes = task_axes
        self.task_dim = len(task_axes)
        self.end_effector_link = end_effector
        self.body = body
        self.num_body_points = len(body.links)
        low, high, self.unlimited_joints = joint_limits(urdf, self.joint_names)
        self.lower = torch.tensor(low, dtype=torch.float64)  # (D,) NaN where the URDF gives no limit
        self.upper = torch.tensor(high, dtype=torch.float64)
        self.body_radii = torch.as_tensor(body.radii, dtype=torch.float64)

        point_links = [end_effector, *body.links]
        self._point_frame_idx = torch.tensor([chain.frame_to_idx[l] for l in point_links], dtype=torch.long)
        offsets = np.concatenate([np.asarray(ee_offset, dtype=np.float64).reshape(1, 3), body.offsets], 0)
        self._point_offsets = torch.as_tensor(offsets)  # (K, 3)
        # Jacobians are built over the M motions (frames a joint moves: the joints' own, then mimic
        # frames) and mapped to the D joints by the (M, D) multipliers (None without mimic joints).
        ancestors = tree.motion_ancestor_mask.to(torch.float64)  # (M, F)
        self._point_mask = ancestors[:, self._point_frame_idx].T.contiguous()  # (K, M)
        self._dof_frame_idx = tree.motion_frame_idx.clone()  # (M,)
        self._is_revolute = tree.motion_revolute.clone()  # (M,)
        self._axes = tree.motion_axes.clone()  # (M, 3) unit axes, parsed in float64
        self._motion_map = tree.motion_map.clone() if tree.has_mimic else None  # (M, D)
        # (M, M): motion i is motion j or one of its ancestors (for derivatives of Jacobians)
        self._joint_ancestor = tree.motion_ancestor_mask[:, tree.motion_frame_idx].to(torch.bool)
        self._cache: dict = {}
        ee_idx = chain.frame_to_idx[end_effector]
        self._skeleton_idx = torch.as_tensor(chain.parents_indices[ee_idx], dtype=torch.long).reshape(-1)
        self._readout = self._readout_matrix()

    def _readout_matrix(self) -> Tensor:
        """(K + 2D, 4F) float64: the point positions, joint axes and joint origins as linear
        combinations of the frames' pose columns (the tree's (F, 4, Bf, 3) layout), so one GEMM
        reads all of them off one FK pass. Row k (a point on frame f with offset o):
        [o, 1] at columns 4f..4f+3 (R o + t); row K + j (joint j moving frame f, axis a):
        [a, 0] (R a); row K + D + j: [0, 0, 0, 1] (t)."""
        K, D, F = len(self._point_frame_idx), self._tree.num_motions, self._tree.num_frames
        S = torch.zeros(K + 2 * D, 4 * F, dtype=torch.float64)
        for k, f in enumerate(self._point_frame_idx.tolist()):
            S[k, 4 * f : 4 * f + 3] = self._point_offsets[k]
            S[k, 4 * f + 3] = 1.0
        for j, f in enumerate(self._dof_frame_idx.tolist()):
            S[K + j, 4 * f : 4 * f + 3] = self._axes[j]
            S[K + D + j, 4 * f + 3] = 1.0
        return S

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        end_effector: str,
        body_points: Sequence[dict] | Mapping | BodySpheres | str | Path | None = None,
        task_axes: Sequence[int] = (0, 1, 2),
        ee_offset: Sequence[float] = (0.0, 0.0, 0.0),
        name: str | None = None,
        fixed_joints: Mapping[str, float] | None = None,
        sphere_options: Mapping | None = None,
        package_dirs: Mapping[str, str | Path] | Sequence[str | Path] | None = None,
        limits: Mapping[str, Sequence[float]] | None = None,
    ) -> "Robot":
        """Load a URDF file (any XML encoding). ``body_points`` is a :class:`BodySpheres`, a list
        of entries for :meth:`BodySpheres.from_spec`, a YAML file (see :meth:`BodySpheres.load`),
        ``"auto"``: spheres derived from the URDF's collision shapes (:meth:`BodySpheres.from_urdf`,
        with ``sphere_options``; links with a mesh or box get fitted spheres,
        :func:`tgo.spheres.fit_urdf`, whose figures stay in ``sphere_fit``), or a fit's settings
        ``{budget: N, ...}`` (:class:`tgo.spheres.SphereFitConfig`; also as a YAML file
        ``body_points: {budget: N}``). Meshes are looked up relative to the URDF and
        ``package://`` paths through ``package_dirs`` (see :func:`package_roots`). Without body
        points the end effector alone is checked for collision. ``fixed_joints`` ``{joint:
        value}`` turns joints into fixed ones (:func:`fix_joints`), e.g. a gripper's fingers;
        ``limits`` ``{joint: (lower, upper)}`` sets joint limits (:func:`set_joint_limits`), e.g.
        for a joint whose URDF gives none."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"robot: URDF file not found: {path}")
        urdf = path.read_bytes()  # bytes: the parser honours the file's encoding declaration
        if fixed_joints:
            urdf = fix_joints(urdf, fixed_joints)
        if limits:
            urdf = set_joint_limits(urdf, limits)
        sphere_fit = None
        if isinstance(body_points, (str, Path)) and body_points != "auto":
            from .spheres import fit_request

            body_points = fit_request(body_points) or body_points
        if isinstance(body_points, Mapping) or (isinstance(body_points, str) and body_points == "auto"):
            from .spheres import fit_urdf, split_options

            options = {**dict(sphere_options or {}), **(dict(body_points) if isinstance(body_points, Mapping) else {})}
            cfg, cover = split_options(options)
            sphere_fit = fit_urdf(urdf, base_dir=path.parent, package_dirs=package_dirs, config=cfg, **cover)
            body = sphere_fit.body
        elif isinstance(body_points, (str, Path)):
            body = BodySpheres.load(body_points)
        elif body_points is None:
            body = BodySpheres((end_effector,), np.zeros((1, 3)), np.zeros(1))
        elif isinstance(body_points, BodySpheres):
            body = body_points
        else:
            body = BodySpheres.from_spec(body_points)
        robot = cls(urdf, end_effector, body, task_axes, ee_offset, name or path.stem)
        robot.sphere_fit = sphere_fit
        return robot

    @classmethod
    def builtin(cls, name: str, **options) -> "Robot":
        """A robot shipped with tgo or found offline: ``"planar3"`` (tgo/robots) or ``"panda"``
        (the Franka Panda of the ``example-robot-data`` package, see :meth:`panda`; ``options``
        go there)."""
        if name not in BUILTIN_ROBOTS:
            raise ValueError(f"robot: unknown built-in robot '{name}', expected one of {list(BUILTIN_ROBOTS)}")
        if name == "panda":
            return cls.panda(**options)
        if options:
            raise ValueError(f"robot '{name}': unexpected options {sorted(options)}")
        root = resources.files("tgo") / "robots"
        spec = yaml.safe_load((root / f"{name}.yaml").read_text())
        body = BodySpheres.from_spec(spec["body_points"])
        return cls(
            (root / spec["urdf"]).read_text(),
            spec["end_effector"],
            body,
            spec.get("task_axes", (0, 1, 2)),
            spec.get("ee_offset", (0.0, 0.0, 0.0)),
            spec.get("name", name),
        )

    @classmethod
    def panda(
        cls,
        body_points: str | Path | BodySpheres | None = None,
        finger_opening: float | None = None,
        end_effector: str | None = None,
        ee_offset: Sequence[float] | None = None,
        sphere_options: Mapping | None = None,
    ) -> "Robot":
        """The Franka Panda from example-robot-data's ``panda_collision.urdf`` (offline).

        The 7 arm joints are the degrees of freedom; the finger joints are fixed at
        ``finger_opening`` (m per finger, default 0.01). Body spheres come from the collision
        primitives (:meth:`BodySpheres.from_urdf`, ``sphere_options``); the base ``panda_link0``
        cannot move and is left out. ``body_points`` overrides them: a YAML file or
        :class:`BodySpheres`; a YAML mapping ``{link: [spheres]}`` replaces the spheres of the
        links it names and keeps the others, a YAML list replaces all of them."""
        spec = PANDA_SPEC
        path = panda_urdf_path()
        opening = spec["finger_opening"] if finger_opening is None else float(finger_opening)
        if not 0.0 <= opening <= 0.04:
            raise ValueError(f"robot 'panda': expected finger_opening in [0, 0.04] m, got {opening}")
        urdf = fix_joints(path.read_text(), {j: opening for j in spec["finger_joints"]})
        body = BodySpheres.from_urdf(urdf, base_dir=path.parent, **dict(sphere_options or {}))
        if isinstance(body_points, BodySpheres):
            body = body_points
        elif body_points is not None:
            raw = yaml.safe_load(Path(body_points).read_text()) if Path(body_points).is_file() else None
            override = BodySpheres.load(body_points)
            per_link = isinstance(raw, dict) and "body_points" not in raw
            body = body.replace_links(override) if per_link else override
        return cls(
            urdf,
            end_effector or spec["end_effector"],
            body,
            spec["task_axes"],
            spec["ee_offset"] if ee_offset is None else ee_offset,
            spec["name"],
        )

    def __repr__(self) -> str:
        return f"Robot('{self.name}', dof={self.dof}, task_dim={self.task_dim}, body_points={self.num_body_points})"

    # ------------------------------------------------------------------ constants per device/dtype
    def _consts(self, like: Tensor) -> dict:
        key = (like.device, like.dtype)
        if key not in self._cache:
            kw = dict(device=like.device)
            self._cache[key] = dict(
                point_frame_idx=self._point_frame_idx.to(**kw),
                point_offsets=self._point_offsets.to(like),
                point_mask=self._point_mask.to(like),
                dof_frame_idx=self._dof_frame_idx.to(**kw),
                is_revolute=self._is_revolute.to(**kw),
                joint_ancestor=self._joint_ancestor.to(**kw),
                axes=self._axes.to(like),
                task_axes=torch.tensor(self.task_axes, dtype=torch.long, device=like.device),
                lower=self.lower.to(like),
                upper=self.upper.to(like),
                radii=self.body_radii.to(like),
                skeleton_idx=self._skeleton_idx.to(**kw),
                readout=self._readout.to(like),
                motion_map=None if self._motion_map is None else self._motion_map.to(like),
            )
        return self._cache[key]

    @property
    def compile_kinematics(self) -> bool:
        """Run the forward kinematics under ``torch.compile`` (off by default; the first call
        compiles, later calls with new shapes may recompile)."""
        return self._tree.compile

    @compile_kinematics.setter
    def compile_kinematics(self, value: bool) -> None:
        self._tree.compile = bool(value)

    def limits(self, like: Tensor) -> tuple[Tensor, Tensor]:
        """Joint limits (D,), (D,) on ``like``'s device and dtype."""
        c = self._consts(like)
        return c["lower"], c["upper"]

    def reach(self) -> float:
        """An upper bound (m) of the distance from the root link's origin (the base) to any point
        of the robot: along the tree, the lengths of the joint origins' offsets, plus the travel
        of prismatic joints (their largest finite limit), plus the farthest body sphere's (or the
        end effector's) offset and radius on its link."""
        tree = self._tree
        travel = np.zeros(tree.num_frames)
        lo, hi = self.lower.numpy(), self.upper.numpy()
        for m, f in enumerate(tree.motion_frame_idx.tolist()):
            if not bool(tree.motion_revolute[m]):
                j = int(tree.motion_joint[m])
                ends = [abs(v) for v in (lo[j], hi[j]) if math.isfinite(v)]
                travel[f] = abs(float(tree.motion_scale[m])) * max(ends, default=0.0) + abs(float(tree.motion_offset[m]))
        out = np.zeros(tree.num_frames)
        steps = np.linalg.norm(tree.origins[:, :3, 3].numpy(), axis=1)
        for f in range(1, tree.num_frames):  # parents come before children
            out[f] = out[int(tree.parents[f])] + steps[f] + travel[f]
        frames = self._point_frame_idx.numpy()
        extent = np.linalg.norm(self._point_offsets.numpy(), axis=1) + np.concatenate([[0.0], self.body.radii])
        return float((out[frames] + extent).max())

    def check_limits(self) -> None:
        """ValueError naming the joints whose URDF gives no limits (``unlimited_joints``):
        planning keeps every joint within its limits, so it needs them."""
        if self.unlimited_joints:
            names = self.unlimited_joints
            raise ValueError(
                f"robot '{self.name}': joint{'s' if len(names) > 1 else ''} {', '.join(repr(n) for n in names)} "
                f"{'have' if len(names) > 1 else 'has'} no <limit lower=... upper=...> in the URDF and planning keeps "
                f"every joint within its limits: pass them with --joint-limit {names[0]}=LOWER,UPPER (rad or m; "
                "tgo.Robot.from_urdf(..., limits={joint: (lower, upper)})), freeze the joint with --fixed-joint "
                f"{names[0]}=VALUE, or add the limits to the URDF (type 'continuous' for an unlimited revolute joint)")

    def radii(self, like: Tensor) -> Tensor:
        """Body-sphere radii (U,) on ``like``'s device and dtype."""
        return self._consts(like)["radii"]

    def check_configuration(self, q: Tensor, what: str = "q") -> None:
        if not isinstance(q, Tensor) or q.ndim < 1 or q.shape[-1] != self.dof:
            shape = tuple(q.shape) if isinstance(q, Tensor) else type(q).__name__
            raise ValueError(f"{what}: expected (..., {self.dof}) joint values for robot '{self.name}', got {shape}")
        if not torch.isfinite(q).all():
            raise ValueError(f"{what}: joint values must be finite, got NaN or inf")

    def within_limits(self, q: Tensor, tol: float = 0.0) -> Tensor:
        """(...,) bool: every joint of ``q`` (..., D) within limits (± tol)."""
        lo, hi = self.limits(q)
        return ((q >= lo - tol) & (q <= hi + tol)).all(-1)

    # ------------------------------------------------------------------ kinematics
    def kinematics(self, q: Tensor, validate: bool = True) -> KinematicState:
        """One FK pass for ``q`` (..., D): all points (end effector first, then body points).
        ``validate=False`` skips the shape/finiteness check (the optimizer's inner loop)."""
        if validate:
            self.check_configuration(q)
        c = self._consts(q)
        batch_shape = q.shape[:-1]
        qf = q.reshape(-1, self.dof)
        W = self._tree.forward_columns(qf)  # (F, 4, Bf, 3) pose columns of every frame
        Bf, K, D = qf.shape[0], c["point_frame_idx"].shape[0], self._tree.num_motions
        out = (c["readout"] @ W.reshape(-1, Bf * 3)).reshape(-1, Bf, 3)  # one GEMM, (K + 2D, Bf, 3)
        pw, z, o = out[:K], out[K : K + D], out[K + D :]  # points, joint axes, joint origins
        pos = (pw if self.task_axes == (0, 1, 2) else pw[..., c["task_axes"]]).transpose(0, 1)  # (Bf, K, P)
        return KinematicState(
            positions=pos.reshape(*batch_shape, *pos.shape[1:]),
            joint_axes=z,
            joint_origins=o,
            points_world=pw,
            robot=self,
            batch_shape=batch_shape,
        )

    def end_effector(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """End-effector positions (..., P) and Jacobians (..., P, D)."""
        st = self.kinematics(q)
        J = st.jacobians()
        return st.positions[..., 0, :], J[..., 0, :, :]

    def body_points(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Body-point positions (..., U, P) and Jacobians (..., U, P, D)."""
        st = self.kinematics(q)
        J = st.jacobians()
        return st.positions[..., 1:, :], J[..., 1:, :, :]

    def link_frames(self, q: Tensor) -> dict[str, Tensor]:
        """World transforms (..., 4, 4) of every link, for drawing."""
        self.check_configuration(q)
        c = self._consts(q)
        T = self._tree.forward(q.reshape(-1, self.dof))
        return {n: T[self._tree.frame_to_idx[n]].reshape(*q.shape[:-1], 4, 4) for n in self.link_names}

    def skeleton(self, q: Tensor) -> Tensor:
        """Origins of the frames from the root to the end-effector link, then the end-effector
        point: (..., L, P), for drawing the arm as a polyline."""
        self.check_configuration(q)
        c = self._consts(q)
        _, t = self._tree.forward_rt(q.reshape(-1, self.dof))
        pts = t[c["skeleton_idx"]]  # (L, Bf, 3)
        ee = self.kinematics(q, validate=False).points_world[:1]  # (1, Bf, 3)
        pts = torch.cat([pts, ee], 0)[..., c["task_axes"]].transpose(0, 1)
        return pts.reshape(*q.shape[:-1], *pts.shape[1:])
