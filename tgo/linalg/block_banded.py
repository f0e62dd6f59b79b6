"""Batched Cholesky factorizations of symmetric positive-definite block-banded matrices.

Block-banded matrices (n×n blocks of size D×D, zero beyond block bandwidth b, such as the
Gauss–Newton normal equations of a trajectory) are given in lower block-band form ``band``
(..., b+1, n, D, D) with ``band[..., k, i] = A_{i, i-k}``.
``BlockBandedCholesky`` factors them by block cyclic reduction: a Python loop over at most
``log2 n`` levels of batched small Cholesky factorizations, none over n, and no host
synchronization with ``check=False`` (``ok`` then flags the batch elements that are not SPD).

Example::

    import torch
    from tgo.linalg.block_banded import BlockBandedCholesky
    from tgo.linalg.band_storage import block_banded_matvec

    B, n, D = 4, 50, 7
    J = torch.randn(B, n, D, D, dtype=torch.float64)          # per-waypoint Jacobians
    band = torch.zeros(B, 2, n, D, D, dtype=torch.float64)    # (B, b+1, n, D, D), b = 1
    band[:, 0] = 2 * torch.eye(D, dtype=torch.float64) + J.mT @ J
    band[:, 1, 1:] = -torch.eye(D, dtype=torch.float64)       # A_{i, i-1}: first differences
    chol = BlockBandedCholesky(band, check=False)             # factor once, no host sync
    g = torch.randn(B, n, D, dtype=torch.float64)             # (B, n, D) or (B, n, D, R)
    x = chol.solve(g)                                         # (B, n, D)
    assert bool(chol.ok.all())
    assert torch.allclose(block_banded_matvec(band, x), g, atol=1e-8)
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from tgo.linalg.band_storage import as_block_matrix, check_block_band

__all__ = ["BlockBandedCholesky", "DENSE_BASE_WORK"]

# Cyclic reduction stops once the rows left, N scalar unknowns in all, have B·N³ <= this (B the
# number of matrices) and factors them as one dense N×N matrix: there one batched dense Cholesky
# costs less than the levels it replaces, each a handful of small batched ops (with B = 1 the
# base is up to N ≈ 200, with B = 256 up to N = 32).
DENSE_BASE_WORK = 2**23


@functools.lru_cache(maxsize=64)
def _tridiagonal_layout(n: int, D: int, b: int, device: torch.device, dtype: torch.dtype):
    """How :class:`BlockBandedCholesky` reads a block band (b+1, n, D, D), b >= 1, as a
    block-tridiagonal matrix of nb = ceil(n / b) super-blocks of size m = b·D (b consecutive
    block rows; the last super-block padded with identity rows). Super row t is stored as one
    (m, 3m) row ``T[t] = [A_tt | -A_t,t-1 | -A_t,t+1]`` (the couplings negated, zero at the ends).

    Returns ``(index, sign, fill, eye)``: ``T = sign * band.flatten(-4)[..., index] + fill``,
    ``index`` (nb·m·3m,) into the flattened band (entries i < k are never read), ``sign``
    (nb, m, 3m) in {0, ±1}, ``fill`` (nb, m, 3m) the identity of the padded rows, ``eye`` (m, m).
    """
    nb, m = -(-n // b), b * D
    t = torch.arange(nb, device=device)[:, None, None]  # super row
    rr, cc = torch.arange(m, device=device)[None, :, None], torch.arange(3 * m, device=device)[None, None, :]
    r, p = rr // D, rr % D  # block row in the super row, row in the block
    group, c, q = cc // m, (cc % m) // D, cc % D  # column group (A_tt, left, right), block column, column
    i = t * b + r  # block row of A
    j = (t + (group == 2).long() - (group == 1).long()) * b + c  # block column of A
    k = i - j
    lower = (k >= 0) & (k <= b) & (j >= 0) & (i < n)  # band[k, i][p, q]
    upper = (k < 0) & (k >= -b) & (j < n)  # band[-k, j][q, p]
    index = torch.where(lower, ((k * n + i) * D + p) * D + q, torch.where(upper, ((-k * n + j) * D + q) * D + p, 0))
    sign = (lower | upper).to(dtype) * torch.where(group == 0, 1.0, -1.0).to(dtype)
    fill = ((i >= n) & (i == j) & (p == q)).to(dtype)
    return index.reshape(-1), sign, fill, torch.eye(m, dtype=dtype, device=device)  # built on the device: no copies


def _reduction_levels(nb: int, m: int, B: int) -> tuple[list[tuple[int, int, int, int]], tuple[int, int], int]:
    """The odd–even schedule on nb super rows of size m. Level l works on the rows h·(i+1) - 1
    (h = 2^l, 0-based) of the original order; it eliminates ne of them, h - 1 + j·step
    (step = 2h), and keeps nk, step - 1 + j·step, for the next level. Returns the levels
    ``(h, step, ne, nk)``, the dense base ``(h, rows)`` (the rows left once B·(rows·m)³ <=
    DENSE_BASE_WORK for B matrices, or one row is left) and the length of the solve's buffer (a
    zero row in front, and one behind the last row wherever an eliminated row's right neighbour
    is missing)."""
    levels, size, l = [], nb + 1, 0
    while (nb >> l) > 1 and B * ((nb >> l) * m) ** 3 > DENSE_BASE_WORK:
        rows, h = nb >> l, 1 << l
        ne, nk = (rows + 1) // 2, rows // 2
        levels.append((h, 2 * h, ne, nk))
        size = max(size, ne * 2 * h + 1)
        l += 1
    return levels, (1 << l, nb >> l), size


def _cholesky_solve(L: Tensor, b: Tensor) -> Tensor:
    """(L Lᵀ)⁻¹ b by two triangular solves (cuBLAS on CUDA: ``torch.cholesky_solve`` takes MAGMA
    for batches there, which can synchronize with the host)."""
    return torch.linalg.solve_triangular(L.mT, torch.linalg.solve_triangular(L, b, upper=False), upper=True)


def _rows(X: Tensor, start: int, step: int, count: int) -> Tensor:
    """The rows start, start + step, ... (count of them) of X (..., rows, m, w), a view."""
    return X[..., start : start + step * (count - 1) + 1 : step, :, :]


class BlockBandedCholesky:
    """Factorization of a symmetric positive-definite block-banded matrix by block cyclic
    reduction, for batched solves ``A x = f``.

    ``band`` (..., b+1, n, D, D) is A in lower block-band form: ``band[..., k, i] = A_{i, i-k}``
    (entries with i < k are ignored, the diagonal blocks are symmetric). For b > 1, b consecutive
    block rows are grouped into super-blocks of size bD (n padded up to a multiple of b with
    identity rows), which makes A block tridiagonal; b = 0 is block diagonal (one batched
    Cholesky of the n blocks).

    Block cyclic (odd–even) reduction then eliminates every other super row at once: one batched
    ``cholesky_ex`` of their diagonal blocks and one triangular solve for the multipliers; the
    Schur complement on the rows kept is again block tridiagonal and is reduced in turn, a Python
    loop over at most ⌊log2 n⌋ levels, none over n. Once few unknowns are left
    (``DENSE_BASE_WORK``) they are factored as one dense matrix. All of this is the Cholesky
    factorization of P A Pᵀ for an odd–even permutation P, so it is as stable as Cholesky on any
    SPD matrix (no pivoting needed). A solve is then a few batched matmuls per level on the way
    down and on the way up, and one dense triangular solve at the base.

    Nothing synchronizes with the device when ``check=False``: ``self.ok`` (a bool tensor of the
    batch shape) is False where a pivot block was not positive definite or the input was not
    finite, and the solutions of those batch elements are meaningless (the others are
    unaffected). With ``check=True`` a ValueError names the first such batch element and block
    row. Device and dtype follow ``band``; not meant to be differentiated through.
    """

    def __init__(self, band: Tensor, check: bool = True):
        b, n, D = check_block_band(band)
        batch = band.shape[:-4]
        self.n, self.D, self.b = n, D, b
        if b == 0:
            T = band[..., 0, :, :, :]  # (..., n, D, D)
            finite = torch.isfinite(T.sum((-3, -2, -1)))  # a NaN or inf anywhere gives a non-finite sum
            base, info = torch.linalg.cholesky_ex(T)
            self.ok = finite & ~info.bool().any(-1)
            self._levels, self._base, self._size, infos = [], (1, n), n + 1, [info]
            self._factors = {band.dtype: ([], base)}
            if check and not bool(self.ok.all()):
                self._raise(band, infos)
            return
        index, sign, fill, eye = _tridiagonal_layout(n, D, b, band.device, band.dtype)
        nb, m = fill.shape[0], b * D
        T = band.reshape(*batch, -1).index_select(-1, index).view(*batch, *fill.shape).mul_(sign)  # (..., nb, m, 3m)
        if nb * b > n:
            T += fill
        finite = torch.isfinite(T.sum((-3, -2, -1)))  # (...,): a NaN or inf anywhere gives a non-finite sum
        self._levels, self._base, self._size = _reduction_levels(nb, m, batch.numel())
        factors, infos = [], []
        for h, step, ne, nk in self._levels:
            Te, Tk = T[..., 0::2, :, :], T[..., 1::2, :, :]  # (..., ne | nk, m, 3m): eliminated, kept
            L, info = torch.linalg.cholesky_ex(Te[..., :m])  # reads the lower triangles
            infos.append(info)
            Te[..., :m].copy_(eye)
            W = torch.linalg.solve_triangular(L, Te, upper=False)  # (..., ne, m, 3m): L⁻¹[I | N]
            Z = W[..., :m].mT @ W  # [D⁻¹ | D⁻¹N], N = [-A_e,e-1 | -A_e,e+1]
            G = W[..., m:].mT @ W[..., m:]  # (..., ne, 2m, 2m): NᵀD⁻¹N
            # Schur complement: kept row j sits between the eliminated rows j (left) and j+1 (right,
            # missing for the last kept row when ne == nk)
            Gl, Gr = G[..., :nk, m:, :], G[..., 1:, :m, :]  # (..., nk | ne-1, m, 2m)
            diag = Tk[..., :m] - Gl[..., m:]  # (..., nk, m, m)
            diag[..., : ne - 1, :, :] -= Gr[..., :m]
            right = Gr[..., m:] if ne > nk else torch.nn.functional.pad(Gr[..., m:], (0, 0, 0, 0, 0, 1))
            T = torch.cat([diag, Gl[..., :m], right], -1)  # (..., nk, m, 3m)
            factors.append(Z)
        # the base: the rows left as one dense (rows·m)² matrix (lower triangle only)
        rows, N = T.shape[-3], T.shape[-3] * m
        A = T.new_zeros(*batch, N, N)
        blocks = (*A.stride()[:-2], (N + 1) * m, N, 1)  # diagonal blocks of A
        A.as_strided((*batch, rows, m, m), blocks).copy_(T[..., :m])
        if rows > 1:
            A.as_strided((*batch, rows - 1, m, m), blocks, m * N).copy_(T[..., 1:, :, m : 2 * m].neg())
        base, info = torch.linalg.cholesky_ex(A)  # (..., N, N)
        infos.append(info[..., None])
        self.ok = finite & ~torch.cat(infos, -1).bool().any(-1)
        self._factors = {band.dtype: (factors, base)}  # dtype -> (per level Z, dense base factor)
        if check and not bool(self.ok.all()):
            self._raise(band, infos)

    def _raise(self, band: Tensor, infos: list[Tensor]) -> None:
        """The ValueError for the first batch element that is not SPD (or not finite)."""
        b, n, D = self.b, self.n, self.D
        first = int((~self.ok).reshape(-1).nonzero()[0, 0])
        batch = band.shape[:-4]
        idx = tuple(int(t) for t in torch.unravel_index(torch.tensor(first), batch)) if batch else ()
        used = torch.arange(n, device=band.device) >= torch.arange(b + 1, device=band.device)[:, None]  # (b+1, n)
        bad = (~torch.isfinite(band.reshape(-1, b + 1, n, D * D)[first])).any(-1) & used
        if bool(bad.any()):
            row = int(bad.any(0).nonzero()[0, 0])
            raise ValueError(
                f"matrix is not symmetric positive definite: non-finite entries at batch index {idx}, block row {row}"
            )
        s = max(b, 1)
        (hb, rows), m = self._base, s * D
        for (h, step, count, _), info in zip([*self._levels, (hb, hb, rows, 0)], infos):
            info = info.reshape(-1, info.shape[-1])[first]
            if bool(info.any()):
                j = int(info.nonzero()[0, 0])
                col = int(info[j]) - 1  # first failing column of that pivot block
                if len(info) < count:  # the dense base: one pivot block over all its rows
                    j, col = col // m, col % m
                row = (h - 1 + j * step) * s + col // D
                raise ValueError(
                    f"matrix is not symmetric positive definite: pivot block not positive definite at batch index "
                    f"{idx}, block row {row}"
                )
        raise ValueError(f"matrix is not symmetric positive definite: entries too large at batch index {idx}")

    def take(self, idx: Tensor) -> "BlockBandedCholesky":
        """The factorization of the batch elements ``idx`` (first batch dim), without refactoring."""
        out = object.__new__(BlockBandedCholesky)
        out.__dict__.update(self.__dict__)
        out.ok = self.ok[idx]
        out._factors = {dt: ([Z[idx] for Z in fs], base[idx]) for dt, (fs, base) in self._factors.items()}
        return out

    def solve(self, rhs: Tensor) -> Tensor:
        """Solve A x = rhs, rhs (..., n, D) or (..., n, D, R) -> same shape (batch dims broadcast
        with the factorization's, dtype promoted). One pass down the levels (the rows eliminated at
        a level give ``y = D⁻¹f`` and update their kept neighbours' right-hand sides), the dense
        base, and one pass up (``x = y + D⁻¹N [x_left; x_right]``), all in one buffer that holds
        the rows in their original order, with a zero row in front and, where needed, behind."""
        n, D = self.n, self.D
        factors, base = next(iter(self._factors.values()))
        rhs, vector = as_block_matrix(rhs, n, D, base.dim() - (3 if self.b == 0 else 2))
        dtype = torch.promote_types(base.dtype, rhs.dtype)
        if dtype not in self._factors:
            self._factors[dtype] = ([Z.to(dtype) for Z in factors], base.to(dtype))
        factors, base = self._factors[dtype]
        if self.b == 0:
            x = _cholesky_solve(base, rhs.to(dtype))  # (..., n, D, R)
            return x.squeeze(-1) if vector else x
        s, m, R = self.b, self.b * D, rhs.shape[-1]
        batch = torch.broadcast_shapes(base.shape[:-2], rhs.shape[:-3])
        X = rhs.new_zeros(*batch, self._size, m, R, dtype=dtype)  # row t + 1 holds super row t
        blocks = X.view(*batch, self._size * s, D, R)
        blocks[..., s : s + n, :, :] = rhs
        ys = []
        for (h, step, ne, nk), Z in zip(self._levels, factors):  # down: reduce the right-hand side
            w = Z.mT @ _rows(X, h, step, ne)  # (..., ne, 3m, R): [D⁻¹f; (D⁻¹N)ᵀf]
            _rows(X, step, step, nk).add_(w[..., :nk, 2 * m :, :])  # from the left neighbour
            if ne > 1:
                _rows(X, step, step, ne - 1).add_(w[..., 1:, m : 2 * m, :])  # from the right one
            ys.append(w[..., :m, :])
        h, rows = self._base
        xb = _rows(X, h, h, rows)  # (..., rows, m, R)
        xb.copy_(_cholesky_solve(base, xb.reshape(*batch, rows * m, R)).reshape(xb.shape))
        stride = X.stride()
        for (h, step, ne, nk), Z, y in zip(reversed(self._levels), reversed(factors), reversed(ys)):  # up
            row = step * stride[-3]  # eliminated row j has its neighbours at rows j·step and (j+1)·step
            near = X.as_strided((*batch, ne, 2, m, R), (*stride[:-3], row, row, *stride[-2:]))
            torch.add(y, Z[..., m:] @ near.reshape(*batch, ne, 2 * m, R), out=_rows(X, h, step, ne))  # (..., ne, m, R)
        x = blocks[..., s : s + n, :, :].contiguous()
        return x.squeeze(-1) if vector else x
