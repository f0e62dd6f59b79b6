"""Tests for tgo.demos.distribution: locally weighted conditional Gaussians of demonstrations (eqs. 3-9).

Golden values are computed with numpy (np.cov, explicit Gaussian conditioning, a numpy FK)
independently of the code under test. The robot is a small fake planar arm with analytic FK.
"""

import math

import numpy as np
import pytest
import torch

from tgo.demos.demonstrations import Demonstrations
from tgo.demos.distribution import FLOOR_METHODS, ConditionalDistribution, TrajectoryDistribution

LINKS = (1.0, 0.8, 0.6)
# body spheres: (link index, fraction along the link)
POINTS = ((0, 0.5), (0, 1.0), (1, 0.5), (1, 1.0), (2, 0.5))


class PlanarArm:
    """A planar serial arm (P = 2) with revolute joints, analytic FK and Jacobians in torch.

    Body sphere (k, a) sits at fraction a along link k; the end effector is the tip of the last link.
    """

    def __init__(self, links=LINKS, points=POINTS, name="fake_planar3"):
        self.links = tuple(float(l) for l in links)
        self.points = tuple(points)
        self.dof = len(self.links)
        self.task_dim = 2
        self.num_body_spheres = len(self.points)
        self.name = name
        self.calls = 0

    def _coeffs(self, like: torch.Tensor, link: int, frac: float) -> torch.Tensor:
        c = torch.zeros(self.dof, dtype=like.dtype, device=like.device)  # (D,)
        c[:link] = torch.tensor(self.links[:link], dtype=like.dtype)
        c[link] = frac * self.links[link]
        return c

    def _fk(self, q: torch.Tensor, coeffs: torch.Tensor):
        """q (..., D), coeffs (K, D) -> x (..., K, 2), J (..., K, 2, D)."""
        phi = torch.cumsum(q, -1)[..., None, :]  # (..., 1, D)
        cx, sx = coeffs * torch.cos(phi), coeffs * torch.sin(phi)  # (..., K, D)
        x = torch.stack([cx.sum(-1), sx.sum(-1)], -1)  # (..., K, 2)
        # d x / d q_j = sum_{k >= j} coeff_k (-sin phi_k, cos phi_k): reverse cumulative sums
        jx = -torch.flip(torch.cumsum(torch.flip(sx, [-1]), -1), [-1])
        jy = torch.flip(torch.cumsum(torch.flip(cx, [-1]), -1), [-1])
        return x, torch.stack([jx, jy], -2)  # (..., K, 2, D)

    def end_effector(self, q):
        self.calls += 1
        x, J = self._fk(q, self._coeffs(q, self.dof - 1, 1.0)[None])
        return x[..., 0, :], J[..., 0, :, :]

    def sphere_centers(self, q):
        self.calls += 1
        C = torch.stack([self._coeffs(q, k, a) for k, a in self.points])  # (U, D)
        return self._fk(q, C)


@pytest.fixture
def robot():
    return PlanarArm()


# ---------------------------------------------------------------------- numpy golden helpers
def np_fk(q: np.ndarray):
    """Independent numpy FK: q (..., 3) -> x_ee (..., 2), x_body (..., U, 2)."""

    def point(link, frac):
        pos = np.zeros(q.shape[:-1] + (2,))
        ang = np.zeros(q.shape[:-1])
        for k in range(link + 1):
            ang = ang + q[..., k]
            L = LINKS[k] * (frac if k == link else 1.0)
            pos = pos + L * np.stack([np.cos(ang), np.sin(ang)], -1)
        return pos

    return point(len(LINKS) - 1, 1.0), np.stack([point(k, a) for k, a in POINTS], -2)


