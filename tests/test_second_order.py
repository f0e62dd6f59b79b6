"""The second-order (LM) step: every term's curvature against autograd, the block-banded solve
on the planner's own systems, a status for every plan, user-defined terms and config checks."""

from __future__ import annotations

import math

import pytest
import torch

import tgo
from tgo.linalg.block_banded import BlockBandedCholesky
from tgo.linalg.band_storage import block_banded_to_dense
from tgo.optim.cost_term import CostTerm, TermEvaluation, TrajectoryKinematics
from tgo.optim.costs import local_collision_cost
from tgo.optim.plan_result import PlanStatus
from tgo.optim.metric import metric_weights
from tgo.core.trajectory import upsample
from common import PLANAR_WEIGHTS, generator, obstacle_on_mean, planar_guide, smooth_trajectory

DT = torch.float64


@pytest.fixture(scope="module")
def setup():
    return planar_guide()


@pytest.fixture(scope="module")
def panda():
    return tgo.Robot.builtin("panda")


def interior_dense(band: torch.Tensor) -> torch.Tensor:
    """A waypoint band (B, b+1, N, D, D) over the interior waypoints, as a dense matrix."""
    return block_banded_to_dense(band[:, :, 1:-1])


def with_interior(traj: torch.Tensor, b: int, x: torch.Tensor) -> torch.Tensor:
    """Problem b of ``traj`` (1, N, D) with its interior waypoints replaced by the flat x."""
    t = traj[b : b + 1]
    return torch.cat([t[:, :1], x.reshape(1, t.shape[1] - 2, t.shape[2]), t[:, -1:]], 1)


def autograd_hessian(fn, traj: torch.Tensor) -> torch.Tensor:
    """Dense Hessian (B, nD, nD) of fn(traj).sum() over the interior waypoints of each problem."""
    return torch.stack([torch.autograd.functional.hessian(lambda x, b=b: fn(with_interior(traj, b, x)).sum(),
                                                          traj[b, 1:-1].reshape(-1)) for b in range(traj.shape[0])])


def autograd_gauss_newton(residual, traj: torch.Tensor) -> torch.Tensor:
    """JᵀJ (B, nD, nD) of a residual function (traj, b) -> (1, ...) over the interior waypoints."""
    out = []
    for b in range(traj.shape[0]):
        J = torch.autograd.functional.jacobian(lambda x, b=b: residual(with_interior(traj, b, x), b).reshape(-1),
                                               traj[b, 1:-1].reshape(-1))
        out.append(J.T @ J)
    return torch.stack(out)


def rel(a, b):
    return float((a - b).norm() / b.norm())


def assert_psd(H: torch.Tensor):
    w = torch.linalg.eigvalsh(H)
    assert (w >= -1e-10 * w.abs().max()).all(), float(w.min())


# ---------------------------------------------------------------------------- curvatures
def test_smoothness_curvature_is_its_exact_hessian():
    traj = smooth_trajectory(14, 2) + 0.05 * torch.randn(2, 14, 3, generator=generator(), dtype=DT)
    cost = tgo.SmoothnessCost()
    H = interior_dense(cost.curvature(traj).expand(2, -1, -1, -1, -1))
    assert rel(H, autograd_hessian(cost, traj)) < 1e-12


