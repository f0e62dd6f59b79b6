"""Obstacle scenes with analytic signed distances, batched over problems.

A :class:`Scene` holds primitive obstacles grouped by type. Every type has a signed-distance
function in :data:`SDF_FUNCTIONS` (the dispatch table of :mod:`tgo.scene.signed_distance`): ``sphere``
(also the sphere sets made from point clouds, :meth:`Scene.from_points`), ``box`` (oriented
boxes, 2-D or 3-D) and ``cylinder`` (3-D, any axis); new shapes are added there without touching
the planner.

Example::

    import torch, tgo
    scene = tgo.Scene.spheres(torch.tensor([[0.6, 0.4]]), torch.tensor([0.1]))   # 2-D
    d, grad = scene.signed_distance(torch.zeros(1, 5, 2))                        # (1, 5), (1, 5, 2)
    batch = tgo.Scene.stack([scene, tgo.Scene.spheres(torch.tensor([[0., 1.]]), torch.tensor([0.2]))])

    box = tgo.Scene.boxes([[0.5, 0.0, 0.1]], [[0.05, 0.1, 0.1]])                 # axis-aligned
    can = tgo.Scene.cylinders([[0.5, 0.2, 0.06]], radii=[0.033], half_lengths=[0.06])
    points = torch.rand(500, 3, dtype=torch.float64) * 0.2 + torch.tensor([0.3, -0.3, 0.0], dtype=torch.float64)
    cloud = tgo.Scene.from_points(points, resolution=0.02)                      # voxel spheres
    scene3d = tgo.Scene.merge([box, can, cloud])
    d3, g3 = scene3d.signed_distance(torch.rand(1, 10, 3, dtype=torch.float64))  # (1, 10), (1, 10, 3)
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import torch
from torch import Tensor

from tgo.scene.broadphase import GRID_KEYS, build_grid
from tgo.scene.signed_distance import FAR, SDF_FUNCTIONS

__all__ = ["Scene", "SDF_FUNCTIONS", "FAR"]


def _as_float(x, like: Tensor | None = None) -> Tensor:
    t = torch.as_tensor(x) if like is None else torch.as_tensor(x, dtype=like.dtype, device=like.device)
    if not t.is_floating_point():
        t = t.to(torch.float64)
    return t


def _batched(t: Tensor, ndim: int, what: str) -> Tensor:
    """(K, ...) -> (1, K, ...); (B, K, ...) unchanged."""
    if t.ndim == ndim - 1:
        t = t[None]
    if t.ndim != ndim:
        raise ValueError(f"scene: expected {what} with {ndim - 1} or {ndim} dimensions, got shape {tuple(t.shape)}")
    return t


@dataclasses.dataclass
class Scene:
    """Obstacles for a batch of B problems (B = 1 broadcasts to any batch).

    ``primitives[type]`` maps parameter names to tensors with leading dims (B, K); a boolean
    ``valid`` (B, K) marks padding. ``dim`` is the task-space dimension P (2 or 3)."""

    primitives: dict[str, dict[str, Tensor]]
    dim: int

    def __post_init__(self):
        for kind in self.primitives:
            if kind not in SDF_FUNCTIONS:
                raise ValueError(f"scene: unknown obstacle type '{kind}', expected one of {sorted(SDF_FUNCTIONS)}")

    # ------------------------------------------------------------------ builders
    @classmethod
    def empty(cls, dim: int, dtype=torch.float64, device=None) -> "Scene":
        """A scene with no obstacles."""
        return cls.spheres(torch.zeros(0, dim, dtype=dtype, device=device), torch.zeros(0, dtype=dtype, device=device))

    @classmethod
    def spheres(cls, centers, radii) -> "Scene":
        """Spheres (circles for P = 2): centers (K, P) or (B, K, P), radii (K,) or (B, K)."""
        centers = torch.as_tensor(centers)
        if not centers.is_floating_point():
            centers = centers.to(torch.float64)
        radii = torch.as_tensor(radii, dtype=centers.dtype, device=centers.device)
        if centers.ndim == 2:
            centers = centers[None]
        if radii.ndim == 1:
            radii = radii[None]
        if centers.ndim != 3 or centers.shape[-1] not in (2, 3):
            raise ValueError(f"scene: expected sphere centers (K, P) or (B, K, P) with P in (2, 3), got {tuple(centers.shape)}")
        if radii.shape != centers.shape[:2]:
            raise ValueError(f"scene: expected sphere radii of shape {tuple(centers.shape[:2])}, got {tuple(radii.shape)}")
        if not (torch.isfinite(centers).all() and torch.isfinite(radii).all()):
            raise ValueError("scene: sphere centers and radii must be finite")
        if (radii < 0).any():
            raise ValueError(f"scene: expected sphere radii >= 0, got min {radii.min().item():.4g}")
        valid = torch.ones(radii.shape, dtype=torch.bool, device=radii.device)
        return cls({"sphere": {"centers": centers, "radii": radii, "valid": valid}}, centers.shape[-1])

    @classmethod
    def boxes(cls, centers, half_sizes, rotations=None) -> "Scene":
        """Oriented boxes: centers (K, P) or (B, K, P), half_sizes (K, P) or (B, K, P) > 0,
        rotations (K, P, P) or (B, K, P, P) whose columns are the box axes (identity if None)."""
        c = _batched(_as_float(centers), 3, "box centers (K, P)")
        h = _batched(_as_float(half_sizes, c), 3, "box half_sizes (K, P)")
        P = c.shape[-1]
        if P not in (2, 3) or h.shape != c.shape:
            raise ValueError(f"scene: expected box centers and half_sizes of one shape (B, K, P) with P in (2, 3), got {tuple(c.shape)}, {tuple(h.shape)}")
        if rotations is None:
            R = torch.eye(P, dtype=c.dtype, device=c.device).expand(*c.shape[:2], P, P).clone()
        else:
            R = _batched(_as_float(rotations, c), 4, "box rotations (K, P, P)")
        if R.shape != (*c.shape, P):
            raise ValueError(f"scene: expected box rotations of shape {(*c.shape, P)}, got {tuple(R.shape)}")
        eye = torch.eye(P, dtype=R.dtype, device=R.device)
        if R.numel() and (R.transpose(-1, -2) @ R - eye).abs().max() > 1e-6:
            raise ValueError("scene: expected orthonormal box rotations")
        if not (torch.isfinite(c).all() and torch.isfinite(h).all()) or (h <= 0).any():
            raise ValueError("scene: expected finite box centers and half_sizes > 0")
        valid = torch.ones(c.shape[:2], dtype=torch.bool, device=c.device)
        return cls({"box": {"centers": c, "half_sizes": h, "rotations": R, "valid": valid}}, P)

    @classmethod
    def cylinders(cls, centers, radii, half_lengths, axes=None) -> "Scene":
        """Solid cylinders (3-D): centers (K, 3) or (B, K, 3) (axis midpoints), radii and
        half_lengths (K,) or (B, K), axes (K, 3) or (B, K, 3) (normalized; +z if None)."""
        c = _batched(_as_float(centers), 3, "cylinder centers (K, 3)")
        if c.shape[-1] != 3:
            raise ValueError(f"scene: expected cylinder centers (K, 3) or (B, K, 3), got {tuple(c.shape)}")
        r = _batched(_as_float(radii, c), 2, "cylinder radii (K,)")
        hl = _batched(_as_float(half_lengths, c), 2, "cylinder half_lengths (K,)")
        if axes is None:
            u = c.new_zeros(c.shape)
            u[..., 2] = 1.0
        else:
            u = _batched(_as_float(axes, c), 3, "cylinder axes (K, 3)")
        if r.shape != c.shape[:2] or hl.shape != c.shape[:2] or u.shape != c.shape:
            raise ValueError(
                f"scene: expected cylinder radii/half_lengths {tuple(c.shape[:2])} and axes {tuple(c.shape)}, "
                f"got {tuple(r.shape)}, {tuple(hl.shape)}, {tuple(u.shape)}"
            )
        norm = torch.linalg.vector_norm(u, dim=-1, keepdim=True)
        if (norm <= 0).any() or (r <= 0).any() or (hl <= 0).any():
            raise ValueError("scene: expected nonzero cylinder axes and radii, half_lengths > 0")
        valid = torch.ones(c.shape[:2], dtype=torch.bool, device=c.device)
        prims = {"centers": c, "axes": u / norm, "radii": r, "half_lengths": hl, "valid": valid}
        return cls({"cylinder": prims}, 3)

    @classmethod
    def from_points(cls, points, resolution: float, radius: float | None = None, padding: float = 0.0) -> "Scene":
        """A sphere set covering a point cloud (K, P) by the voxel method of
        :func:`tgo.scene.pointcloud.voxel_spheres` (``resolution`` = voxel side, m)."""
        from tgo.scene.pointcloud import voxel_spheres

        pts = points.detach().cpu().numpy() if isinstance(points, Tensor) else points
        centers, radii = voxel_spheres(pts, resolution, radius=radius, padding=padding)
        dtype = points.dtype if isinstance(points, Tensor) and points.is_floating_point() else torch.float64
        return cls.spheres(torch.as_tensor(centers, dtype=dtype), torch.as_tensor(radii, dtype=dtype))

    def broad_phase(self, reach: float) -> "Scene":
        """This scene for queries that need distances exact only within ``reach`` (m), such as an
        obstacle cost that vanishes beyond its margin: large sphere sets (point clouds) are
        hashed into a grid once (:func:`tgo.scene.broadphase.build_grid`), so that a sphere farther than
        the reach from a point costs that point no search. Within the reach the distances and gradients equal
        those of this scene; beyond it they are at least ``reach`` (or ``FAR``). Returns ``self``
        where the grid would not save work. Report clearances with the scene itself."""
        prims = dict(self.primitives)
        sph = prims.get("sphere")
        if sph is None or any(n in sph for n in GRID_KEYS):
            return self
        grid = build_grid(sph["centers"], sph["radii"], sph["valid"], float(reach))
        if grid is None:
            return self
        prims["sphere"] = {**sph, **grid}
        return Scene(prims, self.dim)

    def _check_plain(self, what: str) -> None:
        if any(n in p for p in self.primitives.values() for n in GRID_KEYS):
            raise ValueError(f"scene: cannot {what} a scene made by broad_phase(); {what} the original scenes")

    @staticmethod
    def _common_dim(scenes: Sequence["Scene"], what: str) -> int:
        """The one task-space dimension of ``scenes``, which are to ``what`` (merge or stack): at
        least one, none made by :meth:`broad_phase`."""
        if not scenes:
            raise ValueError(f"scene: expected at least one scene to {what}")
        for s in scenes:
            s._check_plain(what)
        dims = {s.dim for s in scenes}
        if len(dims) != 1:
            raise ValueError(f"scene: expected scenes of one dimension, got {sorted(dims)}")
        return dims.pop()

    @staticmethod
    def merge(scenes: Sequence["Scene"]) -> "Scene":
        """One scene holding the obstacles of all ``scenes`` (same problems: batch B or 1 each);
        primitives of one type are concatenated."""
        dim = Scene._common_dim(scenes, "merge")
        sizes = {s.batch_size for s in scenes} - {1}
        if len(sizes) > 1:
            raise ValueError(f"scene: expected scenes with batch 1 or one common batch size, got {sorted(sizes)}")
        B = sizes.pop() if sizes else 1
        out: dict[str, dict[str, Tensor]] = {}
        for s in scenes:
            for kind, p in s.primitives.items():
                p = {n: t.expand(B, *t.shape[1:]) for n, t in p.items()}
                if kind not in out:
                    out[kind] = dict(p)
                else:
                    out[kind] = {n: torch.cat([out[kind][n], p[n].to(out[kind][n])], 1) for n in out[kind]}
        return Scene(out, dim)

    @staticmethod
    def stack(scenes: Sequence["Scene"]) -> "Scene":
        """One batched scene from single-problem scenes, padding each type to the largest count."""
        dim = Scene._common_dim(scenes, "stack")
        scenes = [s for sc in scenes for s in sc.unbind()]
        kinds = sorted({k for s in scenes for k in s.primitives})
        out: dict[str, dict[str, Tensor]] = {}
        for kind in kinds:
            groups = [s.primitives.get(kind) for s in scenes]
            ref = next(g for g in groups if g is not None)
            K = max(g["valid"].shape[1] for g in groups if g is not None)
            stacked = {}
            for name, ref_t in ref.items():
                parts = []
                for g in groups:
                    t = g[name] if g is not None else ref_t[:, :0]
                    pad = K - t.shape[1]
                    if pad:
                        filler = t.new_zeros((t.shape[0], pad, *t.shape[2:]))
                        t = torch.cat([t, filler], 1)
                    parts.append(t)
                stacked[name] = torch.cat(parts, 0)
            out[kind] = stacked
        return Scene(out, dim)

    # ------------------------------------------------------------------ queries
    @property
    def batch_size(self) -> int:
        return max(p["valid"].shape[0] for p in self.primitives.values()) if self.primitives else 1

    @property
    def num_obstacles(self) -> Tensor:
        """(B,) number of valid primitives per problem."""
        return sum(p["valid"].sum(1) for p in self.primitives.values())

    def unbind(self) -> list["Scene"]:
        """The B single-problem scenes."""
        return [self[b] for b in range(self.batch_size)]

    def __getitem__(self, b: int) -> "Scene":
        prims = {}
        for kind, p in self.primitives.items():
            i = b if p["valid"].shape[0] > 1 else 0
            prims[kind] = {n: t[i : i + 1] for n, t in p.items()}
        return Scene(prims, self.dim)

    def take(self, idx: Tensor) -> "Scene":
        """The scenes of problems ``idx`` (a long tensor on any device); a broadcast (B = 1) scene stays as is."""
        prims = {}
        for kind, p in self.primitives.items():
            rows = idx.to(p["valid"].device)
            prims[kind] = {n: (t[rows] if p["valid"].shape[0] > 1 else t) for n, t in p.items()}
        return Scene(prims, self.dim)

    def to(self, device=None, dtype=None) -> "Scene":
        def move(t):
            return t.to(device=device, dtype=dtype) if t.is_floating_point() else t.to(device=device)

        return Scene({k: {n: move(t) for n, t in p.items()} for k, p in self.primitives.items()}, self.dim)

    def signed_distance(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Signed distance to the nearest obstacle and its gradient.

        points (B, ..., P) with B equal to the scene's batch (or either being 1).
        Returns d (B, ...) (negative inside an obstacle, ``FAR`` where there is none)
        and grad (B, ..., P)."""
        if points.shape[-1] != self.dim:
            raise ValueError(f"scene: expected points with {self.dim} coordinates, got {points.shape[-1]}")
        B = max(points.shape[0], self.batch_size)
        lead = points.shape[1:-1]
        flat = points.reshape(points.shape[0], -1, self.dim).expand(B, -1, -1)
        d = grad = None
        for kind, params in self.primitives.items():
            if params["valid"].shape[1] == 0:  # no primitive of this type (e.g. Scene.empty())
                continue
            params = {n: t.to(device=flat.device, dtype=flat.dtype if t.is_floating_point() else t.dtype) for n, t in params.items()}
            params = {n: t.expand(B, *t.shape[1:]) for n, t in params.items()}
            dk, gk = SDF_FUNCTIONS[kind](flat, params)
            if d is None:  # the first kind seen (FAR where it has no valid primitive)
                d, grad = dk, gk
                continue
            closer = dk < d
            d = torch.where(closer, dk, d)
            grad = torch.where(closer[..., None], gk, grad)
        if d is None:
            d, grad = flat.new_full(flat.shape[:2], FAR), torch.zeros_like(flat)
        return d.reshape(B, *lead), grad.reshape(B, *lead, self.dim)
