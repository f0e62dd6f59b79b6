"""Helpers for batched waypoint trajectories ``(B, N, D)`` on t in [0, 1].

Example::

    import torch
    from tgo.core.trajectory import straight_line, upsample
    traj = straight_line(torch.zeros(2, 3), torch.ones(2, 3), 50)     # (2, 50, 3)
    one = straight_line(torch.zeros(3), torch.ones(3), 50)            # (1, 50, 3)
    fine = upsample(traj, 4)                                           # (2, 197, 3)
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["straight_line", "upsample", "upsample_transpose", "time_step"]


def time_step(num_waypoints: int) -> float:
    """dt between waypoints of a trajectory on t in [0, 1]."""
    return 1.0 / (num_waypoints - 1)


def straight_line(start: Tensor, goal: Tensor, num_waypoints: int) -> Tensor:
    """Joint-space straight lines (B, N, D) from ``start`` to ``goal`` (both (B, D), or (D,) for
    one line, (1, N, D)), endpoints included."""
    start = torch.as_tensor(start)
    goal = torch.as_tensor(goal).to(start)
    start, goal = (x[None] if x.ndim == 1 else x for x in (start, goal))
    if start.ndim != 2 or start.shape != goal.shape:
        raise ValueError(f"straight_line: expected start and goal of one shape (D,) or (B, D), got "
                         f"{tuple(start.shape)}, {tuple(goal.shape)}")
    if int(num_waypoints) < 2:
        raise ValueError(f"straight_line: expected num_waypoints >= 2, got {num_waypoints}")
    s = torch.linspace(0.0, 1.0, int(num_waypoints), dtype=start.dtype, device=start.device)
    return start[:, None, :] + s[None, :, None] * (goal - start)[:, None, :]


def _alphas(factor: int, like: Tensor) -> Tensor:
    return torch.arange(factor, dtype=like.dtype, device=like.device) / factor  # (S,)


def upsample(x: Tensor, factor: int) -> Tensor:
    """Piecewise-linear upsampling along dim 1: (B, N, ...) -> (B, (N-1)·S + 1, ...).

    Sample i·S of the result is waypoint i; the S-1 samples after it lie on the segment to i+1."""
    if factor == 1:
        return x
    a = _alphas(factor, x).reshape(1, 1, factor, *([1] * (x.ndim - 2)))
    seg = x[:, :-1, None] * (1 - a) + x[:, 1:, None] * a  # (B, N-1, S, ...)
    seg = seg.reshape(x.shape[0], -1, *x.shape[2:])
    return torch.cat([seg, x[:, -1:]], 1)


def upsample_transpose(g: Tensor, factor: int) -> Tensor:
    """Adjoint of :func:`upsample`: maps gradients on the fine samples back to the waypoints."""
    if factor == 1:
        return g
    B, Nf = g.shape[:2]
    N = (Nf - 1) // factor + 1
    a = _alphas(factor, g).reshape(1, 1, factor, *([1] * (g.ndim - 2)))
    seg = g[:, :-1].reshape(B, N - 1, factor, *g.shape[2:])
    out = torch.zeros(B, N, *g.shape[2:], dtype=g.dtype, device=g.device)
    out[:, :-1] += (seg * (1 - a)).sum(2)
    out[:, 1:] += (seg * a).sum(2)
    out[:, -1] += g[:, -1]
    return out
