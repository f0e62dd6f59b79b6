"""Tests for tgo.linalg.band_storage, tgo.linalg.banded and tgo.linalg.prefix_scan: band storage, banded Cholesky, scan-based
solve vs dense / sequential solves.

One test per behaviour: a grid of sizes, bandwidths, batch shapes or matrix kinds is checked
inside the test by :func:`check_each`, which runs every case and names each one that fails."""

import functools
import zlib

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import tgo.linalg.banded
from tgo.linalg.band_storage import (
    banded_from_dense,
    banded_matvec,
    banded_to_dense,
    block_banded_from_dense,
    block_banded_matvec,
    block_banded_to_dense,
)
from tgo.linalg.banded import BandedCholesky, banded_cholesky, solve_banded_spd
from tgo.linalg.block_banded import BlockBandedCholesky

DTYPE = torch.float64
SEED = 1234
RTOL = 1e-10  # ‖x - x_ref‖ / ‖x_ref‖ against torch.linalg.solve
# The optimizer's metric (1/dt) KᵀWK at n >= 512 has cond(A) ~ 1e8: there LAPACK itself is ~1e-10 off an
# extended-precision reference (see test_metric_accuracy_vs_long_double), so the two solvers may differ by ~2e-10.
RTOL_ILL = 1e-9
BACKWARD_TOL = 1e-14  # normwise backward error ‖Ax - b‖ / (‖A‖ ‖x‖), observed <= 1.2e-15
BANDWIDTHS = (1, 2, 3)
RHS_COLS = (1, 7)
BATCH_SIZES = (1, 7, 64, 512)
SMALL_SIZES = [(1, 5), (7, 64), (3, 130)]  # (B, n): every matrix kind, bandwidth and R
LARGE_SIZES = [(512, 256), (64, 1024), (512, 1024)]  # (B, n): a subset of (kind, p, R), see LARGE_CASES
DENSE_CHECK_MAX = 2  # batch elements compared against the dense solve (dense n=1024 solves are costly)
CASES = [(kind, p) for kind in ("kwk", "diagdom") for p in BANDWIDTHS] + [("metric", 1)]
LARGE_CASES = [("metric", 1, 1), ("metric", 1, 7), ("kwk", 2, 7), ("diagdom", 3, 1)]  # (kind, p, R)
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


# ---------------------------------------------------------------------- helpers
def make_gen(*key) -> torch.Generator:
    """A generator seeded deterministically from SEED and a key."""
    return torch.Generator().manual_seed(SEED + zlib.crc32(repr(key).encode()))


def lower_band_mask(p: int, n: int) -> torch.Tensor:
    """(p+1, n) mask of the used band entries (i >= k)."""
    return (torch.arange(n)[None, :] >= torch.arange(p + 1)[:, None]).to(DTYPE)