def np_conditional(X: np.ndarray, C: np.ndarray, s: np.ndarray, w: np.ndarray | None, ridge: float = 0.0):
    """Gaussian conditional of a (weighted) joint fit of z = [x; s].

    X (M, P) samples, C (M, S) contexts, s (S,) test context, w (M,) unnormalised weights or None.
    """
    P = X.shape[1]
    Z = np.concatenate([X, C], 1)  # (M, P + S)
    if w is None:
        mu = Z.mean(0)
        cov = np.cov(Z.T, bias=True)
    else:
        mu = np.average(Z, axis=0, weights=w)
        cov = np.cov(Z.T, aweights=w, bias=True)
    Sxx, Sxs, Sss = cov[:P, :P], cov[:P, P:], cov[P:, P:]
    Sss = Sss + ridge * np.eye(Sss.shape[0])
    K = Sxs @ np.linalg.inv(Sss)
    return mu[:P] + K @ (s - mu[P:]), Sxx - K @ Sxs.T


def np_cond_all(q, C, s, w, ridge=0.0):
    """Conditional means/covs for EE, body spheres and q at every step (numpy loops)."""
    x_ee, x_body = np_fk(q)
    N, U = q.shape[1], x_body.shape[2]
    out = dict(mean_ee=np.zeros((N, 2)), cov_ee=np.zeros((N, 2, 2)), mean_body=np.zeros((N, U, 2)),
               cov_body=np.zeros((N, U, 2, 2)), mean_q=np.zeros((N, q.shape[2])))
    for t in range(N):
        out["mean_ee"][t], out["cov_ee"][t] = np_conditional(x_ee[:, t], C, s, w, ridge)
        out["mean_q"][t], _ = np_conditional(q[:, t], C, s, w, ridge)
        for u in range(U):
            out["mean_body"][t, u], out["cov_body"][t, u] = np_conditional(x_body[:, t, u], C, s, w, ridge)
    return out


def make_demos(M=12, N=20, S=2, seed=0):
    """q (M, N, 3) depending smoothly on contexts (M, S), plus noise."""
    rng = np.random.default_rng(seed)
    C = rng.uniform(-1.0, 1.0, size=(M, S))
    t = np.linspace(0.0, 1.0, N)[None, :, None]  # (1, N, 1)
    base = np.concatenate([0.3 + 0.5 * t, 0.4 * np.sin(np.pi * t), -0.2 + 0.3 * t], -1)  # (1, N, 3)
    A = rng.normal(scale=0.3, size=(S, 3))
    effect = (C @ A)[:, None, :] * np.sin(np.pi * t)  # (M, N, 3)
    q = base + effect + 0.05 * rng.normal(size=(M, N, 3)) * (0.2 + t)
    return q, C


def tens(a):
    return torch.as_tensor(a, dtype=torch.float64)


def npy(x):
    return x.detach().cpu().numpy()


