"""Obstacle scenes with analytic signed distances, batched over problems.

A :class:`Scene` holds primitive obstacles grouped by type. Every type has a signed-distance
function in :data:`SDF_FUNCTIONS` (the dispatch table): ``sphere`` (also the sphere sets made
from point clouds, :meth:`Scene.from_points`), ``box`` (oriented boxes, 2-D or 3-D) and
``cylinder`` (3-D, any axis); new shapes are added there without touching the planner.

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
import math
from typing import Callable, Sequence

import torch
from torch import Tensor

from .broadphase import GRID_KEYS, build_grid, nearest_candidates

__all__ = ["Scene", "SDF_FUNCTIONS", "FAR"]

FAR = 1.0e6  # distance reported where a scene has no obstacle (m); finite so costs never see inf
CHUNK_ELEMENTS = 1 << 22  # B·Q·K distances evaluated at once by the SDFs of large primitive sets
SEARCH_ELEMENTS = 1 << 24  # float32 distances per chunk of the nearest-sphere search (64 MB)
EXACT_SPHERES = 8  # up to this many spheres the sphere SDF compares exact distances directly (faster for few)


def _sphere_sdf(points: Tensor, params: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """Signed distance to the nearest of K spheres (circles in 2-D).

    points (B, Q, P); params: ``centers`` (B, K, P), ``radii`` (B, K), ``valid`` (B, K).
    Returns d (B, Q) and its gradient (B, Q, P)."""
    centers, radii, valid = params["centers"], params["radii"], params["valid"]
    diff = points[:, :, None, :] - centers[:, None, :, :]  # (B, Q, K, P)
    dist = torch.linalg.vector_norm(diff, dim=-1)  # (B, Q, K)
    sd = torch.where(valid[:, None, :], dist - radii[:, None, :], torch.full_like(dist, FAR))
    d, k = sd.min(dim=-1)  # (B, Q)
    near = torch.gather(diff, 2, k[:, :, None, None].expand(-1, -1, 1, diff.shape[-1])).squeeze(2)
    norm = torch.gather(dist, 2, k[:, :, None]).squeeze(2)
    grad = near / norm.clamp_min(1e-12)[..., None]
    grad = torch.where((d < FAR)[..., None], grad, torch.zeros_like(grad))
    return d, grad


def _gather(params: dict[str, Tensor], k: Tensor) -> dict[str, Tensor]:
    """Parameters (B, K, ...) of the primitives ``k`` (B, Q) -> (B, Q, ...)."""
    out = {}
    for name, t in params.items():
        idx = k.reshape(*k.shape, *([1] * (t.ndim - 2))).expand(*k.shape, *t.shape[2:])
        out[name] = torch.gather(t, 1, idx)
    return out


def _nearest(points: Tensor, params: dict[str, Tensor], all_dist, one) -> tuple[Tensor, Tensor]:
    """Shared driver: ``all_dist(points (B, q, P), params) -> (B, q, K)`` distances to every
    primitive, evaluated in chunks of the points; then ``one(points, gathered params)`` gives the
    exact distance and gradient to the nearest one. Invalid (padding) primitives are ignored;
    where none is valid the distance is FAR and the gradient 0."""
    B, Q, P = points.shape
    valid = params["valid"]
    K = valid.shape[1]
    if K == 0 or Q == 0:
        return points.new_full((B, Q), FAR), torch.zeros_like(points)
    step = max(1, CHUNK_ELEMENTS // max(4 * B * K, 1))  # all_dist holds a few (B, q, K, P) tensors
    ks = []
    for i in range(0, Q, step):
        dk = all_dist(points[:, i : i + step], params)  # (B, q, K)
        dk = torch.where(valid[:, None, :], dk, torch.full_like(dk, FAR))
        ks.append(dk.argmin(-1))
    k = torch.cat(ks, 1)  # (B, Q)
    near = _gather(params, k)
    d, grad = one(points, near)
    has = near["valid"]
    d = torch.where(has, d, torch.full_like(d, FAR))
    grad = torch.where(has[..., None], grad, torch.zeros_like(grad))
    return d, grad


def _sphere_sdf_large(points: Tensor, params: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """Sphere sets with many members (point clouds). The nearest sphere is searched with
    ``torch.cdist`` in float32 (in chunks of the points, no (B, Q, K, P) tensor), then its distance
    and gradient are evaluated exactly in the points' dtype. Where two spheres are within float32
    round-off (~1e-6 m) of each other either may be picked, which changes d by at most that.
    A scene made by :meth:`Scene.broad_phase` searches only the grid cells within its reach
    (:mod:`tgo.broadphase`)."""
    centers, radii, valid = params["centers"], params["radii"], params["valid"]
    B, Q, P = points.shape
    K = valid.shape[1]
    if K == 0 or Q == 0:
        return points.new_full((B, Q), FAR), torch.zeros_like(points)
    if "cell_slots" in params:  # hashed for a reach (Scene.broad_phase): the cells around each point
        k = nearest_candidates(points, centers, radii, params)
    else:
        low = torch.float32 if points.dtype == torch.float64 else points.dtype
        c32, r32 = centers.to(low), radii.to(low)[:, :, None]
        # padding spheres (invalid) are pushed out of the search by +inf; no host-side test of
        # whether there are any, so the search has the same operations for every batch
        r32 = torch.where(valid[:, :, None], r32, torch.full_like(r32, -float("inf")))
        step = max(1, SEARCH_ELEMENTS // max(B * K, 1))
        p32 = points.to(low)
        ks = []
        for i in range(0, Q, step):
            dk = torch.cdist(c32, p32[:, i : i + step]).sub_(r32)  # (B, K, q): reducing over dim 1 is ~2x faster on CPU
            ks.append(dk.min(1).indices)
        k = ks[0] if len(ks) == 1 else torch.cat(ks, 1)
    near = _gather({n: params[n] for n in ("centers", "radii", "valid")}, k)
    diff = points - near["centers"]
    norm = torch.linalg.vector_norm(diff, dim=-1)
    d, grad = norm - near["radii"], diff / norm.clamp_min(1e-12)[..., None]
    has = near["valid"]
    d = torch.where(has, d, torch.full_like(d, FAR))
    grad = torch.where(has[..., None], grad, torch.zeros_like(grad))
    return d, grad


def _box_sdf(points: Tensor, params: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """Signed distance to the nearest of K oriented boxes (rectangles in 2-D).

    points (B, Q, P); params: ``centers`` (B, K, P), ``half_sizes`` (B, K, P) > 0, ``rotations``
    (B, K, P, P) whose columns are the box axes in the world frame, ``valid`` (B, K).
    With local coordinates p = Rᵀ(x − c) and q = |p| − h: d = ‖max(q, 0)‖ + min(maxᵢ qᵢ, 0);
    the gradient is R·(sign(p)·max(q, 0))/‖max(q, 0)‖ outside and R·sign(pᵢ)eᵢ (i = argmax q)
    inside."""

    def all_dist(x, p):
        R = p["rotations"]  # (B, K, P, P)
        B, K, P = R.shape[:3]
        # local coordinates of every point in every box with one batched matmul (no (B, q, K, P) diff)
        local = (x @ R.permute(0, 2, 1, 3).reshape(B, P, K * P)).reshape(*x.shape[:2], K, P)
        local = local - torch.einsum("bkp,bkpr->bkr", p["centers"], R)[:, None]
        q = local.abs() - p["half_sizes"][:, None]
        return torch.linalg.vector_norm(q.clamp_min(0), dim=-1) + q.amax(-1).clamp_max(0)

    def one(x, p):
        R = p["rotations"]  # (B, Q, P, P)
        local = torch.einsum("bqp,bqpr->bqr", x - p["centers"], R)
        sign = torch.where(local < 0, -torch.ones_like(local), torch.ones_like(local))
        q = local.abs() - p["half_sizes"]
        qpos = q.clamp_min(0)
        out = torch.linalg.vector_norm(qpos, dim=-1)
        qmax, imax = q.max(-1)
        d = out + qmax.clamp_max(0)
        g_out = sign * qpos / out.clamp_min(1e-300)[..., None]
        g_in = sign * torch.nn.functional.one_hot(imax, q.shape[-1]).to(q)
        g_local = torch.where((out > 0)[..., None], g_out, g_in)
        return d, torch.einsum("bqpr,bqr->bqp", R, g_local)

    return _nearest(points, params, all_dist, one)


def _cylinder_sdf(points: Tensor, params: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """Signed distance to the nearest of K solid cylinders (3-D).

    params: ``centers`` (B, K, 3) (midpoint of the axis), ``axes`` (B, K, 3) unit axis
    directions, ``radii`` (B, K), ``half_lengths`` (B, K), ``valid`` (B, K). With a = (x − c)·u,
    ρ = ‖(x − c) − a·u‖ and q = (ρ − r, |a| − h): d = ‖max(q, 0)‖ + min(max(q), 0); the gradient
    combines the radial direction ρ̂ and sign(a)·u the same way as for a box."""

    def split(x, c, u):
        v = x - c
        a = (v * u).sum(-1)
        radial = v - a[..., None] * u
        return a, radial, torch.linalg.vector_norm(radial, dim=-1)

    def all_dist(x, p):
        c, u = p["centers"], p["axes"]  # (B, K, 3)
        # a = (x − c)·u and ρ² = ‖x − c‖² − a² from batched matmuls (selection only; the nearest
        # cylinder's distance is then evaluated exactly by one())
        a = x @ u.transpose(1, 2) - (c * u).sum(-1)[:, None]  # (B, q, K)
        d2 = (x * x).sum(-1, keepdim=True) - 2 * x @ c.transpose(1, 2) + (c * c).sum(-1)[:, None]
        rho = (d2 - a * a).clamp_min(0).sqrt()
        q1, q2 = rho - p["radii"][:, None], a.abs() - p["half_lengths"][:, None]
        return torch.sqrt(q1.clamp_min(0).pow(2) + q2.clamp_min(0).pow(2)) + torch.maximum(q1, q2).clamp_max(0)

    def one(x, p):
        u = p["axes"]
        a, radial, rho = split(x, p["centers"], u)
        q1, q2 = rho - p["radii"], a.abs() - p["half_lengths"]
        # radial unit vector; on the axis any direction perpendicular to u will do
        helper = torch.where((u[..., :1].abs() < 0.9), torch.tensor([1.0, 0.0, 0.0], dtype=u.dtype, device=u.device).expand_as(u),
                             torch.tensor([0.0, 1.0, 0.0], dtype=u.dtype, device=u.device).expand_as(u))
        perp = torch.linalg.cross(u, helper, dim=-1)
        perp = perp / torch.linalg.vector_norm(perp, dim=-1, keepdim=True)
        rhat = torch.where((rho > 1e-12)[..., None], radial / rho.clamp_min(1e-12)[..., None], perp)
        sa = torch.where(a < 0, -torch.ones_like(a), torch.ones_like(a))[..., None] * u
        p1, p2 = q1.clamp_min(0), q2.clamp_min(0)
        out = torch.sqrt(p1.pow(2) + p2.pow(2))
        d = out + torch.maximum(q1, q2).clamp_max(0)
        g_out = (p1[..., None] * rhat + p2[..., None] * sa) / out.clamp_min(1e-300)[..., None]
        g_in = torch.where((q1 >= q2)[..., None], rhat, sa)
        return d, torch.where((out > 0)[..., None], g_out, g_in)

    if points.shape[-1] != 3:
        raise ValueError(f"scene: cylinders need 3-D points, got {points.shape[-1]}-D")
    return _nearest(points, params, all_dist, one)


def _sphere_dispatch(points: Tensor, params: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    if params["valid"].shape[1] > EXACT_SPHERES or "cell_slots" in params:
        return _sphere_sdf_large(points, params)
    return _sphere_sdf(points, params)


# Dispatch table: primitive type -> signed-distance function(points, params) -> (d, grad).
SDF_FUNCTIONS: dict[str, Callable[[Tensor, dict[str, Tensor]], tuple[Tensor, Tensor]]] = {
    "sphere": _sphere_dispatch,
    "box": _box_sdf,
    "cylinder": _cylinder_sdf,
}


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
        :func:`tgo.pointcloud.voxel_spheres` (``resolution`` = voxel side, m)."""
        from .pointcloud import voxel_spheres

        pts = points.detach().cpu().numpy() if isinstance(points, Tensor) else points
        centers, radii = voxel_spheres(pts, resolution, radius=radius, padding=padding)
        dtype = points.dtype if isinstance(points, Tensor) and points.is_floating_point() else torch.float64
        return cls.spheres(torch.as_tensor(centers, dtype=dtype), torch.as_tensor(radii, dtype=dtype))

    def broad_phase(self, reach: float) -> "Scene":
        """This scene for queries that need distances exact only within ``reach`` (m), such as an
        obstacle cost that vanishes beyond its margin: large sphere sets (point clouds) are
        hashed into a grid once (:func:`tgo.broadphase.build_grid`), so that a sphere farther than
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
    def merge(scenes: Sequence["Scene"]) -> "Scene":
        """One scene holding the obstacles of all ``scenes`` (same problems: batch B or 1 each);
        primitives of one type are concatenated."""
        if not scenes:
            raise ValueError("scene: expected at least one scene to merge")
        for s in scenes:
            s._check_plain("merge")
        dims = {s.dim for s in scenes}
        if len(dims) != 1:
            raise ValueError(f"scene: expected scenes of one dimension, got {sorted(dims)}")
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
        return Scene(out, dims.pop())

    @staticmethod
    def stack(scenes: Sequence["Scene"]) -> "Scene":
        """One batched scene from single-problem scenes, padding each type to the largest count."""
        if not scenes:
            raise ValueError("scene: expected at least one scene to stack")
        for s in scenes:
            s._check_plain("stack")
        dims = {s.dim for s in scenes}
        if len(dims) != 1:
            raise ValueError(f"scene: expected scenes of one dimension, got {sorted(dims)}")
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
        return Scene(out, dims.pop())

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
        """The scenes of problems ``idx`` (a long tensor); a broadcast (B = 1) scene stays as is."""
        prims = {}
        for kind, p in self.primitives.items():
            prims[kind] = {n: (t[idx] if p["valid"].shape[0] > 1 else t) for n, t in p.items()}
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
