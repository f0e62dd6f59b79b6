"""Options of the planner and of the demonstrations against values worked out by hand: the
variance-scaled obstacle margins (``margin_scale``, ``min_margin``, ``spread``), the metric of
eq. 29 with and without ``metric_normalize`` (a dense KᵀWK/dt built in numpy), and
``Demonstrations.smooth`` (scipy's Gaussian filter). Covariances come from the planar arm's
closed-form kinematics and plain numpy moments."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter1d

import tgo
from tgo.linalg.band_storage import banded_to_dense
import planar_arm

N = 14  # waypoints
FLOOR = 0.01  # cov_floor (m), added to every covariance (floor_method="add")


@pytest.fixture(scope="module")
def robot():
    return tgo.Robot.builtin("planar3")


@pytest.fixture(scope="module")
def demos():
    """Five planar3 demonstrations (5, N, 3) that share start and goal and spread in between."""
    rng = np.random.default_rng(4)
    s = np.linspace(0.0, 1.0, N)[None, :, None]
    line = np.array([0.3, 0.8, 0.6]) + np.array([1.5, -1.3, -0.2]) * s
    return line + 0.3 * np.sin(np.pi * s) * rng.normal(size=(5, 1, 3))


@pytest.fixture(scope="module")
def guide(robot, demos):
    return tgo.TrajectoryDistribution(robot, torch.as_tensor(demos), cov_floor=FLOOR, floor_method="add").condition()


def largest_variance(x: np.ndarray) -> np.ndarray:
    """σ^max² of samples x (M, ..., 2): the largest diagonal element of the biased (1/M)
    covariance with the floor added."""
    return ((x - x.mean(0)) ** 2).mean(0).max(-1) + FLOOR**2


def sigma_of(var: np.ndarray, spread: str) -> np.ndarray:
    return np.sqrt(var) if spread == "std" else var


def planner(robot, **options) -> tgo.Planner:
    return tgo.Planner(robot, tgo.PlannerConfig(method="tgo", **options))


# ---------------------------------------------------------------------- obstacle margins
@pytest.mark.parametrize("spread, margin_scale, min_margin", [("std", 0.5, 0.03), ("std", 2.0, 0.1),
                                                             ("variance", 3.0, 0.02)])
def test_variance_scaled_margins(robot, demos, guide, spread, margin_scale, min_margin):
    """tgo's obstacle margin of body sphere u at waypoint t is max(ε·σ_u^max(t), min_margin)
    (eq. 16), σ the standard deviation (``spread: std``) or the variance (``spread: variance``)."""
    scene = tgo.Scene.spheres(torch.tensor([[0.5, 0.5]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    p = planner(robot, spread=spread, margin_scale=margin_scale, min_margin=min_margin)
    obs = p.build_terms(scene, guide, guide.mean_q)[p.term_names.index("obs")]
    _, body = planar_arm.forward_kinematics(demos)  # (M, N, U, 2)
    scaled = margin_scale * sigma_of(largest_variance(body), spread)  # (N, U)
    assert (scaled < min_margin).any() and (scaled > 1.5 * min_margin).any()  # both cases occur
    assert obs.margin.shape == (1, N, robot.num_body_spheres)
    np.testing.assert_allclose(obs.margin[0].numpy(), np.maximum(scaled, min_margin), rtol=1e-12, atol=0)


def test_chomp_margin_is_the_constant_chomp_margin(robot, guide):
    scene = tgo.Scene.spheres(torch.tensor([[0.5, 0.5]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    p = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", chomp_margin=0.07, min_margin=0.01))
    assert p.build_terms(scene, guide, guide.mean_q)[p.term_names.index("obs")].margin == 0.07


# ---------------------------------------------------------------------- the metric of eq. 29
def dense_metric(sigma_ee: np.ndarray, k_w1: float, k_w2: float, floor: float) -> np.ndarray:
    """KᵀWK/dt over the interior waypoints: K the (N−1)×(N−2) first differences (the fixed
    start and goal left out), W the segments' weights, each the mean of W_tt = k_w1·exp(−k_w2·σ(t))
    (floored at k_w1·floor) at the segment's two ends."""
    n = len(sigma_ee)
    w_point = np.maximum(k_w1 * np.exp(-k_w2 * sigma_ee), k_w1 * floor)
    w_segment = 0.5 * (w_point[1:] + w_point[:-1])  # (N-1,)
    K = np.zeros((n - 1, n - 2))
    K[np.arange(n - 2), np.arange(n - 2)] = 1.0  # segment j ends at interior waypoint j
    K[np.arange(1, n - 1), np.arange(n - 2)] = -1.0  # and starts at interior waypoint j - 1
    return K.T @ np.diag(w_segment) @ K * (n - 1)