def test_demonstration_curvature_is_the_gauss_newton_of_its_residual(setup):
    """JᵀΣ⁻¹J·dt per waypoint = JᵀJ of the residual r = Lᵀ(x_e − μ)·√dt (Σ⁻¹ = LLᵀ), by autograd."""
    robot, _ = setup
    gen = generator(3)
    traj = smooth_trajectory(12, 2)
    x, _ = robot.end_effector(traj)
    mean = x + 0.05 * torch.randn(x.shape, generator=gen, dtype=DT)
    A = torch.randn(2, 12, 2, 2, generator=gen, dtype=DT)
    prec = A @ A.mT + 0.5 * torch.eye(2, dtype=DT)
    cost = tgo.DemonstrationCost(robot, mean, prec)
    L = torch.linalg.cholesky(prec)
    dt = 1.0 / 11

    def residual(t, b):
        xe, _ = robot.end_effector(t)
        return ((L[b : b + 1].mT @ (xe - mean[b : b + 1])[..., None]).squeeze(-1) * math.sqrt(dt))

    H = interior_dense(cost.curvature(traj))
    ref = autograd_gauss_newton(residual, traj)
    assert rel(H, ref) < 1e-10
    assert_psd(H)
    # and ½‖r‖² is the cost itself, so this is the Gauss–Newton curvature of this very term
    r = torch.stack([residual(traj[b : b + 1], b).pow(2).sum() / 2 for b in range(2)])
    torch.testing.assert_close(r, cost(traj), rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", ["planar3", "panda"])
@pytest.mark.parametrize("subsamples", [1, 3])
def test_obstacle_curvature_is_the_gauss_newton_of_its_residual(setup, panda, name, subsamples):
    """½h·Σ‖ẋ‖·c(d) = ½Σr² with r = √(h·‖ẋ‖·c(d)) and the speed held fixed: the term's
    curvature is JᵀJ of that residual, by autograd (points in penetration, in the margin and
    beyond it all occur)."""
    robot = setup[0] if name == "planar3" else panda
    g = generator(5)
    B, N = 2, 9
    lo, hi = robot.lower, robot.upper
    a = lo + (hi - lo) * (0.35 + 0.3 * torch.rand(B, 1, robot.dof, generator=g, dtype=DT))
    b = lo + (hi - lo) * (0.35 + 0.3 * torch.rand(B, 1, robot.dof, generator=g, dtype=DT))
    s = torch.linspace(0, 1, N, dtype=DT)[None, :, None]
    traj = a + (b - a) * s
    pos = robot.kinematic_state(traj).positions
    centres = pos[:, N // 2, 1 + robot.num_body_spheres // 2][:, None] + 0.02
    scene = tgo.Scene.spheres(centres, torch.full((B, 1), 0.1, dtype=DT))
    m = 0.06
    cost = tgo.ObstacleCost(robot, scene, margin=m, subsamples=subsamples)
    tk = TrajectoryKinematics.compute(robot, traj, subsamples)
    h = tk.dt / subsamples

    def speed_of(t):
        x = robot.kinematic_state(upsample(t, subsamples)).positions[:, :, 1:]
        v = torch.cat([(x[:, 1:2] - x[:, :1]) / h, (x[:, 2:] - x[:, :-2]) / (2 * h), (x[:, -1:] - x[:, -2:-1]) / h], 1)
        return torch.hypot(v.norm(dim=-1), torch.tensor(1e-6, dtype=DT))

    speed = speed_of(traj).detach()

    def residual(t, bb):
        x = robot.kinematic_state(upsample(t, subsamples)).positions[:, :, 1:]
        d = scene.take(torch.tensor([bb])).signed_distance(x)[0] - robot.radii(x)
        c, _ = local_collision_cost(d, torch.tensor(m, dtype=DT))
        inside = c > 0
        safe = torch.where(inside, h * speed[bb : bb + 1] * c, torch.ones_like(c))
        return torch.where(inside, safe.sqrt(), torch.zeros_like(c))

    d = scene.signed_distance(tk.body)[0] - robot.radii(tk.body)
    assert (d < 0).any() and ((d > 0) & (d < m)).any() and (d > m).any()
    H = interior_dense(cost.curvature(traj))
    ref = autograd_gauss_newton(residual, traj)
    assert ref.norm() > 0
    assert rel(H, ref) < 1e-10
    assert_psd(H)


def test_manipulability_has_no_curvature(setup):
    robot, _ = setup
    assert tgo.ManipulabilityCost(robot).curvature(smooth_trajectory(8)) is None


# ---------------------------------------------------------------------------- the LM system
@pytest.mark.parametrize("name,B,N", [("panda", 256, 12), ("panda", 2, 128), ("planar3", 2, 512)])
def test_block_banded_solve_of_the_planner_systems_equals_dense(setup, panda, name, B, N):
    """(H + μM)δ = −g as the LM step builds it (obstacles, a demonstration-like term, sub-samples
    4, so the band is block tridiagonal), on the Panda (D = 7) and the planar arm (D = 3),
    against a dense solve."""
    robot = panda if name == "panda" else setup[0]
    D = robot.dof
    g = generator(B + N)
    lo, hi = robot.lower, robot.upper
    a = lo + (hi - lo) * (0.3 + 0.4 * torch.rand(B, 1, D, generator=g, dtype=DT))
    b = lo + (hi - lo) * (0.3 + 0.4 * torch.rand(B, 1, D, generator=g, dtype=DT))
    s = torch.linspace(0, 1, N, dtype=DT)[None, :, None]
    traj = a + (b - a) * s + 0.1 * torch.sin(math.pi * s) * torch.randn(B, 1, D, generator=g, dtype=DT)
    pos = robot.kinematic_state(traj).positions
    scene = tgo.Scene.spheres(pos[:, N // 3, 10][:, None] + 0.03, torch.full((B, 1), 0.08, dtype=DT))
    P = robot.task_dim
    track = tgo.DemonstrationCost(robot, pos[:, :, 0] + 0.02, torch.eye(P, dtype=DT).expand(B, N, P, P) * 100.0)
    track.name = "track"  # a demonstration-like term added to CHOMP as a user term
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", weights=[1.0, 1000.0, 0.0, 0.0]), terms=[track])
    lam = planner.term_weights(None, B, traj)
    terms = planner.build_terms(scene, None, traj, lam)
    ev = planner.evaluate(traj, terms, lam, order=2)
    band = planner.metric_band(None, B, N, traj)
    mu = torch.rand(B, generator=g, dtype=DT) * 2
    eye = torch.eye(D, dtype=DT)
    A = ev.curvature[:, :, 1:-1] + (mu[:, None, None] * band)[..., None, None] * eye
    rhs = -ev.gradient[:, 1:-1]
    x = BlockBandedCholesky(A).solve(rhs)
    dense = block_banded_to_dense(A)
    # dense torch.linalg.solve one problem at a time: torch 2.13's MKL batched LU fails (DLASWP
    # errors, then hangs) on these sizes once torch.set_num_threads(2) has been called
    ref = torch.stack([torch.linalg.solve(dense[b], rhs[b].reshape(-1, 1)) for b in range(B)]).reshape(rhs.shape)
    assert rel(x, ref) < 1e-10
    # the curvature's off-diagonal blocks are there (sub-samples couple neighbouring waypoints)
    assert ev.curvature.shape[1] == 2 and ev.curvature[:, 1].abs().max() > 0


# ---------------------------------------------------------------------------- plans and statuses
def test_lm_and_covariant_reach_the_same_plan(setup):
    """Both steps minimize the same cost: from the same start both converge, to costs within
    1e-4 of each other (the precision of the covariant step's criterion), the LM step in far
    fewer iterations."""
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.25)
    res = {s: tgo.Planner(robot, tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS, step=s, iterations=3000))
           .plan(guide.mean_q, scene, guide) for s in ("lm", "covariant")}
    assert res["lm"].status_names == ["converged"] and res["covariant"].status_names == ["converged"]
    c_lm, c_cov = float(res["lm"].cost[0, -1]), float(res["covariant"].cost[0, -1])
    assert c_lm <= c_cov <= (1 + 1e-4) * c_lm
    assert (res["lm"].trajectory - res["covariant"].trajectory).abs().max() < 0.02
    assert 5 * int(res["lm"].iterations[0]) < int(res["covariant"].iterations[0])


class WrongSign(CostTerm):
    """A cost whose reported gradient points the wrong way (a broken user term): no step along
    it lowers the cost, so every plan with it must stall, never converge."""

    name = "wrong"
    needs_kinematics = False

    def evaluate(self, tk, order=1):
        t = tk.traj
        out = TermEvaluation(0.5 * (t[:, 1:-1] - 0.3).pow(2).sum((1, 2)))
        if order >= 1:
            g = torch.zeros_like(t)
            g[:, 1:-1] = -(t[:, 1:-1] - 0.3)
            out.joint_gradient = g
        return out


@pytest.mark.parametrize("step", ["lm", "covariant"])
def test_every_status_is_reached(setup, step):
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.25)
    cfg = dict(method="tgo", weights=PLANAR_WEIGHTS, step=step)
    converged = tgo.Planner(robot, tgo.PlannerConfig(**cfg, iterations=3000)).plan(guide.mean_q, scene, guide)
    assert converged.status_names == ["converged"] and bool(converged.converged[0])
    capped = tgo.Planner(robot, tgo.PlannerConfig(**cfg, iterations=3)).plan(guide.mean_q, scene, guide)
    assert capped.status_names == ["max_iterations"] and int(capped.iterations[0]) == 3 and not capped.converged[0]
    stalled = tgo.Planner(robot, tgo.PlannerConfig(**cfg), terms=[WrongSign(weight=50.0)]).plan(guide.mean_q, scene, guide)
    assert stalled.status_names == ["stalled"] and not stalled.converged[0] and not stalled.backed_off[0]
    assert int(stalled.evaluations[0]) > int(stalled.iterations[0])
    assert PlanStatus.BACKED_OFF.name.lower() == "backed_off"  # reached in tests/test_safety.py


def test_initial_is_what_was_optimized_from(setup):
    """``result.initial`` is the given start with the joint-limit correction applied."""
    robot, guide = setup
    init = guide.mean_q.clone()
    init[0, 20:25, 1] = robot.upper[1] + 0.3  # outside the limits
    res = tgo.Planner(robot, tgo.PlannerConfig(method="tgo", iterations=0)).plan(init, obstacle_on_mean(guide, 0.5), guide)
    assert robot.within_limits(res.initial).all() and not robot.within_limits(init).all()
    assert torch.equal(res.initial, res.trajectory)
    assert torch.equal(res.initial[:, 0], init[:, 0]) and torch.equal(res.initial[:, -1], init[:, -1])


def test_float32_plans_end_to_end(setup):
    """float32 all the way (guide, trajectory, metric, solve): a finite, converged,
    collision-free plan close to the float64 one."""
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.5)
    cfg = tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS)
    ref = tgo.Planner(robot, cfg).plan(guide.mean_q, scene, guide)
    g32 = guide.to(dtype=torch.float32)
    res = tgo.Planner(robot, cfg).plan(guide.mean_q.float(), scene.to(dtype=torch.float32), g32)
    assert res.trajectory.dtype == torch.float32 and torch.isfinite(res.trajectory).all()
    assert res.status_names == ["converged"] and bool(res.collision_free[0])
    assert (res.trajectory.double() - ref.trajectory).abs().max() < 5e-3
    assert abs(float(res.cost[0, -1]) - float(ref.cost[0, -1])) < 1e-3 * float(ref.cost[0, -1])


