"""The paper's metric M = KᵀWK of the covariant step (eqs. 28 and 29), in band form.

Example::

    import torch
    from tgo.optim.metric import metric_band, metric_weights
    w = metric_weights(torch.rand(1, 40), k_w1=1.0, k_w2=3.0)   # (1, 40): W per waypoint
    band = metric_band(w, 40)                                     # (1, 2, 38): M over the interior
"""

from __future__ import annotations

import torch
from torch import Tensor

from tgo.core.trajectory import time_step

__all__ = ["metric_weights", "metric_band"]


def metric_weights(sigma_ee: Tensor, k_w1: float, k_w2: float, normalize: bool = True, floor: float = 0.01) -> Tensor:
    """Eq. 29, W_tt = k_w1·exp(−k_w2·σ_e^max(t)), per waypoint (B, N), from σ_e^max (B, N).

    With ``normalize`` σ is divided by its maximum over the trajectory, so k_w2 is unit-free
    and W spans [k_w1·e^(−k_w2), k_w1]; W is floored at k_w1·floor either way so the metric
    never turns singular."""
    s = sigma_ee
    if normalize:
        s = s / s.amax(dim=1, keepdim=True).clamp_min(torch.finfo(s.dtype).tiny)
    return (k_w1 * torch.exp(-k_w2 * s)).clamp_min(k_w1 * floor)


def metric_band(w_point: Tensor, num_waypoints: int) -> Tensor:
    """Band storage (B, 2, N-2) of M = KᵀWK/dt over the interior waypoints; the segment
    weights are the means of the per-waypoint W (B, N) at the segment's two ends."""
    dt = time_step(num_waypoints)
    w = 0.5 * (w_point[:, 1:] + w_point[:, :-1])  # (B, N-1) one weight per difference row of K
    band = w.new_zeros(w.shape[0], 2, num_waypoints - 2)
    band[:, 0] = (w[:, :-1] + w[:, 1:]) / dt
    band[:, 1, 1:] = -w[:, 1:-1] / dt
    return band

