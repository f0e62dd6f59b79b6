"""Benchmarks of the planner's linear solves: the banded Cholesky of the metric and the
block-banded Cholesky of second-order normal equations, each against dense solves.

Example::

    import torch
    from tgo.experiments.bench.solvers import bench_banded
    row = bench_banded(n=62, B=4, D=7, repeats=3, dtype=torch.float64, device="cpu")
    row["speedup_solve_vs_linalg_solve"], row["max_rel_diff_vs_linalg_solve"]
"""

from __future__ import annotations

import statistics

import torch

from tgo.linalg.banded import BandedCholesky
from tgo.linalg.block_banded import BlockBandedCholesky
from tgo.linalg.band_storage import banded_to_dense, block_banded_to_dense
from tgo.optim.metric import metric_band
from tgo.experiments.bench.timing import sync, timeit

__all__ = ["bench_banded", "bench_block_banded"]


def bench_banded(n: int, B: int, D: int, repeats: int, dtype, device) -> dict:
    """The planner's metric solve M⁻¹G (M = KᵀWK/dt over n interior waypoints, G with D columns):
    the banded Cholesky (factored once per plan, then one scan solve per iteration) against dense
    ``torch.linalg.solve`` (one matrix at a time: the batched CPU call can hang, pytorch#142815)
    and against a dense batched Cholesky (factor + ``cholesky_solve``)."""
    gen = torch.Generator().manual_seed(0)
    w = (0.01 + torch.rand(B, n + 2, generator=gen, dtype=torch.float64)).to(dtype=dtype, device=device)
    band = metric_band(w, n + 2)  # the planner's own metric (KᵀWK/dt over the n interior waypoints)
    rhs = torch.randn(B, n, D, generator=gen, dtype=torch.float64).to(dtype=dtype, device=device)
    dense_M = banded_to_dense(band)  # (B, n, n)
    out: dict = {}

    def factor():
        out["chol"] = BandedCholesky(band)
        sync(device)

    def solve():
        out["x"] = out["chol"].solve(rhs)
        sync(device)

    def dense_lu():
        out["y"] = torch.stack([torch.linalg.solve(dense_M[b], rhs[b]) for b in range(B)])
        sync(device)

    def dense_chol():
        out["z"] = torch.cholesky_solve(rhs, torch.linalg.cholesky(dense_M))
        sync(device)

    t_factor = statistics.median(timeit(factor, repeats))
    t_solve = statistics.median(timeit(solve, repeats))
    t_lu = statistics.median(timeit(dense_lu, max(1, repeats // 2)))
    t_chol = statistics.median(timeit(dense_chol, repeats))

    def rel(a, b):
        return float(((a - b).norm() / b.norm()).item())

    return {
        "N": n, "B": B, "columns": D,
        "banded_factor_ms": 1e3 * t_factor, "banded_solve_ms": 1e3 * t_solve,
        "dense_linalg_solve_ms": 1e3 * t_lu, "dense_cholesky_ms": 1e3 * t_chol,
        "speedup_solve_vs_linalg_solve": t_lu / t_solve,
        "speedup_factor_and_solve_vs_linalg_solve": t_lu / (t_factor + t_solve),
        "speedup_solve_vs_dense_cholesky": t_chol / t_solve,
        "max_rel_diff_vs_linalg_solve": rel(out["x"], out["y"]),
        "max_rel_diff_vs_dense_cholesky": rel(out["x"], out["z"]),
        "banded_rel_residual": rel(dense_M @ out["x"], rhs),
    }


def bench_block_banded(n: int, D: int, batch_sizes, repeats: int, dtype, device) -> dict:
    """Block-tridiagonal SPD systems shaped like a trajectory optimizer's normal equations (n
    waypoints of D joints: a first-difference stencil ⊗ I/dt plus random PSD terms coupling
    neighbouring waypoints, one right-hand side), solved by the block-banded Cholesky (factor +
    solve, ``check=False``) against a dense ``torch.linalg.cholesky`` + ``torch.cholesky_solve``
    and ``torch.linalg.solve`` (one matrix at a time, pytorch#142815) on the same matrices; per B
    the median times, the speed-ups and the largest relative difference to the dense solves."""
    out: dict = {}
    for B in batch_sizes:
        gen = torch.Generator().manual_seed(B)
        dt = 1.0 / (n + 1)
        eye = torch.eye(D, dtype=torch.float64)
        V = 0.3 * torch.randn(B, n, 2, D, 3, generator=gen, dtype=torch.float64)  # per waypoint pair (i, i-1)
        band = torch.zeros(B, 2, n, D, D, dtype=torch.float64)  # (B, b+1, n, D, D), b = 1
        band[:, 0] = 2 / dt * eye + V[:, :, 0] @ V[:, :, 0].mT
        band[:, 0, :-1] += V[:, 1:, 1] @ V[:, 1:, 1].mT
        band[:, 1, 1:] = -1 / dt * eye + V[:, 1:, 0] @ V[:, 1:, 1].mT
        band = band.to(dtype=dtype, device=device)
        rhs = torch.randn(B, n, D, generator=gen, dtype=torch.float64).to(dtype=dtype, device=device)
        dense = block_banded_to_dense(band)  # (B, nD, nD)
        flat = rhs.reshape(B, n * D, 1)
        res: dict = {}

        def factor():
            res["chol"] = BlockBandedCholesky(band, check=False)
            sync(device)

        def solve():
            res["x"] = res["chol"].solve(rhs)
            sync(device)

        def factor_solve():
            res["x"] = BlockBandedCholesky(band, check=False).solve(rhs)
            sync(device)

        def dense_chol():
            res["z"] = torch.cholesky_solve(flat, torch.linalg.cholesky(dense)).reshape(B, n, D)
            sync(device)

        def dense_lu():
            res["y"] = torch.stack([torch.linalg.solve(dense[b], flat[b]) for b in range(B)]).reshape(B, n, D)
            sync(device)

        t_factor = statistics.median(timeit(factor, repeats))
        t_solve = statistics.median(timeit(solve, repeats))
        t_block = statistics.median(timeit(factor_solve, repeats))
        t_chol = statistics.median(timeit(dense_chol, repeats))
        t_lu = statistics.median(timeit(dense_lu, max(1, repeats // 2)))

        def rel(a, b):  # largest over the batch of ‖a - b‖ / ‖b‖
            return float(((a - b).flatten(1).norm(dim=1) / b.flatten(1).norm(dim=1)).max())

        out[f"B{B}"] = {
            "B": B, "N": n, "dof": D,
            "block_factor_solve_ms": 1e3 * t_block, "block_factor_ms": 1e3 * t_factor, "block_solve_ms": 1e3 * t_solve,
            "dense_cholesky_ms": 1e3 * t_chol, "dense_linalg_solve_ms": 1e3 * t_lu,
            "speedup_vs_dense_cholesky": t_chol / t_block, "speedup_vs_linalg_solve": t_lu / t_block,
            "max_rel_diff_vs_dense_cholesky": rel(res["x"], res["z"]),
            "max_rel_diff_vs_linalg_solve": rel(res["x"], res["y"]),
            "all_spd": bool(res["chol"].ok.all()),
        }
    return out
