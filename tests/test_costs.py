"""Every analytic functional gradient against autograd of its discretized cost (float64)."""

import pytest
import torch

import tgo
from tgo.optim.costs import local_collision_cost
import planar_arm
from common import BATCH_SIZES, MIXED_URDF, generator, smooth_trajectory


@pytest.fixture(scope="module")
def robot():
    return tgo.Robot.builtin("planar3")


def autograd_gradient(cost, traj):
    traj = traj.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(cost(traj).sum(), traj)
    return g


def rel_err(a, b):
    return ((a - b).norm() / b.norm()).item()


def interior(g):
    return g[:, 1:-1]


@pytest.mark.parametrize("B", BATCH_SIZES)
def test_smoothness_gradient_exact(B):
    traj = smooth_trajectory(40, B) + 0.05 * torch.randn(B, 40, 3, generator=generator(), dtype=torch.float64)
    cost = tgo.SmoothnessCost()
    g = cost.grad(traj)
    assert g.shape == (B, 40, 3)
    assert rel_err(interior(g), interior(autograd_gradient(cost, traj))) <= 1e-8
    assert torch.all(g[:, 0] == 0) and torch.all(g[:, -1] == 0)


def test_smoothness_matches_dense_K_formulation():
    """Eqs. 20-23 with an explicit K and e: ½‖Kτ+e‖²/dt and Kᵀ(Kτ+e)/dt."""
    N, D = 12, 3
    traj = smooth_trajectory(N)
    n = N - 2
    K = torch.zeros(n + 1, n, dtype=torch.float64)
    K[torch.arange(n), torch.arange(n)] = 1.0
    K[torch.arange(1, n + 1), torch.arange(n)] = -1.0
    e = torch.zeros(n + 1, D, dtype=torch.float64)
    e[0], e[-1] = -traj[0, 0], traj[0, -1]
    dt = 1.0 / (N - 1)
    r = K @ traj[0, 1:-1] + e
    cost = tgo.SmoothnessCost()
    assert torch.allclose(cost(traj)[0], 0.5 * r.pow(2).sum() / dt, rtol=1e-12)
    assert torch.allclose(cost.grad(traj)[0, 1:-1], K.T @ r / dt, rtol=1e-12)


@pytest.mark.parametrize("B", BATCH_SIZES)
def test_demonstration_gradient_exact(robot, B):
    gen = generator(B)
    traj = smooth_trajectory(30, B)
    x, _ = robot.end_effector(traj)
    mean = x + 0.05 * torch.randn(x.shape, generator=gen, dtype=torch.float64)
    A = torch.randn(B, 30, 2, 2, generator=gen, dtype=torch.float64)
    prec = A @ A.transpose(-1, -2) + 0.5 * torch.eye(2, dtype=torch.float64)
    cost = tgo.DemonstrationCost(robot, mean, prec)
    assert rel_err(interior(cost.grad(traj)), interior(autograd_gradient(cost, traj))) <= 1e-8


def test_local_collision_cost_is_continuous_and_grows_with_penetration():
    m = torch.tensor(0.1, dtype=torch.float64)
    eps = 1e-9
    for d0 in (0.0, 0.1):  # the two case boundaries of eq. 16
        lo, _ = local_collision_cost(torch.tensor(d0 - eps, dtype=torch.float64), m)
        hi, _ = local_collision_cost(torch.tensor(d0 + eps, dtype=torch.float64), m)
        assert abs(lo - hi) < 1e-8
    d = torch.linspace(-0.3, 0.2, 501, dtype=torch.float64)
    c, dc = local_collision_cost(d, m)
    assert torch.all(torch.diff(c) <= 1e-15)  # non-increasing in d: grows with penetration
    assert torch.allclose(c[d <= 0], -d[d <= 0] + 0.05)  # corrected third case
    # dc/dd against finite differences away from the kinks
    dd = (local_collision_cost(d + 1e-7, m)[0] - local_collision_cost(d - 1e-7, m)[0]) / 2e-7
    assert torch.allclose(dc, dd, atol=1e-6)


