"""Obstacle scenes with analytic signed distances, batched over problems.

A :class:`Scene` holds primitive obstacles grouped by type. Every type has a signed-distance
function in :data:`SDF_FUNCTIONS` (the dispatch table): new shapes (boxes, cylinders,
point-cloud sphere sets) are added there without touching the planner.

Example::

    import torch, tgo
    scene = tgo.Scene.spheres(torch.tensor([[0.6, 0.4]]), torch.tensor([0.1]))   # 2-D
    d, grad = scene.signed_distance(torch.zeros(1, 5, 2))                        # (1, 5), (1, 5, 2)
    batch = tgo.Scene.stack([scene, tgo.Scene.spheres(torch.tensor([[0., 1.]]), torch.tensor([0.2]))])
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import torch
from torch import Tensor

__all__ = ["Scene", "SDF_FUNCTIONS", "FAR"]

FAR = 1.0e6  # distance reported where a scene has no obstacle (m); finite so costs never see inf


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


# Dispatch table: primitive type -> signed-distance function(points, params) -> (d, grad).
SDF_FUNCTIONS: dict[str, Callable[[Tensor, dict[str, Tensor]], tuple[Tensor, Tensor]]] = {
    "sphere": _sphere_sdf,
}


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

    @staticmethod
    def stack(scenes: Sequence["Scene"]) -> "Scene":
        """One batched scene from single-problem scenes, padding each type to the largest count."""
        if not scenes:
            raise ValueError("scene: expected at least one scene to stack")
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
        d = flat.new_full(flat.shape[:2], FAR)
        grad = torch.zeros_like(flat)
        for kind, params in self.primitives.items():
            params = {n: t.to(device=flat.device, dtype=flat.dtype if t.is_floating_point() else t.dtype) for n, t in params.items()}
            params = {n: t.expand(B, *t.shape[1:]) for n, t in params.items()}
            dk, gk = SDF_FUNCTIONS[kind](flat, params)
            closer = dk < d
            d = torch.where(closer, dk, d)
            grad = torch.where(closer[..., None], gk, grad)
        return d.reshape(B, *lead), grad.reshape(B, *lead, self.dim)