def test_metric_weights_do_not_underflow_in_float32():
    sigma = torch.zeros(1, 5, dtype=torch.float32)
    w = metric_weights(sigma, 1.0, 3.0)
    assert torch.isfinite(w).all() and torch.equal(w, torch.ones_like(w))


def test_tgo_needs_a_guide(setup):
    robot, guide = setup
    with pytest.raises(ValueError, match="method 'tgo' plans with the demonstrations' distribution"):
        tgo.Planner(robot, tgo.PlannerConfig(method="tgo")).plan(guide.mean_q, obstacle_on_mean(guide, 0.5))


@pytest.mark.parametrize("field,value", [("iterations", 2.5), ("iterations", True), ("subsamples", "4"),
                                         ("max_backtracks", 0), ("iterations", -1), ("damping", 0.0),
                                         ("accept_ratio", 1.0), ("gradient_tolerance", -1.0)])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=rf"planner config: expected (.* )?{field}\b"):
        tgo.PlannerConfig(**{field: value})


def test_config_accepts_integral_floats():
    assert tgo.PlannerConfig(iterations=20.0).iterations == 20 and isinstance(tgo.PlannerConfig(iterations=20.0).iterations, int)


# ---------------------------------------------------------------------------- a user's own term
class ViaPoint(CostTerm):
    """½‖x_e(t_i) − target‖² at waypoint ``index`` (the README's example term)."""

    name = "via"
    batched = ("target",)

    def __init__(self, robot, target, index, weight=100.0, curvature="gauss-newton"):
        super().__init__(robot, subsamples=1, weight=weight)
        self.target, self.index, self.kind = target, index, curvature

    def evaluate(self, tk, order=1):
        err = tk.ee[:, self.index] - self.target
        out = TermEvaluation(0.5 * err.pow(2).sum(-1))
        if order >= 1:
            pg = tk.point_zeros()
            pg[:, self.index * tk.subsamples, 0] = err
            out.point_gradient = pg
        if order >= 2:
            J = tk.waypoint_jacobian(0)[:, self.index]
            H = J.mT @ J
            if self.kind == "negative":
                H = -H
            elif self.kind == "asymmetric":
                H = H + torch.triu(torch.ones_like(H), 1)
            out.curvature = tk.block_diagonal_at(self.index, H)
        return out