# ---------------------------------------------------------------------- task-space samples
def test_fk_samples_match_numpy(robot):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C))
    x_ee, x_body = np_fk(q)
    assert robot.calls == 2  # one batched call each for all M*N configurations
    np.testing.assert_allclose(npy(d.x_ee), x_ee, rtol=0, atol=1e-13)
    np.testing.assert_allclose(npy(d.x_body), x_body, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(npy(d.q), q)
    assert (d.num_demos, d.num_steps, d.dof, d.task_dim, d.num_body_spheres, d.context_dim) == (12, 20, 3, 2, 5, 2)


def test_fake_robot_jacobian_matches_autograd(robot):
    q = torch.randn(4, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    _, J = robot.sphere_centers(q)
    # configurations are independent, so d(sum_b x_b)/dq_b is the Jacobian of sample b
    Jad = torch.autograd.functional.jacobian(lambda z: robot.sphere_centers(z)[0].sum(0), q)  # (U, 2, 4, 3)
    np.testing.assert_allclose(npy(J), npy(Jad.permute(2, 0, 1, 3)), atol=1e-12)
    _, Je = robot.end_effector(q)
    Jad_e = torch.autograd.functional.jacobian(lambda z: robot.end_effector(z)[0].sum(0), q)  # (2, 4, 3)
    np.testing.assert_allclose(npy(Je), npy(Jad_e.permute(1, 0, 2)), atol=1e-12)


# ---------------------------------------------------------------------- unconditioned
@pytest.mark.parametrize("with_contexts", [True, False])
def test_unconditioned_equals_sample_moments(robot, with_contexts):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C) if with_contexts else None)
    c = d.condition(None)
    x_ee, x_body = np_fk(q)
    M, N = q.shape[:2]
    assert c.batch_size == 1 and c.context is None
    np.testing.assert_allclose(npy(c.kernel_weights), np.full((1, M), 1 / M), rtol=1e-15)
    np.testing.assert_allclose(npy(c.mean_ee[0]), x_ee.mean(0), atol=1e-13)
    np.testing.assert_allclose(npy(c.mean_body[0]), x_body.mean(0), atol=1e-13)
    np.testing.assert_allclose(npy(c.mean_q[0]), q.mean(0), atol=1e-13)
    for t in range(N):
        np.testing.assert_allclose(npy(c.cov_ee_raw[0, t]), np.cov(x_ee[:, t].T, bias=True), atol=1e-13)
        for u in range(x_body.shape[2]):
            np.testing.assert_allclose(npy(c.cov_body_raw[0, t, u]), np.cov(x_body[:, t, u].T, bias=True), atol=1e-13)


def test_huge_bandwidth_gives_equal_weights(robot):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=1e12)
    c = d.condition(tens([0.3, -0.2]))
    np.testing.assert_allclose(npy(c.kernel_weights), np.full((1, 12), 1 / 12), rtol=1e-10)


# ---------------------------------------------------------------------- conditioning
@pytest.mark.parametrize("s_test", [[0.3, -0.2], [0.0, 0.0], [-0.9, 0.8]])
def test_condition_h_infinity_equals_closed_form(robot, s_test):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=1e12, context_ridge=0.0)
    c = d.condition(tens(s_test))
    g = np_cond_all(q, C, np.array(s_test), None)
    np.testing.assert_allclose(npy(c.mean_ee[0]), g["mean_ee"], atol=1e-9)
    np.testing.assert_allclose(npy(c.cov_ee_raw[0]), g["cov_ee"], atol=1e-9)
    np.testing.assert_allclose(npy(c.mean_body[0]), g["mean_body"], atol=1e-9)
    np.testing.assert_allclose(npy(c.cov_body_raw[0]), g["cov_body"], atol=1e-9)
    np.testing.assert_allclose(npy(c.mean_q[0]), g["mean_q"], atol=1e-9)
    np.testing.assert_allclose(npy(c.context[0]), s_test, rtol=0)
    # conditioning on a context matters: the conditional mean differs from the plain mean
    assert np.abs(npy(c.mean_ee[0]) - np_fk(q)[0].mean(0)).max() > 1e-3 or s_test == [0.0, 0.0]


@pytest.mark.parametrize("h", [0.3, 1.5])
def test_condition_finite_bandwidth_equals_weighted_closed_form(robot, h):
    q, C = make_demos(M=15)
    s = np.array([0.4, 0.1])
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=h, context_ridge=0.0)
    c = d.condition(tens(s))
    w = np.exp(-((C - s) ** 2).sum(1) / h)  # eq. 3
    assert w.max() / w.min() > 2.0  # the weights really differ
    np.testing.assert_allclose(npy(c.kernel_weights[0]), w / w.sum(), rtol=1e-12)
    g = np_cond_all(q, C, s, w)
    np.testing.assert_allclose(npy(c.mean_ee[0]), g["mean_ee"], atol=1e-11)
    np.testing.assert_allclose(npy(c.cov_ee_raw[0]), g["cov_ee"], atol=1e-11)
    np.testing.assert_allclose(npy(c.mean_body[0]), g["mean_body"], atol=1e-11)
    np.testing.assert_allclose(npy(c.cov_body_raw[0]), g["cov_body"], atol=1e-11)
    np.testing.assert_allclose(npy(c.mean_q[0]), g["mean_q"], atol=1e-11)


