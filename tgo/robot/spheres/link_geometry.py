"""A link's collision geometry as solids: meshes, hull, samples, and unions of spheres against them.

:func:`link_geometry` turns a URDF's ``<collision>`` shapes into trimesh meshes per link (primitives
become meshes); the sphere fit (:mod:`tgo.robot.spheres.fit`) samples their surfaces and, by generalized
winding numbers (:func:`winding_number`), their interiors, and measures a union of spheres against
them: its distance to points (:func:`distance_to_union`), its Monte Carlo volume and how far it
sticks out of the link's convex hull.

A hull of more than 200 vertices is replaced by the hull of 200 of them, chosen by farthest-point
sampling: it lies inside the exact hull, so the volume ratio and the overshoot read high, never low.

Example::

    import numpy as np, trimesh
    from tgo.robot.spheres.link_geometry import distance_to_union, winding_number
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    winding_number(ball, np.array([[0.0, 0, 0], [0.2, 0, 0]]))        # ~[1, 0]
    distance_to_union(np.array([[0.3, 0, 0]]), np.zeros((1, 3)), np.array([0.1]))   # [0.2]
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from tgo.robot.spheres.primitive_covers import load_collision_mesh
from tgo.robot.urdf import CollisionShape, collision_shapes

__all__ = ["link_geometry", "link_mesh", "winding_number", "sample_link", "distance_to_union", "union_volume", "overshoot"]

_MAX_WINDING_FACES = 5000  # larger shapes are tested for containment as their convex hull
_WINDING_PAIRS = 2_000_000  # interior samples are fewer on large meshes: at most this many point-triangle pairs
_MIN_INTERIOR = 300
_MAX_HULL_VERTICES = 200  # larger hulls are replaced by the hull of 200 of their vertices (an inner hull)


def _shape_mesh(sh: CollisionShape, base_dir, package_dirs):
    """The collision shape as a trimesh mesh in its own frame (URDF cylinders along z)."""
    import trimesh

    if sh.kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=sh.params["radius"])
    if sh.kind == "cylinder":
        return trimesh.creation.cylinder(radius=sh.params["radius"], height=sh.params["length"], sections=48)
    if sh.kind == "box":
        return trimesh.creation.box(extents=np.abs(sh.params["size"]))
    return load_collision_mesh(sh, base_dir, package_dirs)


def link_geometry(urdf: str, base_dir: str | Path | None = None, package_dirs: Mapping[str, str | Path] | None = None,
                  links: Sequence[str] | None = None) -> dict[str, list[tuple]]:
    """``{link: [(trimesh.Trimesh, T (4, 4) link-frame transform), ...]}`` of a URDF's
    ``<collision>`` shapes (text), in document order; primitives become meshes."""
    out: dict[str, list[tuple]] = {}
    for sh in collision_shapes(urdf):
        if links is None or sh.link in set(links):
            out.setdefault(sh.link, []).append((_shape_mesh(sh, base_dir, package_dirs), sh.transform))
    return out


def link_mesh(geoms: Sequence[tuple]):
    """The link's shapes in the link frame: (list of meshes, their convex hull)."""
    import trimesh

    meshes = []
    for mesh, T in geoms:
        m = mesh.copy()
        m.apply_transform(np.asarray(T, dtype=np.float64))
        meshes.append(m)
    vertices = np.concatenate([m.vertices for m in meshes])
    try:
        hull = trimesh.convex.convex_hull(vertices)
        if len(hull.vertices) > _MAX_HULL_VERTICES:  # a hull of its farthest-spread vertices: inside the exact one
            hull = trimesh.convex.convex_hull(hull.vertices[_farthest_points(hull.vertices, _MAX_HULL_VERTICES)])
        if not hull.volume > 0:
            raise ValueError("flat hull")
    except Exception:  # flat or degenerate geometry (qhull refuses it): its bounding box, 0.1 mm thick at least
        lo, hi = vertices.min(0), vertices.max(0)
        hull = trimesh.creation.box(extents=np.maximum(hi - lo, 1e-4))
        hull.apply_translation((lo + hi) / 2)
    return meshes, hull


def winding_number(mesh, pts: np.ndarray, chunk: int = 2_000_000) -> np.ndarray:
    """(n,) generalized winding number of a triangle mesh at each point (≈ 1 inside a closed
    mesh, ≈ 0 outside): the triangles' solid angles over 4π (Van Oosterom–Strackee), exact and
    deterministic, in chunks of at most ``chunk`` point-triangle pairs."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
    centre = tri.reshape(-1, 3).mean(0)
    tri = (tri - centre).astype(np.float32)  # float32 after centring: solid angles to ~1e-6
    pts = (pts - centre).astype(np.float32)
    corners = [tri[:, j, i][None] for j in range(3) for i in range(3)]  # 9 x (1, F)
    out = np.zeros(len(pts))
    step = max(1, chunk // max(len(tri), 1))
    for s in range(0, len(pts), step):
        p = pts[s : s + step, :, None]  # (n, 3, 1)
        ax, ay, az, bx, by, bz, cx, cy, cz = (corners[k] - p[:, k % 3] for k in range(9))  # (n, F) each
        la, lb, lc = np.sqrt(ax * ax + ay * ay + az * az), np.sqrt(bx * bx + by * by + bz * bz), np.sqrt(cx * cx + cy * cy + cz * cz)
        num = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la \
            + (cx * ax + cy * ay + cz * az) * lb
        out[s : s + step] = np.arctan2(num, den).sum(1, dtype=np.float64) / (2 * math.pi)
    return out


def _farthest_points(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of n points chosen by farthest-point sampling from the first (deterministic)."""
    idx = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(n - 1):
        idx.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[idx[-1]], axis=1))
    return np.asarray(idx)


