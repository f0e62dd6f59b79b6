"""How tgo stores banded matrices, and the conversions and products on that storage.

A symmetric matrix ``A`` (..., n, n) of bandwidth ``p`` (``A[i, j] = 0`` for ``|i - j| > p``) is
stored in *lower band form* ``band`` (..., p+1, n) with ``band[..., k, i] = A[..., i, i-k]``
(zero where ``i - k < 0``).

A block-banded matrix (n×n blocks of size D×D, zero beyond block bandwidth b, such as the
Gauss–Newton normal equations of a trajectory: one D×D block per pair of waypoints) is stored in
*lower block-band form* ``band`` (..., b+1, n, D, D) with ``band[..., k, i] = A_{i, i-k}`` (the D×D
block at block row i, block column i-k; ignored where ``i - k < 0``).

The factorizations of both live in :mod:`tgo.linalg.banded`, which also exports these functions.

Example::

    import torch
    from tgo.linalg.band_storage import banded_from_dense, banded_matvec, banded_to_dense

    A = 4 * torch.eye(6, dtype=torch.float64) - torch.diag(torch.ones(5, dtype=torch.float64), 1)
    A = A + A.mT - 4 * torch.eye(6, dtype=torch.float64)    # tridiagonal, symmetric
    band = banded_from_dense(A, p=1)                          # (2, 6)
    assert torch.equal(banded_to_dense(band), A)
    x = torch.randn(6, 2, dtype=torch.float64)
    assert torch.allclose(banded_matvec(band, x), A @ x)
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "banded_from_dense",
    "banded_to_dense",
    "banded_matvec",
    "block_banded_from_dense",
    "block_banded_to_dense",
    "block_banded_matvec",
    "add_bands",
]


def check_band(band: Tensor) -> tuple[int, int]:
    """Validate a band tensor (..., p+1, n); return (p, n)."""
    if not isinstance(band, Tensor) or band.dim() < 2:
        raise ValueError(f"band must be a tensor of shape (..., p+1, n), got {getattr(band, 'shape', type(band))}")
    if not band.is_floating_point():
        raise ValueError(f"band must be floating point, got {band.dtype}")
    if band.shape[-2] < 1 or band.shape[-1] < 1:
        raise ValueError(f"band must have p+1 >= 1 rows and n >= 1 columns, got shape {tuple(band.shape)}")
    return band.shape[-2] - 1, band.shape[-1]


def band_mask(band: Tensor) -> Tensor:
    """Zero the unused entries band[..., k, i] with i < k."""
    p1, n = band.shape[-2:]
    k = torch.arange(p1, device=band.device)[:, None]
    i = torch.arange(n, device=band.device)[None, :]
    return band * (i >= k)


def as_matrix(b: Tensor, band: Tensor, n: int) -> tuple[Tensor, bool]:
    """b (..., n) or (..., n, R) -> ((..., n, R), was_vector). Vector iff b.dim() == band.dim() - 1."""
    vector = b.dim() == band.dim() - 1
    if vector:
        b = b.unsqueeze(-1)
    if b.dim() < 2 or b.shape[-2] != n:
        raise ValueError(
            f"right-hand side must have shape (..., n) or (..., n, R) with n={n}, got {tuple(b.shape)} "
            f"(band shape {tuple(band.shape)})"
        )
    return b, vector


def banded_from_dense(A: Tensor, p: int) -> Tensor:
    """Dense symmetric (..., n, n) -> lower band form (..., p+1, n), band[..., k, i] = A[..., i, i-k]."""
    if A.dim() < 2 or A.shape[-1] != A.shape[-2]:
        raise ValueError(f"A must have shape (..., n, n), got {tuple(A.shape)}")
    if p < 0:
        raise ValueError(f"bandwidth p must be >= 0, got {p}")
    n = A.shape[-1]
    band = A.new_zeros(*A.shape[:-2], p + 1, n)  # (..., p+1, n)
    for k in range(min(p, n - 1) + 1):
        band[..., k, k:] = torch.diagonal(A, offset=-k, dim1=-2, dim2=-1)
    return band


def banded_to_dense(band: Tensor) -> Tensor:
    """Lower band form (..., p+1, n) -> dense symmetric (..., n, n)."""
    p, n = check_band(band)
    A = torch.diag_embed(band[..., 0, :])  # (..., n, n)
    for k in range(1, min(p, n - 1) + 1):
        off = torch.diag_embed(band[..., k, k:], offset=-k)  # (..., n, n), strictly lower
        A = A + off + off.transpose(-1, -2)
    return A


def banded_matvec(band: Tensor, x: Tensor) -> Tensor:
    """A @ x from band form: band (..., p+1, n), x (..., n, R) or (..., n) -> same shape as x."""
    p, n = check_band(band)
    x, vector = as_matrix(x, band, n)
    y = band[..., 0, :, None] * x  # (..., n, R)
    for k in range(1, min(p, n - 1) + 1):
        a = band[..., k, k:, None]  # (..., n-k, 1): A[i, i-k] for i >= k
        y[..., k:, :] += a * x[..., :-k, :]
        y[..., :-k, :] += a * x[..., k:, :]
    return y.squeeze(-1) if vector else y


def check_block_band(band: Tensor) -> tuple[int, int, int]:
    """Validate a block band tensor (..., b+1, n, D, D); return (b, n, D)."""
    if not isinstance(band, Tensor) or band.dim() < 4 or band.shape[-1] != band.shape[-2]:
        raise ValueError(
            f"band must be a tensor of shape (..., b+1, n, D, D), got {getattr(band, 'shape', type(band))}"
        )
    if not band.is_floating_point():
        raise ValueError(f"band must be floating point, got {band.dtype}")
    if min(band.shape[-4:]) < 1:
        raise ValueError(f"band must have b+1 >= 1, n >= 1 and D >= 1, got shape {tuple(band.shape)}")
    return band.shape[-4] - 1, band.shape[-3], band.shape[-1]


def as_block_matrix(x: Tensor, n: int, D: int, batch_rank: int) -> tuple[Tensor, bool]:
    """x (..., n, D) or (..., n, D, R) -> ((..., n, D, R), was_vector). Decided by the trailing
    shape; when both readings fit (n == D), x is a vector iff it has ``batch_rank`` batch dims."""
    if not isinstance(x, Tensor):
        raise ValueError(f"right-hand side must be a tensor, got {type(x)}")
    matrix = x.dim() >= 3 and tuple(x.shape[-3:-1]) == (n, D)
    vector = x.dim() >= 2 and tuple(x.shape[-2:]) == (n, D)
    if matrix and vector:
        vector = x.dim() == batch_rank + 2
    elif not (matrix or vector):
        raise ValueError(
            f"right-hand side must have shape (..., n, D) or (..., n, D, R) with n={n}, D={D}, got {tuple(x.shape)}"
        )
    return (x.unsqueeze(-1), True) if vector else (x, False)


def block_banded_from_dense(A: Tensor, D: int, b: int) -> Tensor:
    """Dense symmetric (..., nD, nD) -> lower block-band form (..., b+1, n, D, D) with
    ``band[..., k, i] = A_{i, i-k}`` (the D×D block at block row i, block column i-k)."""
    if D < 1 or b < 0:
        raise ValueError(f"block size D must be >= 1 and block bandwidth b >= 0, got D={D}, b={b}")
    if A.dim() < 2 or A.shape[-1] != A.shape[-2] or A.shape[-1] % D or A.shape[-1] == 0:
        raise ValueError(f"A must have shape (..., nD, nD) with n >= 1 and D={D}, got {tuple(A.shape)}")
    n = A.shape[-1] // D
    blocks = A.reshape(*A.shape[:-2], n, D, n, D)  # blocks[..., i, :, j, :] = A_ij
    band = A.new_zeros(*A.shape[:-2], b + 1, n, D, D)
    for k in range(min(b, n - 1) + 1):
        diag = torch.diagonal(blocks, offset=-k, dim1=-4, dim2=-2)  # (..., D, D, n-k): A_{i, i-k}, i >= k
        band[..., k, k:, :, :] = diag.movedim(-1, -3)
    return band


def block_banded_to_dense(band: Tensor) -> Tensor:
    """Lower block-band form (..., b+1, n, D, D) -> dense symmetric (..., nD, nD)."""
    b, n, D = check_block_band(band)
    blocks = band.new_zeros(*band.shape[:-4], n, D, n, D)  # blocks[..., i, :, j, :] = A_ij
    for k in range(min(b, n - 1) + 1):
        lower = band[..., k, k:, :, :]  # (..., n-k, D, D): A_{i, i-k}
        torch.diagonal(blocks, offset=-k, dim1=-4, dim2=-2).copy_(lower.movedim(-3, -1))
        if k > 0:  # A_{i-k, i} = A_{i, i-k}ᵀ
            torch.diagonal(blocks, offset=k, dim1=-4, dim2=-2).copy_(lower.mT.movedim(-3, -1))
    return blocks.reshape(*band.shape[:-4], n * D, n * D)


def block_banded_matvec(band: Tensor, x: Tensor) -> Tensor:
    """A @ x from lower block-band form: band (..., b+1, n, D, D), x (..., n, D) or
    (..., n, D, R) -> same shape as x (batch dims broadcast)."""
    b, n, D = check_block_band(band)
    x, vector = as_block_matrix(x, n, D, band.dim() - 4)
    y = band[..., 0, :, :, :] @ x  # (..., n, D, R)
    for k in range(1, min(b, n - 1) + 1):
        lower = band[..., k, k:, :, :]  # (..., n-k, D, D): A_{i, i-k}, i >= k
        y[..., k:, :, :] += lower @ x[..., :-k, :, :]
        y[..., :-k, :, :] += lower.mT @ x[..., k:, :, :]
    return y.squeeze(-1) if vector else y


def add_bands(a: Tensor | None, b: Tensor | None) -> Tensor | None:
    """Sum of two lower block bands (…, b+1, N, D, D) of possibly different widths and
    broadcastable batch shapes (None is zero)."""
    if a is None:
        return b
    if b is None:
        return a
    if a.shape[-4] < b.shape[-4]:
        a, b = b, a
    if a.shape[-4] == b.shape[-4]:
        return a + b
    out = a.expand(torch.broadcast_shapes(a.shape[:-4], b.shape[:-4]) + a.shape[-4:]).clone()
    out[..., : b.shape[-4], :, :, :] += b
    return out
