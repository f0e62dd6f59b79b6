"""Banded lower-triangular systems solved by a doubling prefix scan instead of a loop over n.

The system ``d_i z_i + sum_{k=1..p} a[k-1, i] z_{i-k} = b_i`` (a banded lower-triangular solve,
such as either half of a banded Cholesky solve) is an affine recurrence on a p-dimensional state.
:func:`scan_operators` builds the products of its maps that a Hillis–Steele scan needs (once per
matrix), :func:`scan` runs the scan in ``ceil(log2 n)`` vectorized steps, and :func:`sequential_solve`
is the plain substitution they are checked against. :class:`tgo.linalg.banded.BandedCholesky` solves with
them; pure torch, in place, on the inputs' device and dtype.

Example::

    import torch
    from tgo.linalg.prefix_scan import scan, scan_operators, sequential_solve

    n, p = 9, 2
    d = torch.rand(n, dtype=torch.float64) + 1.0                # (n,) diagonal
    a = 0.1 * torch.randn(p, n, dtype=torch.float64)            # (p, n): a[k-1, i] multiplies z_{i-k}
    b = torch.randn(n, 1, dtype=torch.float64)                  # (n, R)
    Q = b.new_zeros(n, p, 1)                                    # (n, p, R), sequence dim first
    Q[:, 0] = b / d[:, None]
    z = scan(Q, scan_operators(d, a), lead=())[:, 0]          # (n, R)
    assert torch.allclose(z, sequential_solve(d, a, b))
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["scan_operators", "scan", "reverse_operators", "sequential_solve"]


def scan_operators(d: Tensor, a: Tensor) -> list[tuple[int, Tensor]]:
    """The system d_i z_i + sum_{k=1..p} a[k-1, i] z_{i-k} = b_i (z_{<0} = 0), d (..., n),
    a (..., p, n), is the affine recurrence s_i = M_i s_{i-1} + b_i / d_i on the state
    s_i = [z_i, ..., z_{i-p+1}], with M_i the companion matrix of -a[:, i] / d_i. Its doubling
    (Hillis–Steele) prefix scan needs products of the M_i that depend on the matrix only:
    [(k, Mt_k)] for the shifts k = 1, 2, 4, ... < n, Mt_k (n-k, ..., p, p) (the sequence dim
    leads). Computed once per factor, reused by every solve (:func:`scan`)."""
    p, n = a.shape[-2:]
    M = d.new_zeros(n, *d.shape[:-1], p, p)  # (n, ..., p, p)
    M[..., 0, :] = -(a / d[..., None, :]).movedim(-1, 0)
    M[..., 1:, :-1] = torch.eye(p - 1, dtype=d.dtype, device=d.device)
    mm = torch.mul if p == 1 else torch.matmul  # 1x1 matrices: plain (broadcast) product is faster
    # Hillis–Steele: after the step with shift k, elements i < 2k are complete, so only the tail
    # M[i >= k] is kept (Mt[j] = M[k + j]) and only Q[i >= k] is updated.
    ops, Mt, k = [], M[1:], 1  # (n-k, ..., p, p)
    while k < n:
        ops.append((k, Mt))
        if 2 * k < n:
            Mt = mm(Mt[k:], Mt[: n - 2 * k])  # (n-2k, ..., p, p): indices >= 2k
        k *= 2
    return ops


def scan(Q: Tensor, ops: list[tuple[int, Tensor]], lead: tuple, reverse: bool = False) -> Tensor:
    """The doubling scan in place on Q (n, ..., p, R) (initially the affine maps' constants):
    prefix sums Q[k:] += Mt_k Q[:-k], or suffix sums Q[:-k] += Mt_k Q[k:] for ``reverse``
    (operators from :func:`reverse_operators`). ``lead`` aligns the operators' batch dims."""
    mm = torch.mul if Q.shape[-2] == 1 else torch.matmul  # 1x1 matrices: plain (broadcast) product is faster
    for k, Mt in ops:
        Mt = Mt.reshape(Mt.shape[0], *lead, *Mt.shape[1:])
        if reverse:
            Q[:-k] += mm(Mt, Q[k:])
        else:
            Q[k:] += mm(Mt, Q[:-k])  # (n-k, ..., p, R)
    return Q


def reverse_operators(ops: list[tuple[int, Tensor]]) -> list[tuple[int, Tensor]]:
    """Operators of a scan built on a reversed sequence, for the suffix scan on the sequence in
    its own order: index i of the suffix step with shift k is index n-k-1-i of the prefix one."""
    return [(k, M.flip(0)) for k, M in ops]


def sequential_solve(d: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """The system of :func:`scan_operators`, by plain substitution (Python loop over n)."""
    p, n = a.shape[-2:]
    z: list[Tensor] = []
    for i in range(n):
        r = b[..., i, :]  # (..., R)
        for k in range(1, min(p, i) + 1):
            r = r - a[..., k - 1, i, None] * z[i - k]
        z.append(r / d[..., i, None])
    return torch.stack(z, dim=-2)  # (..., n, R)