def test_user_term_gradient_and_curvature_against_autograd(setup):
    robot, guide = setup
    traj = smooth_trajectory(20, 2)
    target = robot.end_effector(traj)[0][:, 7] + torch.tensor([[0.05, -0.02], [0.0, 0.04]], dtype=DT)
    via = ViaPoint(robot, target, 7)
    q = traj.clone().requires_grad_(True)
    (ref,) = torch.autograd.grad(via(q).sum(), q)
    g = via.grad(traj)
    assert rel(g[:, 1:-1], ref[:, 1:-1]) < 1e-12

    def residual(t, b):
        return robot.end_effector(t)[0][:, 7] - target[b : b + 1]

    assert rel(interior_dense(via.curvature(traj)), autograd_gauss_newton(residual, traj)) < 1e-12


def test_user_term_plugs_in(setup):
    """A via point pulls the plan towards it; its cost history is reported under its name; its
    weight comes from the term, or from a (B, T) weight tensor."""
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.5)
    target = guide.mean_ee[:, 15] + torch.tensor([0.0, 0.12], dtype=DT)
    cfg = tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS)
    plain = tgo.Planner(robot, cfg).plan(guide.mean_q, scene, guide)
    planner = tgo.Planner(robot, cfg, terms=[ViaPoint(robot, target, 15, weight=100.0)])
    assert planner.term_names == ("smooth", "obs", "demo", "man", "via")
    res = planner.plan(guide.mean_q, scene, guide)
    gap = lambda r: float((robot.end_effector(r.trajectory)[0][0, 15] - target[0]).norm())
    assert res.status_names == ["converged"] and gap(res) < 0.5 * gap(plain)
    assert set(res.term_costs) == set(planner.term_names) and res.term_costs["via"].shape == res.cost.shape
    w = torch.tensor([[*PLANAR_WEIGHTS.as_tensor(target).tolist(), 0.0]], dtype=DT)
    off = planner.plan(guide.mean_q, scene, guide, weights=w)  # via weight 0: the plain plan
    assert (off.trajectory - plain.trajectory).abs().max() < 1e-12


