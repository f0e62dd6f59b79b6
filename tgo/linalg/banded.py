"""Batched Cholesky factorizations of symmetric positive-definite banded matrices.

Both are given in the lower band forms of :mod:`tgo.linalg.band_storage` (whose conversions and
products this module exports as well): a banded ``A`` (..., n, n) of bandwidth ``p`` as
``band`` (..., p+1, n) with ``band[..., k, i] = A[..., i, i-k]``.

``BandedCholesky`` factors ``A = L Lᵀ`` once (a Python loop over the rows) and
then solves ``A x = b`` without any Python loop over ``n``: forward and back
substitution are each a Hillis–Steele parallel prefix scan over affine maps on
a p-dimensional state (``ceil(log2 n)`` vectorized steps, :mod:`tgo.linalg.prefix_scan`).
Everything is pure torch and follows the device / dtype of the inputs (runs on CUDA
unchanged). The routines update tensors in place and are not meant to be differentiated
through.

Example::

    import torch
    from tgo.linalg.banded import banded_from_dense, BandedCholesky, banded_matvec

    A = torch.diag_embed(torch.full((4, 10), 4.0))          # (B, n, n)
    A += torch.diag_embed(torch.full((4, 9), -1.0), -1)
    A += torch.diag_embed(torch.full((4, 9), -1.0), 1)
    band = banded_from_dense(A, p=1)                          # (B, 2, n)
    chol = BandedCholesky(band)                               # factor once
    b = torch.randn(4, 10, 3)                                 # (B, n, R)
    x = chol.solve(b)                                         # (B, n, R)
    assert torch.allclose(banded_matvec(band, x), b, atol=1e-5)

Block-banded matrices are solved by :class:`tgo.linalg.block_banded.BlockBandedCholesky`.
"""

from __future__ import annotations

import torch
from torch import Tensor

from tgo.linalg.band_storage import as_matrix, band_mask, check_band
from tgo.linalg.band_storage import banded_from_dense, banded_matvec, banded_to_dense
from tgo.linalg.prefix_scan import reverse_operators, scan, scan_operators, sequential_solve

__all__ = [
    "banded_from_dense",
    "banded_to_dense",
    "banded_matvec",
    "BandedCholesky",
    "banded_cholesky",
    "solve_banded_spd",
]


