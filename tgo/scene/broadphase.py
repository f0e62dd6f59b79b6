"""Broad phase for large sphere sets (point clouds): a uniform grid with a bounded search.

The obstacle cost needs a body sphere's distance only where it is within the margin, so the
planner asks the scene for distances that are exact within a *reach* R (the largest margin plus
the largest body-sphere radius). :func:`build_grid` hashes the obstacle spheres' centres into
cells of side s = R + r_max (r_max: the largest obstacle radius), once per plan. A sphere j within
reach of a point x has ‖x − c_j‖ < R + r_j ≤ s, so its cell is one of the 3^P cells around the
cell of x (fewer where the grid is one or two cells thick, as for a floor or a table top).
:func:`nearest_candidates` searches only those: (B, Q, W·S) sphere distances, W the cells searched
and S the largest count in a cell, instead of (B, Q, K), with shapes fixed for the whole plan and no host
synchronization, so the search is part of the evaluation's one graph.

The nearest sphere found is the true nearest wherever the true distance is below R (up to float32
round-off in the choice between two spheres within ~1e-6 m of each other, as in the scene's plain
search). Beyond R it is some sphere at least R away, or none.

The grid pays where the cloud is large against the reach (a room, a table top). For a compact
cloud a few cells hold everything, 3^P·S approaches K, and :func:`build_grid` returns None so
that the scene keeps the plain search.
"""

from __future__ import annotations

import contextlib
import itertools
import math

import torch
from torch import Tensor

__all__ = ["build_grid", "nearest_candidates", "plain_search", "GRID_KEYS", "MIN_SPHERES", "GATHER_COST", "MAX_CELLS"]

GRID_KEYS = ("grid_origin", "grid_cell", "grid_dims", "cell_start", "cell_count", "cell_order", "cell_slots", "cell_window")
MIN_SPHERES = 256  # below this many spheres the plain search is always used
GATHER_COST = 3.0  # cost of one grid candidate against one sphere of the plain search (gather + distance), on CPU
MAX_CELLS = 1 << 22  # cells per problem; a sparser grid (a huge, scattered cloud) keeps the plain search


@contextlib.contextmanager
def plain_search():
    """Within this block :func:`build_grid` declines every scene, so obstacle costs built in it
    search every sphere (for comparisons and benchmarks)."""
    global MIN_SPHERES
    saved, MIN_SPHERES = MIN_SPHERES, math.inf
    try:
        yield
    finally:
        MIN_SPHERES = saved


def _strides(dims: Tensor) -> Tensor:
    return torch.cumprod(torch.cat([torch.ones_like(dims[..., :1]), dims[..., :-1]], -1), -1)


def _windows(dims: Tensor) -> list[int]:
    """Cells searched along each axis: 3 (a point's cell and its two neighbours), fewer where
    the grid has fewer cells along that axis (a flat cloud: a floor, a wall, a table top)."""
    return [min(3, int(n)) for n in dims.amax(0)]


