"""Property-based tests (hypothesis): the banded solvers are backward stable, and signed
distances, DTW and conditioning hold their defining properties, on randomly drawn inputs, not
only on hand-picked cases."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import tgo
import tgo.linalg.block_banded
from tgo.linalg.banded import BandedCholesky
from tgo.linalg.block_banded import BlockBandedCholesky
from tgo.linalg.band_storage import banded_from_dense, banded_to_dense, block_banded_from_dense, block_banded_to_dense

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True, database=None)  # writes nothing


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


# Cholesky is backward stable: the computed x solves a nearby system, whatever cond(A) is, so
# the normwise backward error ‖Ax − b‖ / (‖A‖‖x‖ + ‖b‖) (per right-hand side) stays a few
# machine epsilons (about 2e-16 in float64) however badly A is scaled or conditioned.
BACKWARD_ERROR = 1e-14


def _backward_error(A: torch.Tensor, x: torch.Tensor, b: torch.Tensor) -> float:
    """Largest normwise backward error over the batch and columns: A (B, n, n), x, b (B, n, R)."""
    r = A @ x - b
    norm_A = torch.linalg.matrix_norm(A, 2)[:, None]  # (B, 1)
    return (r.norm(dim=-2) / (norm_A * x.norm(dim=-2) + b.norm(dim=-2))).max().item()


@SETTINGS
@given(n=st.integers(1, 90), p=st.integers(0, 3), B=st.integers(1, 3), R=st.integers(1, 3), seed=st.integers(0, 10**6),
       spread=st.floats(0.0, 3.0))
def test_banded_solve_is_backward_stable(n, p, B, R, seed, spread):
    """SPD banded A = LLᵀ + εI with random L of bandwidth p and rows scaled over 10^±spread
    (condition numbers up to ~1e12): the scan solve and the sequential one are backward stable."""
    g = torch.Generator().manual_seed(seed)
    L = torch.randn(B, n, n, generator=g, dtype=torch.float64) * 10 ** (spread * (2 * torch.rand(B, n, 1, generator=g, dtype=torch.float64) - 1))
    L = torch.tril(torch.triu(L, -p))  # lower, bandwidth p
    A = L @ L.transpose(-1, -2) + 1e-3 * torch.eye(n, dtype=torch.float64)
    A = torch.tril(torch.triu(A, -p), p)  # exactly banded (LLᵀ of a banded L has bandwidth p)
    A = 0.5 * (A + A.transpose(-1, -2))  # exactly symmetric (the product is, up to round-off)
    b = torch.randn(B, n, R, generator=g, dtype=torch.float64)
    chol = BandedCholesky(banded_from_dense(A, p))
    assert _backward_error(A, chol.solve(b), b) < BACKWARD_ERROR
    assert _backward_error(A, chol.solve_sequential(b), b) < BACKWARD_ERROR
    assert torch.equal(banded_to_dense(banded_from_dense(A, p)), A)


@SETTINGS
@given(n=st.integers(1, 40), D=st.integers(1, 5), b=st.integers(0, 3), B=st.integers(1, 3), R=st.integers(1, 2),
       seed=st.integers(0, 10**6), cyclic=st.booleans(), spread=st.floats(0.0, 3.0))
def test_block_banded_solve_is_backward_stable(n, D, b, B, R, seed, cyclic, spread):
    """SPD block-banded A = LLᵀ + εI with random block-lower L of block bandwidth b and rows
    scaled over 10^±spread, solved by cyclic reduction all the way (``cyclic``) or down to the
    library's dense base: backward stable either way."""
    g = torch.Generator().manual_seed(seed)
    N = n * D
    blk = torch.arange(N) // D  # block index of each scalar row
    lower = (blk[:, None] >= blk[None, :]) & (blk[:, None] - blk[None, :] <= b)  # block-lower, block bandwidth b
    scale = 10 ** (spread * (2 * torch.rand(B, N, 1, generator=g, dtype=torch.float64) - 1))
    L = torch.randn(B, N, N, generator=g, dtype=torch.float64) * scale * lower
    A = L @ L.transpose(-1, -2) + 1e-3 * torch.eye(N, dtype=torch.float64)
    A = A * ((blk[:, None] - blk[None, :]).abs() <= b)  # exactly block banded (it is, up to round-off)
    A = 0.5 * (A + A.transpose(-1, -2))  # exactly symmetric
    f = torch.randn(B, n, D, R, generator=g, dtype=torch.float64)
    band = block_banded_from_dense(A, D, b)
    saved = tgo.linalg.block_banded.DENSE_BASE_WORK
    tgo.linalg.block_banded.DENSE_BASE_WORK = 0 if cyclic else saved
    try:
        x = BlockBandedCholesky(band).solve(f)
    finally:
        tgo.linalg.block_banded.DENSE_BASE_WORK = saved
    assert _backward_error(A, x.reshape(B, N, R), f.reshape(B, N, R)) < BACKWARD_ERROR
    assert torch.equal(block_banded_to_dense(band), A)


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _scene(kind: str, rng, K: int) -> tgo.Scene:
    c = torch.as_tensor(rng.uniform(-1, 1, (K, 3)))
    if kind == "sphere":
        return tgo.Scene.spheres(c, torch.as_tensor(rng.uniform(0.05, 0.4, K)))
    if kind == "box":
        R = torch.as_tensor(np.stack([_random_rotation(rng) for _ in range(K)]))
        return tgo.Scene.boxes(c, torch.as_tensor(rng.uniform(0.05, 0.4, (K, 3))), R)
    axes = torch.as_tensor(np.stack([_random_rotation(rng)[:, 2] for _ in range(K)]))
    return tgo.Scene.cylinders(c, torch.as_tensor(rng.uniform(0.05, 0.3, K)), torch.as_tensor(rng.uniform(0.05, 0.4, K)), axes)


