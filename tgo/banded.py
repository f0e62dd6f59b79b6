"""Batched banded Cholesky for symmetric positive-definite banded matrices.

A symmetric matrix ``A`` (..., n, n) of bandwidth ``p`` (``A[i, j] = 0`` for
``|i - j| > p``) is stored in *lower band form* ``band`` (..., p+1, n) with
``band[..., k, i] = A[..., i, i-k]`` (zero where ``i - k < 0``).

``BandedCholesky`` factors ``A = L Lᵀ`` once (a Python loop over the rows) and
then solves ``A x = b`` without any Python loop over ``n``: forward and back
substitution are each a Hillis–Steele parallel prefix scan over affine maps on
a p-dimensional state (``ceil(log2 n)`` vectorized steps).  Everything is pure
torch and follows the device / dtype of the inputs (runs on CUDA unchanged).  The
routines update tensors in place and are not meant to be differentiated through.

Example::

    import torch
    from tgo.banded import banded_from_dense, BandedCholesky, banded_matvec

    A = torch.diag_embed(torch.full((4, 10), 4.0))          # (B, n, n)
    A += torch.diag_embed(torch.full((4, 9), -1.0), -1)
    A += torch.diag_embed(torch.full((4, 9), -1.0), 1)
    band = banded_from_dense(A, p=1)                          # (B, 2, n)
    chol = BandedCholesky(band)                               # factor once
    b = torch.randn(4, 10, 3)                                 # (B, n, R)
    x = chol.solve(b)                                         # (B, n, R)
    assert torch.allclose(banded_matvec(band, x), b, atol=1e-5)
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "banded_from_dense",
    "banded_to_dense",
    "banded_matvec",
    "BandedCholesky",
    "banded_cholesky",
    "solve_banded_spd",
]


def _check_band(band: Tensor) -> tuple[int, int]:
    """Validate a band tensor (..., p+1, n); return (p, n)."""
    if not isinstance(band, Tensor) or band.dim() < 2:
        raise ValueError(f"band must be a tensor of shape (..., p+1, n), got {getattr(band, 'shape', type(band))}")
    if not band.is_floating_point():
        raise ValueError(f"band must be floating point, got {band.dtype}")
    if band.shape[-2] < 1 or band.shape[-1] < 1:
        raise ValueError(f"band must have p+1 >= 1 rows and n >= 1 columns, got shape {tuple(band.shape)}")
    return band.shape[-2] - 1, band.shape[-1]


def _band_mask(band: Tensor) -> Tensor:
    """Zero the unused entries band[..., k, i] with i < k."""
    p1, n = band.shape[-2:]
    k = torch.arange(p1, device=band.device)[:, None]
    i = torch.arange(n, device=band.device)[None, :]
    return band * (i >= k)


def _as_matrix(b: Tensor, band: Tensor, n: int) -> tuple[Tensor, bool]:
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
    p, n = _check_band(band)
    A = torch.diag_embed(band[..., 0, :])  # (..., n, n)
    for k in range(1, min(p, n - 1) + 1):
        off = torch.diag_embed(band[..., k, k:], offset=-k)  # (..., n, n), strictly lower
        A = A + off + off.transpose(-1, -2)
    return A


def banded_matvec(band: Tensor, x: Tensor) -> Tensor:
    """A @ x from band form: band (..., p+1, n), x (..., n, R) or (..., n) -> same shape as x."""
    p, n = _check_band(band)
    x, vector = _as_matrix(x, band, n)
    y = band[..., 0, :, None] * x  # (..., n, R)
    for k in range(1, min(p, n - 1) + 1):
        a = band[..., k, k:, None]  # (..., n-k, 1): A[i, i-k] for i >= k
        y[..., k:, :] += a * x[..., :-k, :]
        y[..., :-k, :] += a * x[..., k:, :]
    return y.squeeze(-1) if vector else y


def _scan_operators(d: Tensor, a: Tensor) -> list[tuple[int, Tensor]]:
    """The system d_i z_i + sum_{k=1..p} a[k-1, i] z_{i-k} = b_i (z_{<0} = 0), d (..., n),
    a (..., p, n), is the affine recurrence s_i = M_i s_{i-1} + b_i / d_i on the state
    s_i = [z_i, ..., z_{i-p+1}], with M_i the companion matrix of -a[:, i] / d_i. Its doubling
    (Hillis–Steele) prefix scan needs products of the M_i that depend on the matrix only:
    [(k, Mt_k)] for the shifts k = 1, 2, 4, ... < n, Mt_k (n-k, ..., p, p) (the sequence dim
    leads). Computed once per factor, reused by every solve (:func:`_scan`)."""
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


def _scan(Q: Tensor, ops: list[tuple[int, Tensor]], lead: tuple, reverse: bool = False) -> Tensor:
    """The doubling scan in place on Q (n, ..., p, R) (initially the affine maps' constants):
    prefix sums Q[k:] += Mt_k Q[:-k], or suffix sums Q[:-k] += Mt_k Q[k:] for ``reverse``
    (operators from :func:`_reverse_operators`). ``lead`` aligns the operators' batch dims."""
    mm = torch.mul if Q.shape[-2] == 1 else torch.matmul  # 1x1 matrices: plain (broadcast) product is faster
    for k, Mt in ops:
        Mt = Mt.reshape(Mt.shape[0], *lead, *Mt.shape[1:])
        if reverse:
            Q[:-k] += mm(Mt, Q[k:])
        else:
            Q[k:] += mm(Mt, Q[:-k])  # (n-k, ..., p, R)
    return Q


def _reverse_operators(ops: list[tuple[int, Tensor]]) -> list[tuple[int, Tensor]]:
    """Operators of a scan built on a reversed sequence, for the suffix scan on the sequence in
    its own order: index i of the suffix step with shift k is index n-k-1-i of the prefix one."""
    return [(k, M.flip(0)) for k, M in ops]


def _seq_solve(d: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """The system of :func:`_scan_operators`, by plain substitution (Python loop over n)."""
    p, n = a.shape[-2:]
    z: list[Tensor] = []
    for i in range(n):
        r = b[..., i, :]  # (..., R)
        for k in range(1, min(p, i) + 1):
            r = r - a[..., k - 1, i, None] * z[i - k]
        z.append(r / d[..., i, None])
    return torch.stack(z, dim=-2)  # (..., n, R)


class BandedCholesky:
    """A = L Lᵀ for SPD banded A in band form (..., p+1, n); L is stored in band form `self.L`.

    `L[..., 0, i] = L_ii` and `L[..., k, i] = L_{i, i-k}`.  Raises ValueError for bad shapes
    or a non-positive pivot (A not SPD).
    """

    def __init__(self, band: Tensor):
        p, n = _check_band(band)
        A = _band_mask(band)  # ignore the unused corner entries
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
        return _scan_operators(*fwd), _reverse_operators(_scan_operators(*bwd))

    def _rhs(self, b: Tensor) -> tuple[Tensor, bool]:
        """b as (..., n, R) in the promoted dtype of L and b, and whether it was a vector."""
        b, vector = _as_matrix(b, self.L, self.n)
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
        y = _scan(Q, ops_f, lead)[..., 0, :]  # (n, ..., R)
        Q = b.new_zeros(n, *batch, p, R)
        Q[..., 0, :] = y / diag
        x = _scan(Q, ops_b, lead, reverse=True)[..., 0, :].movedim(0, -2).contiguous()
        return x.squeeze(-1) if vector else x

    def solve_sequential(self, b: Tensor) -> Tensor:
        """Reference / fallback: same as solve() by plain substitution (Python loop over n)."""
        b, vector = self._rhs(b)
        fwd = tuple(t.to(b.dtype) for t in self._fwd)
        bwd = tuple(t.to(b.dtype) for t in self._bwd)
        y = _seq_solve(*fwd, b)  # L y = b
        x = _seq_solve(*bwd, y.flip(-2)).flip(-2)  # Lᵀ x = y, on the reversed sequence
        return x.squeeze(-1) if vector else x


def banded_cholesky(band: Tensor) -> BandedCholesky:
    """Factor SPD band form (..., p+1, n) as A = L Lᵀ."""
    return BandedCholesky(band)


def solve_banded_spd(band: Tensor, b: Tensor) -> Tensor:
    """Solve A x = b for SPD A in band form (..., p+1, n); b (..., n, R) or (..., n)."""
    return BandedCholesky(band).solve(b)