def test_context_ridge_is_relative_to_context_spread(robot):
    q, C = make_demos()
    s = np.array([0.2, 0.5])
    ridge = 0.1
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.8, context_ridge=ridge)
    c = d.condition(tens(s))
    w = np.exp(-((C - s) ** 2).sum(1) / 0.8)
    scale = np.trace(np.cov(C.T, bias=True)) / C.shape[1]
    g = np_cond_all(q, C, s, w, ridge=ridge * scale)
    np.testing.assert_allclose(npy(c.mean_ee[0]), g["mean_ee"], atol=1e-11)
    np.testing.assert_allclose(npy(c.cov_body_raw[0]), g["cov_body"], atol=1e-11)
    # the default ridge (1e-6) barely changes the result
    d0 = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.8, context_ridge=0.0)
    d1 = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.8)
    np.testing.assert_allclose(npy(d1.condition(tens(s)).mean_ee), npy(d0.condition(tens(s)).mean_ee), atol=1e-6)


@pytest.mark.parametrize("ridge", [1e-6, 0.0])
@pytest.mark.parametrize("h", [0.01, 1.0])
def test_far_context_is_finite(robot, ridge, h):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=h, context_ridge=ridge)
    direction = np.array([0.6, -0.8])
    far = C.mean(0) + 100 * math.sqrt(h) * direction  # 100 kernel widths away
    farther = C.mean(0) + 1e4 * direction
    with pytest.warns(UserWarning, match="outside the demonstrated range"):
        c = d.condition(tens(np.stack([far, farther])))
    for name in ("mean_ee", "cov_ee", "prec_ee", "mean_body", "cov_body", "var_max_ee", "var_max_body",
                 "mean_q", "kernel_weights", "cov_ee_raw", "cov_body_raw"):
        assert torch.isfinite(getattr(c, name)).all(), name
    np.testing.assert_allclose(npy(c.kernel_weights.sum(-1)), [1.0, 1.0], rtol=1e-12)
    assert torch.linalg.cholesky_ex(c.cov_ee)[1].eq(0).all()
    assert torch.linalg.cholesky_ex(c.cov_body)[1].eq(0).all()


