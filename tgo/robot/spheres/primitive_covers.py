"""Spheres covering URDF collision shapes, shape by shape (the covers of :meth:`tgo.BodySpheres.from_urdf`).

Spheres stay spheres; a cylinder becomes a chain of spheres on its axis; a box is covered by a
grid of cells, one sphere per cell; a mesh (loaded with trimesh) is covered by cubic voxels, one
sphere per voxel that the solid touches (:func:`mesh_spheres`). Every point of a shape lies
inside a sphere of its cover.

Example::

    import numpy as np
    from tgo.robot.spheres.primitive_covers import cover_shape
    from tgo.robot.urdf import CollisionShape
    can = CollisionShape("link", "cylinder", np.eye(4), {"radius": 0.05, "length": 0.3})
    centres, radii = cover_shape(can, spacing=0.5, box_cells=2, mesh_pitch=0.02, base_dir=None, package_dirs=None)
    centres.shape, radii.shape                      # (12, 3), (12,)
"""

from __future__ import annotations

import math

import numpy as np

from tgo.robot.packages import resolve_mesh
from tgo.robot.urdf import CollisionShape

__all__ = ["MESH_MAX_VOXELS", "load_collision_mesh", "cover_shape", "mesh_spheres"]

# Cells of the voxel grid over one collision mesh's bounding box, at most (the pitch grows for a
# larger mesh): bounds the memory and time of ``body_spheres="auto"`` whatever the mesh.
MESH_MAX_VOXELS = 8192
MESH_QUERY_BLOCK = 256  # grid cells per nearest-surface query


def load_collision_mesh(sh: CollisionShape, base_dir, package_dirs):
    """The trimesh mesh of a ``mesh`` collision shape, in its own frame with the URDF's scale
    applied; an unreadable or empty file is a ValueError that names the link and the file."""
    import trimesh

    path = resolve_mesh(sh.params["filename"], base_dir, package_dirs)
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh and its format readers raise many kinds
        raise ValueError(f"robot: link '{sh.link}': cannot read collision mesh {path} ({type(exc).__name__}: {exc})") from None
    if not hasattr(mesh, "vertices") or len(mesh.vertices) == 0 or len(getattr(mesh, "faces", ())) == 0:
        raise ValueError(f"robot: link '{sh.link}': collision mesh {path} holds no triangles")
    mesh.apply_transform(np.diag([*sh.params["scale"], 1.0]))  # URDF scale, per axis
    return mesh


def cover_shape(sh: CollisionShape, spacing, box_cells, mesh_pitch, base_dir, package_dirs) -> tuple[np.ndarray, np.ndarray]:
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