class BandedCholesky:
    """A = L Lᵀ for SPD banded A in band form (..., p+1, n); L is stored in band form `self.L`.

    `L[..., 0, i] = L_ii` and `L[..., k, i] = L_{i, i-k}`.  Raises ValueError for bad shapes
    or a non-positive pivot (A not SPD).
    """

    def __init__(self, band: Tensor):
        p, n = check_band(band)
        A = band_mask(band)  # ignore the unused corner entries
        L = torch.zeros_like(A)  # (..., p+1, n)
        piv = A.new_zeros(*A.shape[:-2], n)  # (..., n): pivot before sqrt
        for i in range(n):
            for k in range(min(p, i), 0, -1):  # j = i - k ascending
                j = i - k
                # sum_{m<j} L[i, m] L[j, m]: offsets i-m in k+1..p and j-m in 1..p-k
                s = A[..., k, i] - (L[..., k + 1 :, i] * L[..., 1 : p + 1 - k, j]).sum(-1)
                L[..., k, i] = s / L[..., 0, j]
            piv[..., i] = A[..., 0, i] - L[..., 1:, i].square().sum(-1)
            L[..., 0, i] = piv[..., i].sqrt()
        bad = ~(piv > 0)  # also catches NaN
        if bool(bad.any()):
            rows = bad.reshape(-1, n)
            flat = int(rows.any(-1).nonzero()[0, 0])
            row = int(rows[flat].nonzero()[0, 0])
            idx = tuple(int(t) for t in torch.unravel_index(torch.tensor(flat), A.shape[:-2])) if A.dim() > 2 else ()
            raise ValueError(
                f"matrix is not symmetric positive definite: pivot {float(piv.reshape(-1, n)[flat, row]):.3e} "
                f"<= 0 (or NaN) at batch index {idx}, row {row}"
            )
        self.L, self.p, self.n = L, p, n
        # forward: L_ii y_i + sum_k L[i, i-k] y_{i-k} = b_i
        self._fwd = (L[..., 0, :], L[..., 1:, :])  # (..., n), (..., p, n)
        # backward on the reversed sequence: L_ii x_i + sum_k L[i+k, i] x_{i+k} = y_i
        U = torch.zeros_like(L[..., 1:, :])  # (..., p, n): U[k-1, i] = L[i+k, i]
        for k in range(1, min(p, n - 1) + 1):
            U[..., k - 1, : n - k] = L[..., k, k:]
        self._bwd = (L[..., 0, :].flip(-1), U.flip(-1))
        # dtype -> scan operators of the forward (prefix) and backward (suffix) solves, built
        # here for L's dtype
        self._ops: dict = {L.dtype: self._operators(L.dtype)} if p > 0 else {}

    @classmethod
    def factor(cls, band: Tensor) -> "BandedCholesky":
        return cls(band)

    def take(self, idx: Tensor) -> "BandedCholesky":
        """The factors of the batch elements ``idx`` (first batch dim), without refactoring."""
        out = object.__new__(BandedCholesky)
        out.L, out.p, out.n = self.L[idx], self.p, self.n
        out._fwd = tuple(t[idx] for t in self._fwd)
        out._bwd = tuple(t[idx] for t in self._bwd)
        # the scan products of the chosen elements: their first batch dim follows the sequence dim
        out._ops = {dt: tuple([(k, M[:, idx]) for k, M in ops] for ops in pair) for dt, pair in self._ops.items()}
        return out

    def _operators(self, dtype) -> tuple[list, list]:
        fwd = tuple(t.to(dtype) for t in self._fwd)
        bwd = tuple(t.to(dtype) for t in self._bwd)
        return scan_operators(*fwd), reverse_operators(scan_operators(*bwd))

    def _rhs(self, b: Tensor) -> tuple[Tensor, bool]:
        """b as (..., n, R) in the promoted dtype of L and b, and whether it was a vector."""
        b, vector = as_matrix(b, self.L, self.n)
        return b.to(torch.promote_types(self.L.dtype, b.dtype)), vector

    def solve(self, b: Tensor) -> Tensor:
        """Solve A x = b, b (..., n, R) or (..., n), without any Python loop over n: L y = b by a
        prefix scan, then Lᵀ x = y by a suffix scan, both in the sequence-major layout
        (n, ..., p, R) (one layout change in and one out, no flips). The scans' matrix products
        come from the factorization (or the first solve in another dtype) and are reused."""
        b, vector = self._rhs(b)
        dtype = b.dtype
        diag = self.L[..., 0, :].to(dtype)  # (..., n)
        if self.p == 0:  # diagonal: A = L²
            x = b / diag[..., None].square()
            return x.squeeze(-1) if vector else x
        if dtype not in self._ops:
            self._ops[dtype] = self._operators(dtype)
        ops_f, ops_b = self._ops[dtype]
        p, n, R = self.p, self.n, b.shape[-1]
        batch = torch.broadcast_shapes(diag.shape[:-1], b.shape[:-2])
        lead = (1,) * (len(batch) - diag.dim() + 1)
        diag = diag.reshape(*lead, *diag.shape).movedim(-1, 0)[..., None]  # (n, ..., 1)
        Q = b.new_zeros(n, *batch, p, R)
        Q[..., 0, :] = b.movedim(-2, 0) / diag
        y = scan(Q, ops_f, lead)[..., 0, :]  # (n, ..., R)
        Q = b.new_zeros(n, *batch, p, R)
        Q[..., 0, :] = y / diag
        x = scan(Q, ops_b, lead, reverse=True)[..., 0, :].movedim(0, -2).contiguous()
        return x.squeeze(-1) if vector else x

    def solve_sequential(self, b: Tensor) -> Tensor:
        """Reference / fallback: same as solve() by plain substitution (Python loop over n)."""
        b, vector = self._rhs(b)
        fwd = tuple(t.to(b.dtype) for t in self._fwd)
        bwd = tuple(t.to(b.dtype) for t in self._bwd)
        y = sequential_solve(*fwd, b)  # L y = b
        x = sequential_solve(*bwd, y.flip(-2)).flip(-2)  # Lᵀ x = y, on the reversed sequence
        return x.squeeze(-1) if vector else x


def banded_cholesky(band: Tensor) -> BandedCholesky:
    """Factor SPD band form (..., p+1, n) as A = L Lᵀ."""
    return BandedCholesky(band)


def solve_banded_spd(band: Tensor, b: Tensor) -> Tensor:
    """Solve A x = b for SPD A in band form (..., p+1, n); b (..., n, R) or (..., n)."""
    return BandedCholesky(band).solve(b)