# ---------------------------------------------------------------------- covariance floor
def floor_demos(M=6, N=15, seed=1):
    """All demos start at the same configuration (zero covariance) and then spread widely."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, N)[None, :, None]
    q = 0.2 + t * rng.normal(scale=0.5, size=(M, 1, 3)) + 0.1 * t**2 * rng.normal(size=(M, N, 3))
    return q, rng.uniform(-1, 1, size=(M, 2))


def eigenvalues_2x2(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(λ+, λ−) of symmetric 2×2 matrices (..., 2, 2) in closed form: m ± r with m = (a + c)/2,
    r = √(((a − c)/2)² + b²)."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 1, 1]
    m, r = (a + c) / 2, np.hypot((a - c) / 2, b)
    return m + r, m - r


def clip_2x2(A: np.ndarray, floor2: float) -> np.ndarray:
    """The eigenvalues of symmetric 2×2 matrices clamped from below at floor2, in closed form
    with the spectral projectors P± = ±(A − λ∓ I)/(λ+ − λ−) of Sylvester's formula (no
    eigensolver); matrices whose eigenvalues both reach floor2 are kept as they are."""
    hi, lo = eigenvalues_2x2(A)
    eye = np.eye(2)
    split = (hi - lo > 0)[..., None, None]
    gap = np.where(split, (hi - lo)[..., None, None], 1.0)
    P_hi = (A - lo[..., None, None] * eye) / gap
    P_lo = (hi[..., None, None] * eye - A) / gap
    out = np.maximum(hi, floor2)[..., None, None] * P_hi + np.maximum(lo, floor2)[..., None, None] * P_lo
    out = np.where(split, out, np.maximum(hi, floor2)[..., None, None] * eye)  # A = λI
    return np.where((lo >= floor2)[..., None, None], A, out)


@pytest.mark.parametrize("M", [2, 6])
def test_clip_floor_equals_the_closed_form_2x2_clip(robot, M):
    """floor_method="clip" on the conditional covariances equals the closed-form clip, and the
    matrices whose eigenvalues all reach cov_floor² come back bit for bit."""
    q, C = floor_demos(M=M)
    floor = 0.01
    d = TrajectoryDistribution(robot, tens(q), tens(C), cov_floor=floor, floor_method="clip")
    for c in (d.condition(None), d.condition(tens(C[0] + 0.1))):
        for raw, reg in ((npy(c.cov_ee_raw), npy(c.cov_ee)), (npy(c.cov_body_raw), npy(c.cov_body))):
            raw, reg = raw.reshape(-1, 2, 2), reg.reshape(-1, 2, 2)
            np.testing.assert_allclose(reg, clip_2x2(raw, floor**2), rtol=0, atol=1e-14)
            above = eigenvalues_2x2(raw)[1] >= floor**2
            assert (~above).any()
            np.testing.assert_array_equal(reg[above], raw[above])  # untouched
        if M == 6:
            assert (eigenvalues_2x2(npy(c.cov_body_raw))[1] >= floor**2).any()  # both cases occur
    # the first step: every demo at the same configuration -> exactly floor^2 I
    c = d.condition(None)
    np.testing.assert_allclose(npy(c.cov_ee[0, 0]), floor**2 * np.eye(2), atol=1e-15)


def test_add_floor(robot):
    q, C = floor_demos()
    floor = 0.02
    d = TrajectoryDistribution(robot, tens(q), tens(C), cov_floor=floor, floor_method="add")
    c = d.condition(tens([0.1, 0.1]))
    np.testing.assert_allclose(npy(c.cov_ee), npy(c.cov_ee_raw) + floor**2 * np.eye(2), rtol=0, atol=1e-15)
    np.testing.assert_allclose(npy(c.cov_body), npy(c.cov_body_raw) + floor**2 * np.eye(2), rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(npy(c.cov_body).reshape(-1, 2, 2)).min() >= floor**2 - 1e-12


@pytest.mark.parametrize("method", ["clip", "add"])
def test_var_max_and_precision(robot, method):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.5, floor_method=method)
    c = d.condition(tens([[0.1, 0.2], [-0.5, 0.3]]))
    cov_ee, cov_body = npy(c.cov_ee), npy(c.cov_body)
    np.testing.assert_array_equal(npy(c.var_max_ee), np.diagonal(cov_ee, axis1=-2, axis2=-1).max(-1))
    np.testing.assert_array_equal(npy(c.var_max_body), np.diagonal(cov_body, axis1=-2, axis2=-1).max(-1))
    assert c.var_max_ee.shape == (2, 20) and c.var_max_body.shape == (2, 20, 5)
    np.testing.assert_allclose(npy(c.prec_ee), np.linalg.inv(cov_ee), rtol=1e-9)
    np.testing.assert_array_equal(npy(c.prec_ee), np.swapaxes(npy(c.prec_ee), -1, -2))


# ---------------------------------------------------------------------- batching
def test_batched_equals_single_calls(robot):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.7)
    S = torch.as_tensor(np.random.default_rng(5).uniform(-1, 1, size=(4, 2)))
    batch = d.condition(S)
    singles = [d.condition(S[b]) for b in range(4)]
    shapes = dict(mean_ee=(4, 20, 2), cov_ee=(4, 20, 2, 2), prec_ee=(4, 20, 2, 2), mean_body=(4, 20, 5, 2),
                  cov_body=(4, 20, 5, 2, 2), var_max_ee=(4, 20), var_max_body=(4, 20, 5), mean_q=(4, 20, 3),
                  kernel_weights=(4, 12), cov_ee_raw=(4, 20, 2, 2), cov_body_raw=(4, 20, 5, 2, 2), context=(4, 2))
    joined = ConditionalDistribution.cat(singles)
    for name, shape in shapes.items():
        assert tuple(getattr(batch, name).shape) == shape, name
        for b in range(4):
            np.testing.assert_allclose(npy(getattr(batch, name)[b]), npy(getattr(singles[b], name)[0]),
                                       rtol=1e-12, atol=1e-14, err_msg=name)
            np.testing.assert_array_equal(npy(getattr(batch[b], name)), npy(getattr(batch, name)[b : b + 1]))
        np.testing.assert_array_equal(npy(getattr(joined, name)), npy(torch.cat([getattr(x, name) for x in singles])))
    assert len(batch) == 4 and batch.index(-1).batch_size == 1 and batch[1:3].batch_size == 2
    np.testing.assert_array_equal(npy(batch[np.int64(2)].mean_ee), npy(batch.mean_ee[2:3]))
    with pytest.raises(ValueError, match="index"):
        batch.index(4)
    with pytest.raises(ValueError, match="int or slice"):
        batch.index(1.5)
    with pytest.raises(ValueError, match="at least one"):
        ConditionalDistribution.cat([])
    with pytest.raises(ValueError, match="context"):
        ConditionalDistribution.cat([singles[0], d.condition(None)])


def test_to_dtype_and_float32_inputs(robot):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C))
    c32 = d.condition(tens([0.1, 0.1])).to(dtype=torch.float32)
    assert c32.mean_ee.dtype == torch.float32 and c32.context.dtype == torch.float32 and c32.dtype == torch.float32
    # dtype follows the inputs
    d32 = TrajectoryDistribution(robot, torch.as_tensor(q, dtype=torch.float32), torch.as_tensor(C, dtype=torch.float32))
    c = d32.condition(np.array([0.1, 0.1]))
    assert c.mean_ee.dtype == torch.float32 and c.prec_ee.dtype == torch.float32
    np.testing.assert_allclose(npy(c.mean_ee), npy(d.condition(tens([0.1, 0.1])).mean_ee), atol=1e-5)


def test_from_demonstrations_object(robot):
    q, C = make_demos()
    demos = Demonstrations(list(q), contexts=C)
    d1 = TrajectoryDistribution(robot, demos, bandwidth=0.5)
    d2 = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.5)
    s = tens([0.2, -0.3])
    np.testing.assert_array_equal(npy(d1.condition(s).cov_body), npy(d2.condition(s).cov_body))
    with pytest.raises(ValueError, match="both"):
        TrajectoryDistribution(robot, demos, contexts=tens(C))
    unequal = Demonstrations([q[0], q[1][:-3]])
    with pytest.raises(ValueError, match="resample"):
        TrajectoryDistribution(robot, unequal)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(robot):
    q, C = make_demos()
    s = tens([[0.2, -0.3], [0.5, 0.5]])
    cpu = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.5).condition(s)
    gpu = TrajectoryDistribution(robot, tens(q).cuda(), tens(C).cuda(), bandwidth=0.5).condition(s.cuda())
    assert gpu.device.type == "cuda"
    np.testing.assert_allclose(npy(gpu.cov_ee), npy(cpu.cov_ee), atol=1e-12)
    np.testing.assert_allclose(npy(gpu.to(device="cpu").mean_body), npy(cpu.mean_body), atol=1e-12)


def test_a_context_outside_the_demonstrated_range_warns(robot):
    """condition() says when it extrapolates: a context beyond the demonstrated range by more
    than a quarter of its span, in any dimension, gives one UserWarning naming the context and
    the range per dimension; contexts within it (its edges and a fifth of the span beyond them
    included) and the unconditioned distribution give none."""
    import warnings

    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=0.5)
    lo, hi = C.min(0), C.max(0)
    inside = np.stack([lo, hi, 0.5 * (lo + hi), hi + 0.2 * (hi - lo), lo - 0.2 * (hi - lo)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d.condition(tens(inside))
        d.condition(None)
    far = np.array([0.5 * (lo[0] + hi[0]), hi[1] + 0.5 * (hi[1] - lo[1])])
    with pytest.warns(UserWarning, match=r"condition: context .* lies outside the demonstrated range") as caught:
        c = d.condition(tens(np.stack([0.5 * (lo + hi), far])))
    assert len(caught) == 1
    message = str(caught[0].message)
    assert f"{far.tolist()} (problem 1)" in message
    assert f"[{lo[0]:.4g}..{hi[0]:.4g}, {lo[1]:.4g}..{hi[1]:.4g}]" in message
    assert "dimension(s) [1]" in message
    assert torch.isfinite(c.mean_ee).all()


# ---------------------------------------------------------------------- validation
def test_validation_errors(robot):
    q, C = make_demos()
    d = TrajectoryDistribution(robot, tens(q), tens(C))
    with pytest.raises(ValueError, match=r"expected context \(S,\) or \(B, S\) with S=2, got \(3,\)"):
        d.condition(tens([0.1, 0.2, 0.3]))
    with pytest.raises(ValueError, match=r"S=2, got \(2, 1\)"):
        d.condition(tens([[0.1], [0.2]]))
    with pytest.raises(ValueError, match="finite"):
        d.condition(tens([0.1, float("nan")]))
    with pytest.raises(ValueError, match="finite"):
        d.condition(tens([float("inf"), 0.0]))
    no_ctx = TrajectoryDistribution(robot, tens(q))
    with pytest.raises(ValueError, match="no contexts"):
        no_ctx.condition(tens([0.1, 0.2]))
    with pytest.raises(ValueError, match=r"expected D=3 joints for robot 'fake_planar3', got 4"):
        TrajectoryDistribution(robot, tens(np.zeros((3, 5, 4))))
    with pytest.raises(ValueError, match=r"expected D=3 joints for robot 'fake_planar3', got 2"):
        TrajectoryDistribution(robot, Demonstrations([np.zeros((5, 2)), np.ones((5, 2))]))
    with pytest.raises(ValueError, match=r"expected \(M, N, D\)"):
        TrajectoryDistribution(robot, tens(np.zeros((5, 3))))
    with pytest.raises(ValueError, match="M >= 2"):
        TrajectoryDistribution(robot, tens(q[:1]))
    with pytest.raises(ValueError, match="finite joint"):
        TrajectoryDistribution(robot, tens(np.where(q > 0.5, np.nan, q)))
    with pytest.raises(ValueError, match=r"expected \(M, S\) with M=12"):
        TrajectoryDistribution(robot, tens(q), tens(C[:5]))
    with pytest.raises(ValueError, match="contexts: expected finite"):
        TrajectoryDistribution(robot, tens(q), tens(np.full_like(C, np.inf)))
    for h in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="bandwidth > 0"):
            TrajectoryDistribution(robot, tens(q), tens(C), bandwidth=h)
    for f in (0.0, -0.01, float("nan")):
        with pytest.raises(ValueError, match="cov_floor > 0"):
            TrajectoryDistribution(robot, tens(q), tens(C), cov_floor=f)
    with pytest.raises(ValueError, match="context_ridge >= 0"):
        TrajectoryDistribution(robot, tens(q), tens(C), context_ridge=-1e-3)
    with pytest.raises(ValueError, match=r"floor_method in \('clip', 'add'\), got 'eig'"):
        TrajectoryDistribution(robot, tens(q), tens(C), floor_method="eig")
    assert FLOOR_METHODS == ("clip", "add")
    with pytest.raises(ValueError, match="expected a robot"):
        TrajectoryDistribution(object(), tens(q))