def _inside(meshes, hull, pts: np.ndarray) -> np.ndarray:
    """(n,) bool: inside any shape, by winding number (a shape that is not watertight, or has
    more than ``_MAX_WINDING_FACES`` triangles, counts as its convex hull)."""
    inside = np.zeros(len(pts), dtype=bool)
    outside_hull = _plane_distance(hull, pts) > 0
    for m in meshes:
        solid = m if m.is_watertight and len(m.faces) <= _MAX_WINDING_FACES else m.convex_hull
        todo = ~inside & ~outside_hull
        if todo.any():
            inside[todo] |= np.abs(winding_number(solid, pts[todo])) > 0.5
    return inside


def sample_link(meshes, hull, n_surface: int, n_interior: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples (n_surface, 3) spread over the shapes by area, and up to n_interior
    interior samples (rejection sampling in the bounding box)."""
    import trimesh

    areas = np.array([m.area for m in meshes])
    if not areas.sum() > 0:
        raise ValueError("body spheres: a link's collision meshes have no surface area")
    counts = np.maximum(1, np.round(n_surface * areas / areas.sum()).astype(int))
    surface = np.concatenate([trimesh.sample.sample_surface(m, int(c), seed=int(rng.integers(2**31)))[0]
                              for m, c in zip(meshes, counts)])
    lo, hi = hull.bounds
    fill = max(hull.volume / max(np.prod(hi - lo), 1e-18), 1e-3)
    faces = sum(len(m.faces) for m in meshes)
    n_interior = min(n_interior, max(_MIN_INTERIOR, int(_WINDING_PAIRS / max(faces, 1))))  # bounded work on large meshes
    interior = np.zeros((0, 3))
    for _ in range(4):
        box = rng.uniform(lo, hi, (int(min(1.5 * n_interior / fill, 200000)), 3))
        interior = np.concatenate([interior, box[_inside(meshes, hull, box)]])[:n_interior]
        if len(interior) >= n_interior:
            break
    return surface, interior


def distance_to_union(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(n,) distance of each point to the union of spheres (0 inside), exact."""
    from scipy.spatial.distance import cdist

    return np.maximum((cdist(points, centres) - radii[None]).min(1), 0.0)


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    th = math.pi * (1 + 5**0.5) * i
    return np.stack([r * np.cos(th), r * np.sin(th), z], 1)


def union_volume(centres, radii, n: int, rng, hull=None) -> tuple[float, float]:
    """Monte Carlo volume of a union of spheres (of its part outside ``hull``, if given) and its
    standard error, from uniform samples in the union's bounding box."""
    lo, hi = (centres - radii[:, None]).min(0), (centres + radii[:, None]).max(0)
    box = np.prod(hi - lo)
    pts = rng.uniform(lo, hi, (n, 3))
    hit = distance_to_union(pts, centres, radii) <= 0
    if hull is not None:
        hit[hit] = _plane_distance(hull, pts[hit]) > 0
    p = float(hit.mean())
    return box * p, box * math.sqrt(max(p * (1 - p), 1.0 / n) / n)


def _plane_distance(hull, pts: np.ndarray) -> np.ndarray:
    """(n,) largest signed distance to the hull's facet planes (> 0 outside the convex hull)."""
    offsets = (hull.face_normals * hull.triangles[:, 0]).sum(1)
    return (pts @ hull.face_normals.T - offsets[None]).max(1)


def overshoot(centres, radii, hull, per_sphere: int = 400) -> float:
    """Largest distance of the union's surface outside the convex hull."""
    import trimesh

    dirs = _fibonacci_sphere(per_sphere)
    pts = (centres[:, None] + radii[:, None, None] * dirs[None]).reshape(-1, 3)
    own = np.repeat(np.arange(len(radii)), per_sphere)
    from scipy.spatial.distance import cdist

    d = cdist(pts, centres) - radii[None]
    d[np.arange(len(pts)), own] = np.inf
    on_union = d.min(1) >= -1e-12  # not inside another sphere
    out = pts[on_union][_plane_distance(hull, pts[on_union]) > 0]
    if len(out) == 0:
        return 0.0
    _, dist, _ = trimesh.proximity.closest_point(hull, out)
    return float(dist.max())