class BadShape(CostTerm):
    name = "bad_shape"
    needs_kinematics = False

    def evaluate(self, tk, order=1):
        return TermEvaluation(tk.traj.new_zeros(tk.traj.shape[0], 2))


class NonFinite(CostTerm):
    name = "nan_term"
    needs_kinematics = False

    def evaluate(self, tk, order=1):
        out = TermEvaluation(tk.traj.new_full((tk.traj.shape[0],), float("nan")))
        out.joint_gradient = torch.zeros_like(tk.traj)
        return out


@pytest.mark.parametrize("term,match", [
    (BadShape(), r"cost term 'bad_shape': expected a cost of shape \(1,\), got \(1, 2\)"),
    (NonFinite(), r"cost term 'nan_term': expected a finite cost at the initial trajectory"),
])
def test_bad_user_terms_are_named(setup, term, match):
    robot, guide = setup
    with pytest.raises(ValueError, match=match):
        tgo.Planner(robot, tgo.PlannerConfig(method="tgo"), terms=[term]).plan(guide.mean_q, obstacle_on_mean(guide, 0.5), guide)


@pytest.mark.parametrize("kind,match", [("negative", "expected a positive-semidefinite curvature"),
                                        ("asymmetric", "expected symmetric diagonal curvature blocks")])
def test_bad_curvature_is_rejected_with_a_message(setup, kind, match):
    robot, guide = setup
    via = ViaPoint(robot, guide.mean_ee[:, 15], 15, curvature=kind)
    with pytest.raises(ValueError, match=f"cost term 'via': {match}"):
        tgo.Planner(robot, tgo.PlannerConfig(method="tgo"), terms=[via]).plan(guide.mean_q, obstacle_on_mean(guide, 0.5), guide)


def test_term_names_and_weights_are_checked(setup):
    robot, guide = setup
    taken = ViaPoint(robot, guide.mean_ee[:, 3], 3)
    taken.name = "obs"
    with pytest.raises(ValueError, match="cost term 'obs': the name is taken"):
        tgo.Planner(robot, terms=[taken])
    with pytest.raises(ValueError, match="cost term 'via': expected a finite weight >= 0"):
        tgo.Planner(robot, terms=[ViaPoint(robot, guide.mean_ee[:, 3], 3, weight=-1.0)])
    with pytest.raises(ValueError, match="cost term: expected an object with a str 'name'"):
        tgo.Planner(robot, terms=[object()])