@SETTINGS
@given(kind=st.sampled_from(["sphere", "box", "cylinder"]), K=st.integers(1, 12), seed=st.integers(0, 10**6))
def test_signed_distance_projects_onto_the_surface(kind, K, seed):
    """For an exact SDF d with unit gradient g, x − d(x)·g(x) is the nearest surface point: its
    distance is 0, and d is 1-Lipschitz. Checked on random scenes of spheres, oriented boxes and
    cylinders, at random points in and around them."""
    rng = _rng(seed)
    scene = _scene(kind, rng, K)
    x = torch.as_tensor(rng.uniform(-1.6, 1.6, (1, 400, 3)))
    d, g = scene.signed_distance(x)
    assert torch.allclose(g.norm(dim=-1), torch.ones_like(d), atol=1e-9)
    on = x - d[..., None] * g
    d_on, _ = scene.signed_distance(on)
    assert d_on.abs().max() < 1e-9
    y = x + torch.as_tensor(rng.normal(0, 0.05, x.shape))
    dy, _ = scene.signed_distance(y)
    assert ((dy - d).abs() <= (y - x).norm(dim=-1) + 1e-12).all()


@SETTINGS
@given(kind=st.sampled_from(["sphere", "box", "cylinder"]), seed=st.integers(0, 10**6))
def test_signed_distance_sign_matches_membership(kind, seed):
    """d < 0 exactly for the points inside some primitive (membership tested directly)."""
    rng = _rng(seed)
    scene = _scene(kind, rng, 3)
    x = torch.as_tensor(rng.uniform(-1.5, 1.5, (1, 500, 3)))
    d, _ = scene.signed_distance(x)
    p = scene.primitives[kind]
    xs = x[0, :, None, :]  # (Q, 1, 3)
    if kind == "sphere":
        inside = ((xs - p["centers"][0]).norm(dim=-1) < p["radii"][0]).any(-1)
    elif kind == "box":
        local = torch.einsum("qkp,kpr->qkr", xs - p["centers"][0], p["rotations"][0])
        inside = (local.abs() < p["half_sizes"][0]).all(-1).any(-1)
    else:
        v = xs - p["centers"][0]
        a = (v * p["axes"][0]).sum(-1)
        rho = (v - a[..., None] * p["axes"][0]).norm(dim=-1)
        inside = ((rho < p["radii"][0]) & (a.abs() < p["half_lengths"][0])).any(-1)
    clear = d[0].abs() > 1e-9
    assert torch.equal((d[0] < 0)[clear], inside[clear])


@SETTINGS
@given(M=st.integers(2, 5), T=st.integers(8, 40), D=st.integers(1, 4), seed=st.integers(0, 10**6))
def test_dtw_undoes_sample_repetitions(M, T, D, seed):
    """Demos that are the reference with samples repeated (a pure time warp, reference.length
    samples kept in order) align back to the reference exactly."""
    rng = _rng(seed)
    t = np.linspace(0, 1, T)[:, None]
    ref = np.sin(2 * np.pi * t * (1 + np.arange(D))) + t  # strictly distinct consecutive samples
    demos = [ref]
    for _ in range(M - 1):
        reps = rng.integers(1, 4, T)  # every sample kept 1-3 times
        demos.append(np.repeat(ref, reps, axis=0))
    aligned = tgo.Demonstrations(demos).align(reference=0)
    for traj in aligned.as_tensor(torch.float64):
        np.testing.assert_allclose(traj.numpy(), ref, atol=1e-12)


@SETTINGS
@given(M=st.integers(3, 8), S=st.integers(1, 2), seed=st.integers(0, 10**6), shift=st.floats(-5, 5))
def test_conditioning_is_translation_invariant_in_context(M, S, seed, shift):
    """With a global kernel (h → ∞) the conditional is the Gaussian conditional of the joint fit,
    which only depends on context differences: shifting every context and the query by the same
    vector leaves it unchanged."""
    rng = _rng(seed)
    robot = tgo.Robot.builtin("planar3")
    N = 12
    s = np.linspace(0, 1, N)[None, :, None]
    base = np.array([0.3, 0.8, 0.6]) + np.array([1.5, -1.3, -0.2]) * s
    ctx = rng.normal(size=(M, S))
    demos = torch.as_tensor(base + 0.1 * ctx[:, :1, None] * np.sin(np.pi * s) + 0.02 * rng.normal(size=(M, 1, 3)) * s)
    query = rng.normal(size=(2, S))
    a = tgo.TrajectoryDistribution(robot, demos, torch.as_tensor(ctx), bandwidth=1e12).condition(torch.as_tensor(query))
    b = tgo.TrajectoryDistribution(robot, demos, torch.as_tensor(ctx + shift), bandwidth=1e12).condition(torch.as_tensor(query + shift))
    assert torch.allclose(a.mean_ee, b.mean_ee, atol=1e-8)
    assert torch.allclose(a.cov_ee, b.cov_ee, atol=1e-8)