@pytest.mark.parametrize("spread", ["std", "variance"])
@pytest.mark.parametrize("normalize", [True, False])
def test_metric_against_a_dense_kwk(robot, demos, guide, spread, normalize):
    """M = KᵀWK/dt with W of eq. 29 from the end effector's σ_e^max (divided by its largest
    value over the trajectory with ``metric_normalize``), as the planner's band and as the
    operator its factor inverts."""
    k_w1, k_w2, floor = 2.0, 3.0, 0.2
    p = planner(robot, spread=spread, k_w1=k_w1, k_w2=k_w2, metric_normalize=normalize, metric_floor=floor)
    ee, _ = planar_arm.forward_kinematics(demos)
    s = sigma_of(largest_variance(ee), spread)  # (N,)
    if normalize:
        s = s / s.max()
    M = dense_metric(s, k_w1, k_w2, floor)
    band = p.metric_band(guide, 1, N, guide.mean_q)
    np.testing.assert_allclose(banded_to_dense(band)[0].numpy(), M, rtol=1e-12, atol=0)
    e = np.random.default_rng(0).normal(size=(N - 2, 3))
    x = p.metric(guide, 1, N, guide.mean_q).solve(torch.as_tensor(e)[None])[0].numpy()
    np.testing.assert_allclose(x, np.linalg.solve(M, e), rtol=1e-10, atol=0)


def test_metric_normalize_changes_the_metric(robot, guide):
    """Unnormalized, the small σ_e (metres) leaves W near k_w1 everywhere; normalized, W spans
    [k_w1·e^(−k_w2), k_w1]: the two metrics differ where the demonstrations spread."""
    bands = {flag: banded_to_dense(planner(robot, metric_normalize=flag).metric_band(guide, 1, N, guide.mean_q))[0]
             for flag in (True, False)}
    diag = {flag: torch.diagonal(b) for flag, b in bands.items()}
    assert (diag[True] < 0.5 * diag[False]).any() and torch.all(diag[True] <= diag[False])


# ---------------------------------------------------------------------- Demonstrations.smooth
def odd_extension_filter(x: np.ndarray, sigma: float) -> np.ndarray:
    """A Gaussian filter (scipy, truncated at ⌈4σ⌉ samples) of x (T, D) extended oddly about both
    end points. With ℓ the straight line through the end points and y = x − ℓ (zero at both
    ends), the odd extension is ℓ continued plus the antisymmetric extension of y, which is
    twice y padded with zeros minus y mirrored; a Gaussian keeps a line."""
    s = np.linspace(0.0, 1.0, len(x))[:, None]
    line = x[0] + (x[-1] - x[0]) * s
    y = x - line
    radius = math.ceil(4 * sigma)

    def filt(mode):
        return gaussian_filter1d(y, sigma, axis=0, mode=mode, radius=radius)

    return line + 2 * filt("constant") - filt("mirror")


@pytest.mark.parametrize("sigma", [0.7, 2.0, 3.3])
def test_smooth_is_a_gaussian_filter_of_the_odd_extension(sigma):
    rng = np.random.default_rng(2)
    trajs = []
    for T in (40, 61):
        t = np.linspace(0.0, 1.0, T)[:, None]
        steps = np.repeat(rng.normal(size=(T // 3 + 1, 3)), 3, axis=0)[:T]  # DTW-like repeated samples
        trajs.append(np.sin(3 * t + np.arange(3)) + 0.1 * steps)
    smoothed = tgo.Demonstrations(trajs).smooth(sigma).trajectories
    for x, got in zip(trajs, smoothed):
        np.testing.assert_allclose(got, odd_extension_filter(x, sigma), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[[0, -1]], x[[0, -1]], rtol=0, atol=1e-12)  # end points kept
        radius = math.ceil(4 * sigma)  # away from the ends the extension does not enter
        inner = slice(radius, len(x) - radius)
        np.testing.assert_allclose(got[inner], gaussian_filter1d(x, sigma, axis=0, radius=radius)[inner], rtol=0, atol=1e-12)
        assert np.abs(got - x).max() > 1e-2


def test_smooth_keeps_a_straight_line_and_zero_sigma_copies():
    line = np.linspace([0.0, 1.0], [2.0, -1.0], 25)
    demos = tgo.Demonstrations([line, line[:-5]])
    for x, got in zip(demos.trajectories, demos.smooth(1.5).trajectories):
        np.testing.assert_allclose(got, x, rtol=0, atol=1e-13)
    copy = demos.smooth(0).trajectories
    assert all(np.array_equal(a, b) and a is not b for a, b in zip(copy, demos.trajectories))