def obstacle_case(robot, N, subsamples, gradient="functional"):
    """A smooth case: a circle the arm sweeps through mid-motion, clear of start and goal by
    more than the margin (so no boundary term of the discrete sum enters)."""
    traj = smooth_trajectory(N)
    x, _ = robot.end_effector(traj)
    centre = x[0, N // 2] + torch.tensor([0.1, 0.1], dtype=torch.float64)
    scene = tgo.Scene.spheres(centre[None], torch.tensor([0.1], dtype=torch.float64))
    cost = tgo.ObstacleCost(robot, scene, margin=0.03, subsamples=subsamples, gradient=gradient)
    xb, _ = robot.sphere_centers(traj)
    d = scene.signed_distance(xb)[0] - robot.body_radii
    assert d[:, 0].min() > 0.03 and d[:, -1].min() > 0.03 and d.min() < 0  # penetrates mid-motion
    return cost, traj


@pytest.mark.parametrize("subsamples", [1, 4])
def test_obstacle_gradient_converges_with_resolution(robot, subsamples):
    """Eq. 17 (the functional gradient) approaches the gradient of the discretized cost."""
    errors = []
    for N in (50, 100, 200):
        cost, traj = obstacle_case(robot, N, subsamples)
        errors.append(rel_err(interior(cost.grad(traj)), interior(autograd_gradient(cost, traj))))
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.02, errors


def test_obstacle_margin_tensor_and_cost_value(robot):
    """A per-waypoint margin tensor equal to a constant gives the constant-margin cost, and
    the cost is zero when every body sphere is farther than its margin."""
    cost, traj = obstacle_case(robot, 60, 2)
    U = robot.num_body_spheres
    tensor_cost = tgo.ObstacleCost(robot, cost.scene, torch.full((1, 60, U), 0.03, dtype=torch.float64), 2)
    assert torch.allclose(cost(traj), tensor_cost(traj), rtol=1e-12)
    far = tgo.ObstacleCost(robot, tgo.Scene.spheres(torch.tensor([[5.0, 5.0]]), torch.tensor([0.1])), 0.03, 2)
    assert far(traj).item() == 0.0


def test_manipulability_gradient_in_null_space(robot):
    traj = smooth_trajectory(25, 3)
    cost = tgo.ManipulabilityCost(robot, gradient="functional")
    g = cost.grad(traj)
    _, J = robot.end_effector(traj)
    Jg = (J @ g[..., None]).squeeze(-1)
    assert g.norm() > 1e-3  # the planar arm is redundant: a null space exists
    assert Jg.norm() <= 1e-8 * g.norm()
    # the projected gradient is the null-space projection of the autograd gradient
    raw = autograd_gradient(cost, traj)
    null = torch.eye(3, dtype=torch.float64) - torch.linalg.pinv(J) @ J
    assert torch.allclose(interior(g), interior((null @ raw[..., None]).squeeze(-1)), atol=1e-12)


@pytest.mark.parametrize("B", BATCH_SIZES)
def test_manipulability_value_equals_the_planar_closed_form(robot, B):
    """c_man = −Σ√det(JJᵀ)·dt against the planar arm's closed form (Cauchy–Binet over the 2×2
    minors l1 l2 sin q2 + l1 l3 sin(q2+q3), ...), on trajectories through many arm shapes."""
    traj = random_trajectory(robot, B, 9, seed=B)
    expected = torch.as_tensor(planar_arm.manipulability_cost(traj.numpy()))
    assert expected.abs().min() > 0.1  # away from singular shapes
    torch.testing.assert_close(tgo.ManipulabilityCost(robot)(traj), expected, rtol=1e-9, atol=0)


# --------------------------------------------------------------------------------------------
# exact gradients of the discretized costs (GradientSource.EXACT) and the analytic
# manipulability gradient, against autograd

def random_trajectory(robot, B, N, seed=0):
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.lower, robot.upper
    a = lo + (hi - lo) * (0.3 + 0.4 * torch.rand(B, 1, robot.dof, generator=g, dtype=torch.float64))
    b = lo + (hi - lo) * (0.3 + 0.4 * torch.rand(B, 1, robot.dof, generator=g, dtype=torch.float64))
    s = torch.linspace(0, 1, N, dtype=torch.float64)[None, :, None]
    wiggle = 0.05 * torch.randn(B, 1, robot.dof, generator=g, dtype=torch.float64)
    return a + (b - a) * s + wiggle * torch.sin(3 * torch.pi * s)


@pytest.fixture(scope="module")
def robots(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "mixed.urdf"
    path.write_text(MIXED_URDF)
    mimic = path.with_name("mimic.urdf")  # the revolute j3 follows j1: 4 DOFs
    mimic.write_text(MIXED_URDF.replace('<joint name="j3" type="revolute">', '<joint name="j3" type="revolute">'
                                        '<mimic joint="j1" multiplier="-0.7" offset="0.1"/>'))
    spheres = [{"link": l, "offset": [0.05, 0.0, 0.0], "radius": 0.02} for l in ("l1", "l2", "l3", "l4", "tool")]
    return {
        "planar3": tgo.Robot.builtin("planar3"),
        "panda": tgo.Robot.builtin("panda"),
        "mixed": tgo.Robot.from_urdf(path, "tool", spheres),
        "mimic": tgo.Robot.from_urdf(mimic, "tool", spheres),
    }


@pytest.mark.parametrize("name", ["planar3", "panda", "mixed", "mimic"])
@pytest.mark.parametrize("subsamples", [1, 3])
def test_exact_obstacle_gradient_equals_autograd(robots, name, subsamples):
    """The exact gradient of the discretized obstacle cost equals autograd to round-off, also
    where start and goal lie within the margin (there eq. 17 is off by O(1/Δ))."""
    robot = robots[name]
    traj = random_trajectory(robot, 3, 16)
    pos = robot.kinematic_state(traj).positions  # (B, N, K, P)
    centres = torch.stack([pos[:, 8, 0], pos[:, 0, 2]], 1) + 0.03  # one mid-motion, one at the start
    scene = tgo.Scene.spheres(centres, torch.full((3, 2), 0.08, dtype=torch.float64))
    cost = tgo.ObstacleCost(robot, scene, margin=0.1, subsamples=subsamples, gradient="exact")
    exact, ref = cost.grad(traj), autograd_gradient(cost, traj)
    assert cost(traj).min() > 0
    assert rel_err(interior(exact), interior(ref)) < 1e-12
    functional = tgo.ObstacleCost(robot, scene, margin=0.1, subsamples=subsamples, gradient="functional")
    assert torch.equal(functional(traj), cost(traj))  # same cost, only the gradient differs
    assert rel_err(interior(functional.grad(traj)), interior(ref)) > 1e-3


def test_exact_obstacle_gradient_converges_to_the_functional_gradient(robot):
    """Both gradients discretize eq. 17: their difference shrinks as the sampling is refined."""
    diffs = []
    for N in (50, 100, 200):
        cost, traj = obstacle_case(robot, N, 1)
        exact = tgo.ObstacleCost(robot, cost.scene, cost.margin, 1, gradient="exact")
        diffs.append(rel_err(interior(exact.grad(traj)), interior(cost.grad(traj))))
    assert diffs[0] > diffs[1] > diffs[2], diffs


@pytest.mark.parametrize("name", ["planar3", "panda", "mixed", "mimic"])
def test_manipulability_analytic_gradient_equals_autograd(robots, name):
    """d√det(JJᵀ)/dq from the closed form (no autograd) against autograd of a second FK pass,
    on revolute and prismatic joints; and the projected cost gradients agree."""
    from tgo.optim.costs import manipulability

    robot = robots[name]
    traj = random_trajectory(robot, 2, 7, seed=3)
    man, dman, J = manipulability(robot.kinematic_state(traj))
    q = traj.clone().requires_grad_(True)
    _, Jq = robot.end_effector(q)
    ref_man = torch.sqrt(torch.linalg.det(Jq @ Jq.transpose(-1, -2)).clamp_min(0) + 1e-12)
    (ref,) = torch.autograd.grad(ref_man.sum(), q)
    assert torch.allclose(man, ref_man.detach(), rtol=1e-12)
    assert torch.equal(J, Jq.detach())
    assert ref.norm() > 1e-3
    assert rel_err(dman, ref) < 1e-12
    analytic = tgo.ManipulabilityCost(robot).grad(traj)
    auto = tgo.ManipulabilityCost(robot, gradient="autograd").grad(traj)
    assert rel_err(analytic, auto) < 1e-12


@pytest.mark.parametrize("P", [1, 2, 3, 4])
def test_adjugate_equals_det_times_inverse(P):
    from tgo.optim.costs import adjugate

    A = torch.randn(5, P, P, generator=generator(P), dtype=torch.float64)
    ref = torch.linalg.det(A)[:, None, None] * torch.linalg.inv(A)
    assert torch.allclose(adjugate(A), ref, atol=1e-12, rtol=1e-12)
    singular = torch.zeros(P, P, dtype=torch.float64)
    singular[0, 0] = 1.0
    assert torch.isfinite(adjugate(singular)).all()


def test_unknown_gradient_modes_are_errors(robot):
    scene = tgo.Scene.spheres(torch.tensor([[1.0, 0.0]]), torch.tensor([0.1]))
    with pytest.raises(ValueError, match="expected gradient in"):
        tgo.ObstacleCost(robot, scene, 0.03, 1, gradient="fd")
    with pytest.raises(ValueError, match=r"expected gradient in \['exact', 'functional', 'autograd'\]"):
        tgo.ManipulabilityCost(robot, gradient="fd")


@pytest.mark.parametrize("margin", [0.0, -0.05, float("nan"), float("inf"), "tensor"])
def test_obstacle_margin_must_be_positive_and_finite(robot, margin):
    """A margin of 0 would divide by zero in eq. 16 (NaN cost); a negative one has no meaning."""
    scene = tgo.Scene.spheres(torch.tensor([[1.0, 0.0]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    if margin == "tensor":  # per waypoint and body sphere, one of them zero
        margin = torch.full((1, 8, robot.num_body_spheres), 0.05, dtype=torch.float64)
        margin[0, 3, 5] = 0.0
        shown = "a smallest margin of 0.0"
    else:
        shown = str(margin)
    with pytest.raises(ValueError, match=rf"obstacle cost: expected margin > 0 \(m, finite\), got {shown}"):
        tgo.ObstacleCost(robot, scene, margin, 1)
    cost = tgo.ObstacleCost(robot, scene, 1e-3, 1)  # a small positive margin is fine
    assert torch.isfinite(cost(torch.zeros(1, 8, 3, dtype=torch.float64))).all()