def build_grid(centers: Tensor, radii: Tensor, valid: Tensor, reach: float) -> dict[str, Tensor] | None:
    """Hash the spheres ``centers`` (B, K, P), ``radii`` (B, K), ``valid`` (B, K) into a grid for
    queries exact within ``reach`` (m). Runs once per plan, on the host.

    Returns the tensors that :func:`nearest_candidates` reads — ``grid_origin`` (B, P),
    ``grid_cell`` (B,) the side s, ``grid_dims`` (B, P) cells per axis, ``cell_start`` and
    ``cell_count`` (B, C) into ``cell_order`` (B, K) (the sphere indices sorted by cell, padding
    spheres last), ``cell_slots`` (B, S), whose width S is the largest count in a cell, and
    ``cell_window`` (B, w_1, …, w_P), whose sizes are the cells searched per axis — or None where the grid
    would not save work over the plain search (every point against all K spheres)."""
    B, K, P = centers.shape
    if K < MIN_SPHERES or not math.isfinite(reach) or reach < 0:
        return None
    c, r, v = centers.detach().double().cpu(), radii.detach().double().cpu(), valid.cpu()
    r_max = float(r[v].max()) if v.any() else 0.0
    cell = max(reach + r_max, 1e-6) * (1 + 1e-9)
    big = torch.finfo(torch.float64).max
    lo = torch.where(v[..., None], c, torch.full_like(c, big)).amin(1)  # (B, P)
    hi = torch.where(v[..., None], c, torch.full_like(c, -big)).amax(1)
    lo = torch.where(v.any(1, keepdim=True), lo, torch.zeros_like(lo))
    hi = torch.where(v.any(1, keepdim=True), hi, torch.zeros_like(hi))
    dims = torch.floor((hi - lo) / cell).long() + 1
    C = int(dims.prod(-1).max())
    if C > MAX_CELLS:
        return None
    i = torch.minimum(torch.floor((c - lo[:, None]) / cell).long().clamp_min(0), dims[:, None] - 1)
    flat = (i * _strides(dims)[:, None]).sum(-1)  # (B, K)
    flat = torch.where(v, flat, torch.full_like(flat, C))  # padding spheres sort last, in no cell
    order = torch.argsort(flat, dim=1, stable=True)
    counts = torch.zeros(B, C + 1, dtype=torch.long).scatter_add_(1, flat, torch.ones_like(flat))[:, :C]
    S = int(counts.max())
    window = _windows(dims)
    if S == 0 or GATHER_COST * math.prod(window) * S > 0.5 * K:
        return None
    start = torch.cumsum(counts, 1) - counts
    out = {"grid_origin": lo.to(centers.dtype), "grid_cell": torch.full((B,), cell, dtype=centers.dtype),
           "grid_dims": dims, "cell_start": start, "cell_count": counts, "cell_order": order,
           "cell_slots": torch.ones(B, S, dtype=torch.bool), "cell_window": torch.ones(B, *window, dtype=torch.bool)}
    return {n: t.to(centers.device) for n, t in out.items()}


def nearest_candidates(points: Tensor, centers: Tensor, radii: Tensor, grid: dict[str, Tensor]) -> Tensor:
    """Index (B, Q) of the nearest sphere among those in the cells around each point's cell
    (its own and its neighbours, clamped onto the grid; fewer along an axis with fewer cells),
    for points (B, Q, P) and spheres ``centers`` (B, K, P), ``radii`` (B, K). The distances are
    compared in float32 (the caller evaluates the chosen sphere exactly); where a point has no
    sphere around it the index is that of any sphere, which the caller's ``valid`` test or a
    distance beyond the reach covers."""
    B, Q, P = points.shape
    K = centers.shape[1]
    S = grid["cell_slots"].shape[1]
    dims = grid["grid_dims"][:, None, None, :]  # (B, 1, 1, P)
    offsets = torch.tensor(list(itertools.product(*[range(w) for w in grid["cell_window"].shape[1:]])),
                           device=points.device)  # (W, P): the window's cells, W = ∏ w (static: from a shape)
    width = offsets.amax(0) + 1
    i = torch.floor((points - grid["grid_origin"][:, None].to(points)) / grid["grid_cell"][:, None, None].to(points)).long()
    i = torch.minimum(i.clamp_min(0), dims[:, :, 0] - 1)  # (B, Q, P): the point's cell, clamped onto the grid
    base = torch.minimum(i - 1, dims[:, :, 0] - width).clamp_min(0)  # the window covers cells i-1..i+1 on the grid
    i = torch.minimum(base[:, :, None, :] + offsets, dims - 1)  # (B, Q, W, P)
    cell = (i * _strides(dims)).sum(-1).reshape(B, -1)  # (B, Q·W)
    start = torch.gather(grid["cell_start"], 1, cell)
    count = torch.gather(grid["cell_count"], 1, cell)
    slot = torch.arange(S, device=points.device)
    pos = (start[..., None] + slot).clamp_max(K - 1).reshape(B, -1)  # (B, Q·W·S)
    idx = torch.gather(grid["cell_order"], 1, pos)  # sphere indices
    low = torch.float32 if points.dtype == torch.float64 else points.dtype
    c = torch.gather(centers.to(low), 1, idx[..., None].expand(-1, -1, P)).reshape(B, Q, -1, P)
    r = torch.gather(radii.to(low), 1, idx).reshape(B, Q, -1)
    d = torch.linalg.vector_norm(points.to(low)[:, :, None, :] - c, dim=-1) - r  # (B, Q, W·S)
    used = (slot < count[..., None]).reshape(B, Q, -1)
    d = torch.where(used, d, torch.full_like(d, math.inf))
    j = d.argmin(-1, keepdim=True)
    return torch.gather(idx.reshape(B, Q, -1), 2, j).squeeze(2)