def kwk_band(kband: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Band of KᵀWK for lower-banded K (kband (..., p+1, n), kband[k, i] = K[i, i-k]) and W = diag(w) (..., n).

    (KᵀWK)[i, i-k] = sum_t K[i+t, i] w[i+t] K[i+t, i-k], t = 0..p-k.
    """
    p, n = kband.shape[-2] - 1, kband.shape[-1]
    band = torch.zeros_like(kband)  # (..., p+1, n)
    for k in range(p + 1):
        for t in range(min(p - k, n - 1) + 1):
            prod = kband[..., t, :] * kband[..., t + k, :] * w  # (..., n), indexed by m = i + t
            band[..., k, : n - t] += prod[..., t:]
    return band


def random_band(kind: str, B: int, n: int, p: int, gen: torch.Generator) -> torch.Tensor:
    """A random SPD band (B, p+1, n) of the given kind."""
    mask = lower_band_mask(p, n)
    if kind == "kwk":  # KᵀWK, K lower-banded and row diagonally dominant (difference-like, well conditioned)
        diag = 1 + torch.rand(B, n, generator=gen, dtype=DTYPE)
        kband = (2 * torch.rand(B, p + 1, n, generator=gen, dtype=DTYPE) - 1) * (0.9 / max(p, 1)) * diag[:, None]
        kband[:, 0] = diag
        w = 0.1 + torch.rand(B, n, generator=gen, dtype=DTYPE)
        return kwk_band(kband * mask, w)
    if kind == "diagdom":  # random symmetric, strictly diagonally dominant with positive diagonal
        band = (2 * torch.rand(B, p + 1, n, generator=gen, dtype=DTYPE) - 1) * mask
        absrow = banded_matvec(band.abs(), torch.ones(B, n, dtype=DTYPE)) - band[:, 0].abs()  # sum_j≠i |A_ij|
        band[:, 0] = absrow + 0.1 + torch.rand(B, n, generator=gen, dtype=DTYPE)
        return band
    if kind == "metric":  # the optimizer's metric (1/dt) KᵀWK, K the first-difference matrix, w in 1e-3..1
        assert p == 1
        kband = torch.stack([torch.ones(B, n, dtype=DTYPE), -torch.ones(B, n, dtype=DTYPE)], dim=1) * mask
        w = 10 ** (-3 * torch.rand(B, n, generator=gen, dtype=DTYPE))
        dt = 0.05
        return kwk_band(kband, w) / dt
    raise ValueError(kind)


@functools.lru_cache(maxsize=8)
def problem(kind: str, p: int, B: int, n: int):
    """Cached (band, factorization) so that the R variants and the different checks share one factor."""
    band = random_band(kind, B, n, p, make_gen("band", kind, p, B, n))
    return band, BandedCholesky(band)


def dense_solve(A: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """torch.linalg.solve one matrix at a time: the batched CPU (MKL) solve can fail or hang with several
    threads ("Parameter 6 was incorrect on entry to DLASWP", pytorch/pytorch#142815, #141358)."""
    batch = torch.broadcast_shapes(A.shape[:-2], b.shape[:-2])
    A = A.expand(*batch, *A.shape[-2:]).reshape(-1, *A.shape[-2:])  # (N, n, n)
    bb = b.expand(*batch, *b.shape[-2:]).reshape(-1, *b.shape[-2:])  # (N, n, R)
    return torch.stack([torch.linalg.solve(Ai, bi) for Ai, bi in zip(A, bb)]).reshape(*batch, *b.shape[-2:])


def rel_err(x: torch.Tensor, ref: torch.Tensor) -> float:
    """max over batch elements of ‖x - ref‖ / ‖ref‖ over (n, R)."""
    return float(((x - ref).norm(dim=(-2, -1)) / ref.norm(dim=(-2, -1))).max())


def backward_err(band: torch.Tensor, x: torch.Tensor, b: torch.Tensor) -> float:
    """max over batch elements of the normwise backward error ‖Ax - b‖∞ / (‖A‖∞ ‖x‖∞)."""
    res = (banded_matvec(band, x) - b).abs().amax(dim=(-2, -1))
    a_norm = banded_matvec(band.abs(), torch.ones_like(x[..., :1])).amax(dim=(-2, -1))  # max abs row sum
    return float((res / (a_norm * x.abs().amax(dim=(-2, -1)))).max())


def check_each(check, cases) -> None:
    """Run ``check(**case)`` for every case of a grid (a list of keyword-argument dicts) and fail
    naming each case that fails and why: one test per behaviour, every case still checked."""
    failed = []
    for case in cases:
        try:
            check(**case)
        except (Exception, pytest.fail.Exception) as exc:  # an assert, a missing raise or an error
            name = ", ".join(f"{k}={v!r}" for k, v in case.items())
            lines = [tb.tb_lineno for tb in _frames(exc.__traceback__) if tb.tb_frame.f_code.co_filename == __file__]
            first = (str(exc).strip().splitlines() or [""])[0][:300]
            failed.append(f"[{name}] line {lines[-1] if lines else '?'}: {type(exc).__name__}: {first}")
    if failed:
        pytest.fail(f"{len(failed)} of {len(cases)} cases failed:\n" + "\n".join(failed), pytrace=False)


def _frames(tb):
    while tb is not None:
        yield tb
        tb = tb.tb_next


def dense_check_idx(B: int) -> torch.Tensor:
    return torch.linspace(0, B - 1, min(B, DENSE_CHECK_MAX)).round().long().unique()


def check_against_dense(kind, p, B, n, R):
    band, chol = problem(kind, p, B, n)
    b = torch.randn(B, n, R, generator=make_gen("rhs", kind, p, B, n, R), dtype=DTYPE)
    x = chol.solve(b)  # (B, n, R)
    assert x.shape == b.shape and x.dtype == DTYPE
    idx = dense_check_idx(B)
    x_ref = dense_solve(banded_to_dense(band[idx]), b[idx])
    tol = RTOL_ILL if kind == "metric" and n >= 512 else RTOL
    assert rel_err(x[idx], x_ref) < tol
    assert backward_err(band, x, b) < BACKWARD_TOL  # every batch element


def dense_lower(Lband: torch.Tensor) -> torch.Tensor:
    """Dense lower-triangular L (..., n, n) from band form."""
    p, n = Lband.shape[-2] - 1, Lband.shape[-1]
    L = torch.diag_embed(Lband[..., 0, :])
    for k in range(1, min(p, n - 1) + 1):
        L = L + torch.diag_embed(Lband[..., k, k:], offset=-k)
    return L


# ---------------------------------------------------------------------- solve vs dense
def test_solve_matches_dense_small():
    """Every matrix kind, bandwidth and number of right-hand sides at the small sizes."""
    check_each(check_against_dense,
               [dict(B=B, n=n, kind=kind, p=p, R=R) for B, n in SMALL_SIZES for kind, p in CASES for R in RHS_COLS])


def test_solve_matches_dense_large():
    check_each(check_against_dense,
               [dict(B=B, n=n, kind=kind, p=p, R=R) for B, n in LARGE_SIZES for kind, p, R in LARGE_CASES])


def test_solve_batch_sizes():
    check_each(check_against_dense,
               [dict(B=B, n=64, kind=kind, p=p, R=7) for B in BATCH_SIZES for kind, p in [("metric", 1), ("kwk", 3)]])


def test_metric_accuracy_vs_long_double():
    """At n=1024 the metric is ill conditioned: both solvers are ~1e-10 off a long-double Thomas solve."""
    B, n = 4, 1024
    band, chol = problem("metric", 1, B, n)
    b = torch.randn(B, n, 1, generator=make_gen("ld"), dtype=DTYPE)
    d = band[:, 0].numpy().astype(np.longdouble)  # (B, n)
    e = band[:, 1].numpy().astype(np.longdouble)  # e[:, i] = A[i, i-1]
    y = b[..., 0].numpy().astype(np.longdouble)
    for i in range(1, n):  # Thomas algorithm, vectorized over the batch
        m = e[:, i] / d[:, i - 1]
        d[:, i] -= m * e[:, i]
        y[:, i] -= m * y[:, i - 1]
    x_ld = y.copy()
    x_ld[:, -1] /= d[:, -1]
    for i in range(n - 2, -1, -1):
        x_ld[:, i] = (y[:, i] - e[:, i + 1] * x_ld[:, i + 1]) / d[:, i]

    def err(x):
        diff = x[..., 0].numpy().astype(np.longdouble) - x_ld
        return float((np.linalg.norm(diff, axis=-1) / np.linalg.norm(x_ld, axis=-1)).max())

    err_scan, err_dense = err(chol.solve(b)), err(dense_solve(banded_to_dense(band), b))
    assert err_scan < RTOL_ILL / 2 and err_dense < RTOL_ILL / 2


# ---------------------------------------------------------------------- factorization / sequential / matvec
def test_factor_reconstructs():
    def check(B, n, kind, p):
        band, chol = problem(kind, p, B, n)
        assert chol.L.shape == band.shape and chol.p == p and chol.n == n
        assert bool((chol.L[:, 0] > 0).all())
        L = dense_lower(chol.L)
        A = banded_to_dense(band)
        assert float((L @ L.mT - A).norm() / A.norm()) < 1e-14

    check_each(check, [dict(B=B, n=n, kind=kind, p=p) for B, n in [(7, 64), (2, 300)] for kind, p in CASES])


def test_sequential_matches_scan():
    def check(B, n, kind, p, R):
        _, chol = problem(kind, p, B, n)
        b = torch.randn(B, n, R, generator=make_gen("seq", B, n, R), dtype=DTYPE)
        assert rel_err(chol.solve_sequential(b), chol.solve(b)) < 1e-12

    check_each(check, [dict(B=B, n=n, kind=kind, p=p, R=R)
                       for B, n in [(1, 5), (7, 64), (64, 1024)] for kind, p in CASES for R in RHS_COLS])


def test_matvec_matches_dense_and_inverts_solve():
    def check(kind, p):
        B, n = 5, 40
        band, chol = problem(kind, p, B, n)
        x = torch.randn(B, n, 3, generator=make_gen("mv", kind, p), dtype=DTYPE)
        assert rel_err(banded_matvec(band, x), banded_to_dense(band) @ x) < 1e-14
        y = chol.solve(x)
        assert backward_err(band, y, x) < BACKWARD_TOL
        assert rel_err(banded_matvec(band, y), x) < (1e-9 if kind == "metric" else 1e-13)  # metric: cond ~1e5 here

    check_each(check, [dict(kind=kind, p=p) for kind, p in CASES])


# ---------------------------------------------------------------------- band storage
def test_band_storage_roundtrip():
    def check(p):
        g = make_gen("roundtrip", p)
        B, n = 3, 9
        X = torch.randn(B, n, n, generator=g, dtype=DTYPE)
        i, j = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
        A = (X + X.mT) * ((i - j).abs() <= p)  # symmetric, bandwidth p
        band = banded_from_dense(A, p)
        assert band.shape == (B, p + 1, n)
        for k in range(p + 1):
            for r in range(n):
                assert band[1, k, r] == (A[1, r, r - k] if r >= k else 0)
        assert torch.equal(banded_to_dense(band), A)
        assert torch.equal(banded_from_dense(banded_to_dense(band), p), band)

    check_each(check, [dict(p=p) for p in (0,) + BANDWIDTHS])


def test_kwk_helper_matches_dense():
    """The test helper that builds KᵀWK directly in band form agrees with the dense product."""
    for p in BANDWIDTHS:
        g = make_gen("kwk", p)
        n = 12
        kband = torch.randn(2, p + 1, n, generator=g, dtype=DTYPE) * lower_band_mask(p, n)
        w = torch.rand(2, n, generator=g, dtype=DTYPE)
        K = dense_lower(kband)
        dense = K.mT @ torch.diag_embed(w) @ K
        assert torch.allclose(banded_to_dense(kwk_band(kband, w)), dense, rtol=0, atol=1e-14)


# ---------------------------------------------------------------------- edge cases and shapes
def test_n_equals_one():
    def check(p):
        band = torch.zeros(3, p + 1, 1, dtype=DTYPE)
        band[:, 0, 0] = torch.tensor([2.0, 4.0, 0.5], dtype=DTYPE)
        b = torch.randn(3, 1, 2, generator=make_gen("n1", p), dtype=DTYPE)
        x = solve_banded_spd(band, b)
        assert torch.allclose(x, b / band[:, 0, 0, None, None], rtol=1e-15, atol=0)
        assert torch.allclose(BandedCholesky(band).solve_sequential(b), x, rtol=1e-15, atol=0)

    check_each(check, [dict(p=p) for p in (0,) + BANDWIDTHS])


def test_n_less_than_p_and_unused_corner_ignored():
    def check(n):
        p = 3
        band, chol = problem("diagdom", p, 4, n)
        b = torch.randn(4, n, 2, generator=make_gen("np-rhs", n), dtype=DTYPE)
        x_ref = dense_solve(banded_to_dense(band), b)
        assert rel_err(chol.solve(b), x_ref) < RTOL
        assert rel_err(chol.solve_sequential(b), x_ref) < RTOL
        junk = band + 100.0 * (1 - lower_band_mask(p, n))  # entries band[k, i<k] do not exist and must be ignored
        assert rel_err(solve_banded_spd(junk, b), x_ref) < RTOL
        assert torch.equal(banded_to_dense(junk), banded_to_dense(band))
        assert torch.equal(banded_matvec(junk, b), banded_matvec(band, b))

    check_each(check, [dict(n=n) for n in (1, 2, 3)])


def test_vector_rhs_and_batch_shapes():
    band, chol = problem("kwk", 2, 6, 33)
    b = torch.randn(6, 33, generator=make_gen("vec"), dtype=DTYPE)
    x = chol.solve(b)
    assert x.shape == (6, 33)
    assert torch.equal(x, chol.solve(b[..., None])[..., 0])
    assert torch.equal(chol.solve_sequential(b), chol.solve_sequential(b[..., None])[..., 0])
    assert banded_matvec(band, x).shape == (6, 33)
    # several leading batch dims, and none
    band4 = band.reshape(2, 3, 3, 33)
    b4 = torch.randn(2, 3, 33, 4, generator=make_gen("b4"), dtype=DTYPE)
    assert rel_err(solve_banded_spd(band4, b4).reshape(6, 33, 4), chol.solve(b4.reshape(6, 33, 4))) < 1e-15
    x0 = solve_banded_spd(band[0], b[0])  # band (p+1, n), b (n,)
    assert x0.shape == (33,) and float((x0 - x[0]).norm() / x[0].norm()) < 1e-14
    # one factorization broadcast against a batch of right-hand sides
    xb = banded_cholesky(band[0]).solve(b4[0, :, :, :])  # band (p+1, n), b (3, n, 4)
    assert xb.shape == (3, 33, 4)
    assert rel_err(xb, dense_solve(banded_to_dense(band[0]), b4[0])) < RTOL


def test_factor_constructors_and_take():
    band, chol = problem("diagdom", 2, 7, 64)
    b = torch.randn(7, 64, 3, generator=make_gen("ctor"), dtype=DTYPE)
    x = chol.solve(b)
    assert torch.equal(BandedCholesky.factor(band).solve(b), x)
    assert torch.equal(banded_cholesky(band).L, chol.L)
    assert torch.equal(solve_banded_spd(band, b), x)
    idx = torch.tensor([5, 0, 2])
    sub = chol.take(idx)
    assert torch.equal(sub.L, chol.L[idx])
    assert rel_err(sub.solve(b[idx]), x[idx]) < 1e-15


def test_not_spd_raises():
    band = random_band("diagdom", 4, 20, 2, make_gen("nspd"))
    bad = band.clone()
    bad[2, 0, 5] = -1.0  # rows 0..4 factor fine, row 5 has a negative pivot
    with pytest.raises(ValueError, match=r"batch index \(2,\), row 5"):
        BandedCholesky(bad)
    with pytest.raises(ValueError, match="not symmetric positive definite"):
        solve_banded_spd(torch.zeros(2, 2, 7, dtype=DTYPE), torch.ones(2, 7, dtype=DTYPE))
    indefinite = torch.tensor([[1.0, 1.0], [0.0, 2.0]], dtype=DTYPE)  # [[1, 2], [2, 1]]
    with pytest.raises(ValueError, match=r"batch index \(\), row 1"):
        BandedCholesky(indefinite)
    nan = band.clone()
    nan[1, 1, 3] = float("nan")
    with pytest.raises(ValueError, match=r"batch index \(1,\)"):
        BandedCholesky(nan)


def test_bad_shapes_raise():
    band, chol = problem("kwk", 1, 7, 64)
    with pytest.raises(ValueError):
        BandedCholesky(torch.ones(5, dtype=DTYPE))  # 1-D
    with pytest.raises(ValueError):
        BandedCholesky(torch.ones(2, 3, dtype=torch.int64))  # not floating point
    with pytest.raises(ValueError):
        BandedCholesky(torch.ones(3, 2, 0, dtype=DTYPE))  # n = 0
    with pytest.raises(ValueError):
        chol.solve(torch.ones(7, 63, 2, dtype=DTYPE))  # wrong n
    with pytest.raises(ValueError):
        chol.solve(torch.ones(7, 63, dtype=DTYPE))  # wrong n, vector
    with pytest.raises(ValueError):
        banded_matvec(band, torch.ones(7, 65, 1, dtype=DTYPE))
    with pytest.raises(ValueError):
        banded_from_dense(torch.ones(3, 4, dtype=DTYPE), 1)  # not square
    with pytest.raises(ValueError):
        banded_from_dense(torch.ones(4, 4, dtype=DTYPE), -1)


# ---------------------------------------------------------------------- dtype / device
def test_float32():
    def check(kind, p):
        band, chol = problem(kind, p, 7, 64)
        b = torch.randn(7, 64, 3, generator=make_gen("f32", kind, p), dtype=DTYPE)
        chol32 = BandedCholesky(band.float())
        x32 = chol32.solve(b.float())
        assert chol32.L.dtype == torch.float32 and x32.dtype == torch.float32
        assert chol32.solve_sequential(b.float()).dtype == torch.float32
        assert banded_matvec(band.float(), b.float()).dtype == torch.float32
        assert rel_err(x32.double(), chol.solve(b)) < 1e-4
        assert rel_err(chol32.solve_sequential(b.float()).double(), chol.solve(b)) < 1e-4

    check_each(check, [dict(kind=kind, p=p) for kind, p in [("kwk", 1), ("kwk", 3), ("diagdom", 2)]])


@pytest.mark.parametrize("device", DEVICES)
def test_device_follows_inputs(device):
    band, chol = problem("kwk", 2, 7, 64)
    b = torch.randn(7, 64, 2, generator=make_gen("dev"), dtype=DTYPE)
    chol_d = BandedCholesky(band.to(device))
    x = chol_d.solve(b.to(device))
    assert x.device.type == device and chol_d.L.device.type == device
    assert rel_err(x.cpu(), chol.solve(b)) < 1e-13
    assert banded_matvec(band.to(device), x).device.type == device


# ---------------------------------------------------------------------- property test
@settings(max_examples=60, deadline=None)
@given(
    p=st.integers(0, 4),
    n=st.integers(1, 40),
    B=st.integers(1, 4),
    R=st.integers(1, 3),
    kind=st.sampled_from(["kwk", "diagdom"]),
    seed=st.integers(0, 2**31 - 1),
)
def test_property_solve_matches_dense(p, n, B, R, kind, seed):
    g = torch.Generator().manual_seed(seed)
    band = random_band(kind, B, n, p, g)
    b = torch.randn(B, n, R, generator=g, dtype=DTYPE)
    x_ref = dense_solve(banded_to_dense(band), b)
    chol = BandedCholesky(band)
    assert rel_err(chol.solve(b), x_ref) < RTOL
    assert rel_err(chol.solve_sequential(b), x_ref) < RTOL


def test_planner_metric_matches_dense_within_1e10():
    """The metric the planner factors, M = KᵀWK/dt with W from eq. 29 over a random smooth σ
    profile (W in [0.01, 1]), solved for 7 joint columns, equals the dense solve within 1e-10."""
    from tgo.optim.metric import metric_band, metric_weights

    def check(B, n):
        gen = torch.Generator().manual_seed(B + n)
        t = torch.linspace(0, 1, n + 2, dtype=torch.float64)
        freq = torch.rand(B, 1, generator=gen, dtype=torch.float64) * 3 + 0.5
        phase = torch.rand(B, 1, generator=gen, dtype=torch.float64) * 6.3
        sigma = 0.01 + 0.3 * torch.sin(freq * 3.14159 * t + phase).pow(2)  # (B, n+2)
        w = metric_weights(sigma, 1.0, 5.0, normalize=True, floor=0.01)
        band = metric_band(w, n + 2)
        b = torch.randn(B, n, 7, generator=gen, dtype=torch.float64)
        x = BandedCholesky(band).solve(b)
        idx = torch.tensor([0, B - 1])
        x_ref = dense_solve(banded_to_dense(band[idx]), b[idx])
        assert rel_err(x[idx], x_ref) < RTOL

    check_each(check, [dict(B=B, n=n) for B, n in [(512, 256), (64, 1024), (512, 1024)]])


def test_solves_in_other_dtypes_and_after_take_reuse_the_right_operators():
    """The scans' products are kept per dtype and carried through take(): a float32 factor with
    a float64 right-hand side solves in float64 (equal to the float64 factor's solve of the same
    float32 matrix), and a taken sub-factor that already holds them solves like its parent."""
    def check(p):
        band, chol = problem("diagdom", p, 5, 40)
        b = torch.randn(5, 40, 2, generator=make_gen("dtypes", p), dtype=DTYPE)
        chol32 = BandedCholesky(band.float())
        x32 = chol32.solve(b)  # promoted: float64 products built on first use
        assert x32.dtype == torch.float64 and torch.float64 in chol32._ops
        ref = BandedCholesky(band.float().double()).solve(b)
        assert rel_err(x32, ref) < 1e-6  # the float32 factor's rounding only
        idx = torch.tensor([4, 1])
        sub = chol32.take(idx)
        assert set(sub._ops) == {torch.float32, torch.float64}
        assert torch.equal(sub.solve(b[idx]), x32[idx])
        assert rel_err(chol.take(idx).solve(b[idx]), dense_solve(banded_to_dense(band[idx]), b[idx])) < RTOL

    check_each(check, [dict(p=p) for p in [1, 3]])


def test_diagonal_band_solves_like_dense():
    """p = 0 (a diagonal matrix) takes the scan-free path of solve()."""
    band = 1 + torch.rand(3, 1, 10, generator=make_gen("diag"), dtype=DTYPE)
    b = torch.randn(3, 10, 2, generator=make_gen("diag-rhs"), dtype=DTYPE)
    chol = BandedCholesky(band)
    ref = dense_solve(banded_to_dense(band), b)
    assert rel_err(chol.solve(b), ref) < RTOL and rel_err(chol.solve_sequential(b), ref) < RTOL
    assert rel_err(chol.solve(b[..., 0])[..., None], ref[..., :1]) < RTOL  # a vector right-hand side



# ====================================================================== block-banded matrices
BLOCK_BANDWIDTHS = (0, 1, 2)
BLOCK_SIZES = (1, 2, 3, 7)  # D
BLOCK_NS = (1, 2, 3, 5, 8, 17, 64)
BLOCK_BATCHES = ((), (1,), (7,), (2, 3))
BLOCK_LARGE = [((256,), 16, 7, 1), ((2,), 512, 7, 1), ((4,), 512, 3, 2)]  # (batch, n, D, b)
# "cyclic": reduce down to a single row (no dense base); "default": the library's dense base
BASES = ("cyclic", "default")


@pytest.fixture(params=BASES)
def base(request, monkeypatch):
    if request.param == "cyclic":
        monkeypatch.setattr(tgo.linalg.block_banded, "DENSE_BASE_WORK", 0)
    return request.param


def random_block_band(batch, n, D, b, gen, rank=2, shift=0.1, dtype=DTYPE):
    """A random SPD block-banded matrix in lower block-band form (*batch, b+1, n, D, D), and the same
    matrix built densely (*batch, nD, nD) on its own: the sum over the windows of b+1 consecutive blocks
    ending at block i of a random rank-``rank`` PSD term F_i F_iᵀ, plus ``shift`` I."""
    V = torch.randn(*batch, n, b + 1, D, rank, generator=gen, dtype=dtype)  # V[..., i, t]: block i-t of F_i
    band = torch.zeros(*batch, b + 1, n, D, D, dtype=dtype)
    for k in range(b + 1):  # A_{r, r-k} += V[i, t] V[i, t+k]ᵀ with r = i - t
        for t in range(b - k + 1):
            if t + k < n:
                band[..., k, k : n - t, :, :] += V[..., t + k :, t, :, :] @ V[..., t + k :, t + k, :, :].mT
    band[..., 0, :, :, :] += shift * torch.eye(D, dtype=dtype)
    A = shift * torch.eye(n * D, dtype=dtype).expand(*batch, n * D, n * D).clone()
    for i in range(n):
        lo = max(0, i - b)
        F = V[..., i, : i - lo + 1, :, :].flip(-3).reshape(*batch, (i - lo + 1) * D, rank)  # blocks lo..i
        A[..., lo * D : (i + 1) * D, lo * D : (i + 1) * D] += F @ F.mT
    return band, A


def flat(x: torch.Tensor) -> torch.Tensor:
    """(..., n, D, R) -> (..., nD, R)."""
    return x.reshape(*x.shape[:-3], -1, x.shape[-1])


def block_rel_err(x: torch.Tensor, ref: torch.Tensor) -> float:
    """max over batch elements of ‖x - ref‖ / ‖ref‖ over (n, D, R)."""
    return float(((x - ref).flatten(-3).norm(dim=-1) / ref.flatten(-3).norm(dim=-1)).max())


@functools.lru_cache(maxsize=4)
def large_block_problem(batch, n, D, b):
    """Cached (band, rhs, dense solution) of a large case, shared by both bases."""
    band, A = random_block_band(batch, n, D, b, make_gen("block-large", batch, n, D, b))
    f = torch.randn(*batch, n, D, 2, generator=make_gen("block-large-rhs", batch, n, D, b), dtype=DTYPE)
    x_ref = dense_solve(A, flat(f)).reshape(f.shape)
    return band, f, x_ref


# ---------------------------------------------------------------------- solve vs dense
def test_block_solve_matches_dense(base):
    """Every block bandwidth b, block size D, length n and batch shape."""
    def check(b, D, n, batch):
        band, A = random_block_band(batch, n, D, b, make_gen("block", b, D, n, batch))
        f = torch.randn(*batch, n, D, 3, generator=make_gen("block-rhs", b, D, n, batch), dtype=DTYPE)
        x_ref = dense_solve(A, flat(f)).reshape(f.shape)
        chol = BlockBandedCholesky(band)
        assert chol.ok.shape == batch and bool(chol.ok.all())
        x = chol.solve(f)  # (..., n, D, R)
        assert x.shape == f.shape and x.dtype == DTYPE
        assert block_rel_err(x, x_ref) < RTOL
        xv = chol.solve(f[..., 0])  # (..., n, D)
        assert xv.shape == f.shape[:-1]
        assert block_rel_err(xv[..., None], x_ref[..., :1]) < RTOL

    check_each(check, [dict(b=b, D=D, n=n, batch=batch)
                       for b in BLOCK_BANDWIDTHS for D in BLOCK_SIZES for n in BLOCK_NS for batch in BLOCK_BATCHES])


def test_block_solve_matches_dense_large(base):
    def check(batch, n, D, b):
        band, f, x_ref = large_block_problem(batch, n, D, b)
        chol = BlockBandedCholesky(band, check=False)
        assert bool(chol.ok.all())
        assert block_rel_err(chol.solve(f), x_ref) < RTOL

    check_each(check, [dict(batch=batch, n=n, D=D, b=b) for batch, n, D, b in BLOCK_LARGE])


def test_block_metric_kron_identity_matches_scalar_solver(base):
    """The trajectory metric M ⊗ I_D (M the ill-conditioned KᵀWK/dt, cond up to ~1e8 at n = 1024)
    solved for (n, D) equals the scalar banded solve of M with D columns."""
    def check(n):
        B, D = 4, 7
        mband = random_band("metric", B, n, 1, make_gen("kron", n))  # (B, 2, n)
        band = mband[..., None, None] * torch.eye(D, dtype=DTYPE)  # (B, 2, n, D, D)
        f = torch.randn(B, n, D, generator=make_gen("kron-rhs", n), dtype=DTYPE)
        x = BlockBandedCholesky(band).solve(f)
        ref = BandedCholesky(mband).solve(f)  # (B, n, D): D right-hand sides
        assert rel_err(x, ref) < (RTOL_ILL if n >= 512 else RTOL)

    check_each(check, [dict(n=n) for n in (64, 1024)])


def test_block_with_unit_blocks_equals_scalar_solver(base):
    """D = 1: a block band of width b = p is the scalar band of width p."""
    def check(p, kind):
        sband = random_band(kind, 5, 37, p, make_gen("unit", kind, p))  # (B, p+1, n)
        f = torch.randn(5, 37, 2, generator=make_gen("unit-rhs", kind, p), dtype=DTYPE)
        x = BlockBandedCholesky(sband[..., None, None]).solve(f[..., None, :])  # (B, n, 1, R)
        assert x.shape == (5, 37, 1, 2)
        assert rel_err(x[..., 0, :], BandedCholesky(sband).solve(f)) < 1e-12
        assert rel_err(x[..., 0, :], dense_solve(banded_to_dense(sband), f)) < RTOL

    check_each(check, [dict(p=p, kind=kind) for p in (0, 1, 2, 3) for kind in ("kwk", "diagdom")])


def test_block_rhs_shapes_and_broadcasting(base):
    n, D = 9, 3
    band, A = random_block_band((4,), n, D, 1, make_gen("bcast"))
    chol = BlockBandedCholesky(band)
    # one factorization (unbatched) against a batch of right-hand sides, with and without R
    chol0 = BlockBandedCholesky(band[0])
    f = torch.randn(5, n, D, 2, generator=make_gen("bcast-rhs"), dtype=DTYPE)
    ref0 = dense_solve(A[0], flat(f)).reshape(f.shape)
    assert chol0.ok.shape == ()
    assert block_rel_err(chol0.solve(f), ref0) < RTOL
    xv = chol0.solve(f[..., 0])  # (5, n, D): read as a batch of vectors
    assert xv.shape == (5, n, D) and block_rel_err(xv[..., None], ref0[..., :1]) < RTOL
    # batch dims broadcast: factor (4,) against rhs (2, 1, n, D, R) -> (2, 4, n, D, R)
    g = torch.randn(2, 1, n, D, 2, generator=make_gen("bcast-rhs2"), dtype=DTYPE)
    x = chol.solve(g)
    assert x.shape == (2, 4, n, D, 2)
    assert block_rel_err(x, dense_solve(A, flat(g)).reshape(x.shape)) < RTOL
    # n == D: a trailing (n, D, n) reads as (n, D, R) when the batch ranks say so
    band3, A3 = random_block_band((), 3, 3, 1, make_gen("square"))
    h = torch.randn(3, 3, 3, generator=make_gen("square-rhs"), dtype=DTYPE)
    x3 = BlockBandedCholesky(band3).solve(h)
    assert block_rel_err(x3, dense_solve(A3, flat(h)).reshape(h.shape)) < RTOL
    assert block_rel_err(block_banded_matvec(band3, x3), h) < 1e-13


# ---------------------------------------------------------------------- storage and matvec
def test_block_band_storage_roundtrip():
    def check(b, D):
        g = make_gen("block-roundtrip", b, D)
        n = 7
        X = torch.randn(2, n * D, n * D, generator=g, dtype=DTYPE)
        bi = torch.arange(n * D) // D  # block index of each scalar row
        A = (X + X.mT) * ((bi[:, None] - bi[None, :]).abs() <= b)  # symmetric, block bandwidth b
        band = block_banded_from_dense(A, D, b)
        assert band.shape == (2, b + 1, n, D, D)
        for k in range(b + 1):
            for i in range(n):
                if i >= k:
                    assert torch.equal(band[1, k, i], A[1, i * D : (i + 1) * D, (i - k) * D : (i - k + 1) * D])
                else:
                    assert torch.equal(band[1, k, i], torch.zeros(D, D, dtype=DTYPE))
        assert torch.equal(block_banded_to_dense(band), A)
        assert torch.equal(block_banded_from_dense(block_banded_to_dense(band), D, b), band)

    check_each(check, [dict(b=b, D=D) for b in BLOCK_BANDWIDTHS + (3,) for D in (1, 3)])


def test_block_helper_and_to_dense_agree():
    """The test's band builder and its independent dense builder describe one matrix."""
    def check(b):
        band, A = random_block_band((3,), 11, 2, b, make_gen("helper", b))
        assert torch.allclose(block_banded_to_dense(band), A, rtol=0, atol=1e-13)
        assert torch.allclose(A, A.mT, rtol=0, atol=0)

    check_each(check, [dict(b=b) for b in BLOCK_BANDWIDTHS])


def test_block_matvec_matches_dense():
    def check(b, D):
        n = 10
        band, A = random_block_band((3,), n, D, b, make_gen("block-mv", b, D))
        x = torch.randn(3, n, D, 4, generator=make_gen("block-mv-x", b, D), dtype=DTYPE)
        y = block_banded_matvec(band, x)
        assert y.shape == x.shape
        assert block_rel_err(y, (A @ flat(x)).reshape(x.shape)) < 1e-14
        yv = block_banded_matvec(band, x[..., 0])  # (B, n, D)
        assert yv.shape == x.shape[:-1]
        assert block_rel_err(yv[..., None], (A @ flat(x[..., :1])).reshape(*yv.shape, 1)) < 1e-14
        y0 = block_banded_matvec(band[0], x)  # unbatched band, batched x
        assert block_rel_err(y0, (A[0] @ flat(x)).reshape(x.shape)) < 1e-14

    check_each(check, [dict(b=b, D=D) for b in BLOCK_BANDWIDTHS + (3,) for D in (1, 3)])


def test_block_unused_entries_ignored(base):
    def check(b):
        n, D = 6, 2
        band, A = random_block_band((2,), n, D, b, make_gen("junk", b))
        f = torch.randn(2, n, D, 1, generator=make_gen("junk-rhs", b), dtype=DTYPE)
        junk = band.clone()
        for k in range(1, b + 1):
            junk[..., k, : min(k, n), :, :] = float("nan") if k == 1 else 1e6  # entries i < k do not exist
        chol = BlockBandedCholesky(junk)
        assert bool(chol.ok.all())
        assert block_rel_err(chol.solve(f), dense_solve(A, flat(f)).reshape(f.shape)) < RTOL
        assert torch.equal(block_banded_to_dense(junk), block_banded_to_dense(band))
        assert torch.equal(block_banded_matvec(junk, f), block_banded_matvec(band, f))

    check_each(check, [dict(b=b) for b in (1, 2, 3)])


# ---------------------------------------------------------------------- not SPD, not finite
def test_block_not_spd_raises_naming_batch_and_row(base):
    def check(b, D, n, row):
        band, _ = random_block_band((4,), n, D, b, make_gen("nspd", b, D, n))
        bad = band.clone()
        bad[2, 0, row] = -torch.eye(D, dtype=DTYPE)  # e_rowᵀ A e_row < 0
        with pytest.raises(ValueError, match=rf"not symmetric positive definite: .* batch index \(2,\), block row {row}$"):
            BlockBandedCholesky(bad)
        grid = bad.reshape(2, 2, *bad.shape[1:])  # element 2 is (1, 0) of a (2, 2) batch
        with pytest.raises(ValueError, match=rf"batch index \(1, 0\), block row {row}$"):
            BlockBandedCholesky(grid, check=True)
        one = bad[2]
        with pytest.raises(ValueError, match=rf"batch index \(\), block row {row}$"):
            BlockBandedCholesky(one)

    check_each(check, [dict(b=b, D=D, n=n, row=row) for b, D, n, row in
                       [(0, 3, 17, 5), (1, 3, 17, 5), (1, 7, 64, 40), (2, 2, 17, 9), (2, 3, 17, 0), (1, 2, 5, 4)]])


def test_block_check_false_flags_exactly_the_bad_elements(base):
    def check(b):
        n, D = 17, 3
        band, A = random_block_band((6,), n, D, b, make_gen("flags", b))
        f = torch.randn(6, n, D, 2, generator=make_gen("flags-rhs", b), dtype=DTYPE)
        bad = band.clone()
        bad[1, 0, 3] = -torch.eye(D, dtype=DTYPE)  # indefinite
        bad[4, 0, n - 1, 0, 0] = -50.0  # a negative diagonal entry in the last block row
        if b > 0:
            bad[5, 1, 8] = 1e3 * torch.ones(D, D, dtype=DTYPE)  # a coupling far larger than the diagonal
        chol = BlockBandedCholesky(bad, check=False)  # must not raise
        expected = torch.tensor([True, False, True, True, False, b == 0])
        assert torch.equal(chol.ok, expected)
        good = expected.nonzero()[:, 0]
        x = chol.solve(f)
        assert block_rel_err(x[good], dense_solve(A[good], flat(f[good])).reshape(f[good].shape)) < RTOL
        with pytest.raises(ValueError, match=r"batch index \(1,\), block row 3$"):
            BlockBandedCholesky(bad)

    check_each(check, [dict(b=b) for b in BLOCK_BANDWIDTHS])


def test_block_non_finite_input(base):
    def check(b):
        n, D = 9, 2
        band, _ = random_block_band((3,), n, D, b, make_gen("nonfinite", b))
        for k, value in ((b, float("nan")), (b, float("inf")), (0, float("inf"))):
            bad = band.clone()
            bad[1, k, 6, 1, 1] = value  # A_{6, 6-k}; k = 0: a diagonal entry (Cholesky passes +inf there)
            chol = BlockBandedCholesky(bad, check=False)
            assert torch.equal(chol.ok, torch.tensor([True, False, True])), (k, value)
            with pytest.raises(ValueError, match=r"non-finite entries at batch index \(1,\), block row 6$"):
                BlockBandedCholesky(bad)

    check_each(check, [dict(b=b) for b in BLOCK_BANDWIDTHS])


def test_block_bad_shapes_raise():
    band, _ = random_block_band((2,), 5, 3, 1, make_gen("shapes"))
    chol = BlockBandedCholesky(band)
    for bad in (torch.ones(2, 5, 3, 3, dtype=DTYPE)[0, 0], torch.ones(2, 2, 5, 3, 2, dtype=DTYPE),
                torch.ones(2, 5, 3, 3, dtype=torch.int64), torch.ones(2, 0, 3, 3, dtype=DTYPE)):
        with pytest.raises(ValueError):
            BlockBandedCholesky(bad)
    for rhs in (torch.ones(2, 4, 3, dtype=DTYPE), torch.ones(2, 5, 2, 1, dtype=DTYPE), torch.ones(5, dtype=DTYPE)):
        with pytest.raises(ValueError, match="right-hand side"):
            chol.solve(rhs)
    with pytest.raises(ValueError):
        block_banded_from_dense(torch.ones(10, 10, dtype=DTYPE), 3, 1)  # 10 is not a multiple of D
    with pytest.raises(ValueError):
        block_banded_from_dense(torch.ones(9, 9, dtype=DTYPE), 3, -1)


# ---------------------------------------------------------------------- dtype, take, device
def test_block_float32_close_to_float64(base):
    def check(b):
        n, D = 40, 7
        band, _ = random_block_band((5,), n, D, b, make_gen("f32", b), rank=D, shift=1.0)
        f = torch.randn(5, n, D, 2, generator=make_gen("f32-rhs", b), dtype=DTYPE)
        x64 = BlockBandedCholesky(band).solve(f)
        chol32 = BlockBandedCholesky(band.float())
        x32 = chol32.solve(f.float())
        assert x32.dtype == torch.float32 and bool(chol32.ok.all())
        assert block_rel_err(x32.double(), x64) < 1e-4
        mixed = chol32.solve(f)  # float32 factors, float64 right-hand side: solved in float64
        assert mixed.dtype == torch.float64 and block_rel_err(mixed, x64) < 1e-4
        assert block_banded_matvec(band.float(), x32).dtype == torch.float32

    check_each(check, [dict(b=b) for b in BLOCK_BANDWIDTHS])


def test_block_take_equals_refactoring(base):
    def check(b):
        n, D = 21, 3
        band, A = random_block_band((6,), n, D, b, make_gen("take", b))
        f = torch.randn(6, n, D, 2, generator=make_gen("take-rhs", b), dtype=DTYPE)
        bad = band.clone()
        bad[4, 0, 2] = -torch.eye(D, dtype=DTYPE)
        chol = BlockBandedCholesky(bad, check=False)
        idx = torch.tensor([5, 0, 4, 2])
        sub = chol.take(idx)
        assert torch.equal(sub.ok, torch.tensor([True, True, False, True]))
        again = BlockBandedCholesky(bad[idx], check=False)
        assert torch.equal(again.ok, sub.ok)
        keep = torch.tensor([0, 1, 3])
        x_sub = sub.solve(f[idx])
        assert block_rel_err(x_sub[keep], again.solve(f[idx])[keep]) < 1e-14
        assert block_rel_err(x_sub[keep], dense_solve(A[idx][keep], flat(f[idx][keep])).reshape(-1, n, D, 2)) < RTOL
        chol.solve(f.float())  # factors in another dtype are carried through take() as well
        assert sub.solve(f[idx].float()).dtype == torch.float64

    check_each(check, [dict(b=b) for b in BLOCK_BANDWIDTHS])


@pytest.mark.parametrize("device", DEVICES)
def test_block_device_follows_inputs(device, base):
    band, A = random_block_band((3,), 30, 7, 2, make_gen("block-dev"))
    f = torch.randn(3, 30, 7, 2, generator=make_gen("block-dev-rhs"), dtype=DTYPE)
    chol = BlockBandedCholesky(band.to(device))
    x = chol.solve(f.to(device))
    assert x.device.type == device and chol.ok.device.type == device
    assert block_rel_err(x.cpu(), dense_solve(A, flat(f)).reshape(f.shape)) < RTOL
    assert block_banded_matvec(band.to(device), x).device.type == device
    assert block_banded_to_dense(band.to(device)).device.type == device


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_block_factor_and_solve_do_not_synchronize_on_cuda(base):
    def check(b):
        band, _ = random_block_band((8,), 50, 7, b, make_gen("sync", b))
        band, f = band.cuda(), torch.randn(8, 50, 7, device="cuda", dtype=DTYPE)
        BlockBandedCholesky(band, check=False).solve(f)  # warm-up: builds and caches the layout
        torch.cuda.synchronize()
        torch.cuda.set_sync_debug_mode("error")
        try:
            chol = BlockBandedCholesky(band, check=False)
            x = chol.solve(f)
        finally:
            torch.cuda.set_sync_debug_mode("default")
        assert bool(chol.ok.all()) and torch.isfinite(x).all()

    check_each(check, [dict(b=b) for b in BLOCK_BANDWIDTHS])
