"""Signed distances to the primitive obstacle types of a :class:`tgo.Scene`, and their dispatch table.

:data:`SDF_FUNCTIONS` maps a primitive type to its signed-distance function
``(points (B, Q, P), params) -> (d (B, Q), grad (B, Q, P))``: ``sphere`` (few spheres compared
exactly, large sets such as point clouds searched for the nearest one first), ``box`` (oriented
boxes, 2-D or 3-D) and ``cylinder`` (3-D, any axis). ``params`` holds the scene's tensors of that
type, (B, K, ...) with a boolean ``valid`` (B, K) for padding. A new shape is one entry here;
:meth:`tgo.Scene.signed_distance` and the planner dispatch through the table.

Example::

    import torch
    from tgo.scene.signed_distance import FAR, SDF_FUNCTIONS

    points = torch.tensor([[[0.0, 0.0], [2.0, 0.0]]], dtype=torch.float64)   # (B, Q, P)
    spheres = {"centers": torch.tensor([[[1.0, 0.0]]], dtype=torch.float64),   # (B, K, P)
               "radii": torch.tensor([[0.5]], dtype=torch.float64),            # (B, K)
               "valid": torch.tensor([[True]])}                                 # (B, K)
    d, grad = SDF_FUNCTIONS["sphere"](points, spheres)                          # (1, 2), (1, 2, 2)
    assert torch.allclose(d, torch.tensor([[0.5, 0.5]], dtype=torch.float64))
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from tgo.scene.broadphase import nearest_candidates

__all__ = ["SDF_FUNCTIONS", "FAR", "EXACT_SPHERES"]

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
    A scene made by :meth:`tgo.Scene.broad_phase` searches only the grid cells within its reach
    (:mod:`tgo.scene.broadphase`)."""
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
