"""Planning on the planar arm: tgo vs CHOMP on the same code."""

import numpy as np
import pytest
import torch

import tgo
from tgo.linalg.banded import BandedCholesky
from tgo.optim.metric import metric_band, metric_weights
import planar_arm
from common import PLANAR_WEIGHTS, obstacle_on_mean, planar_guide


@pytest.fixture(scope="module")
def setup():
    return planar_guide()


def config(method, **kw):
    return tgo.PlannerConfig(method=method, weights=PLANAR_WEIGHTS, **kw)


def deviation(robot, traj, guide):
    x, _ = robot.end_effector(traj)
    return (x - guide.mean_ee).pow(2).sum(-1)  # (B, N) per-waypoint squared EE deviation


@pytest.fixture(scope="module")
def late_plans(setup):
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.8)
    return {m: tgo.Planner(robot, config(m)).plan(guide.mean_q, scene, guide) for m in ("tgo", "chomp")}


@pytest.fixture(scope="module")
def early_plans(setup):
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.25)
    return {m: tgo.Planner(robot, config(m)).plan(guide.mean_q, scene, guide) for m in ("tgo", "chomp")}


@pytest.mark.parametrize("which", ["early", "late"])
@pytest.mark.parametrize("method", ["tgo", "chomp"])
def test_plans_are_feasible_and_converged(setup, early_plans, late_plans, which, method):
    robot, guide = setup
    res = (early_plans if which == "early" else late_plans)[method]
    init_free, _ = tgo.collision_check(robot, obstacle_on_mean(guide, 0.25 if which == "early" else 0.8), guide.mean_q)
    assert not init_free.item()  # the obstacle sits on the mean path
    assert res.collision_free.item() and res.min_clearance.item() > 0
    assert res.within_limits.item()
    assert torch.equal(res.trajectory[:, 0], guide.mean_q[:, 0])
    assert torch.equal(res.trajectory[:, -1], guide.mean_q[:, -1])
    lo, hi = robot.limits(res.trajectory)
    assert torch.all(res.trajectory >= lo) and torch.all(res.trajectory <= hi)
    # the line search only accepts decreasing steps: the cost history never goes up
    assert torch.all(torch.diff(res.cost, dim=1) <= 0)
    # ended by the convergence criterion, not by a stall or the iteration cap
    assert res.status_names == ["converged"] and res.converged.item()
    assert 0 < res.iterations.item() < tgo.PlannerConfig().iterations
    assert torch.isfinite(res.trajectory).all()


def test_tgo_stays_rigid_where_demos_agree(setup, late_plans):
    """Late obstacle (low variance): tgo deviates less than CHOMP over the last third."""
    robot, guide = setup
    N = guide.mean_ee.shape[1]
    last = slice(2 * N // 3, N)
    dev = {m: deviation(robot, r.trajectory, guide)[0, last].sum().item() for m, r in late_plans.items()}
    assert dev["tgo"] < 0.5 * dev["chomp"], dev


def test_metric_keeps_low_variance_phase_rigid(setup):
    """The covariant response M⁻¹e to a push at the highest-variance waypoint: under KᵀWK it
    bends where W is small and barely reaches the low-variance last third, while CHOMP's KᵀK
    spreads it over the whole trajectory."""
    robot, guide = setup
    N = guide.mean_ee.shape[1]
    sigma = guide.var_max_ee.sqrt()
    w = metric_weights(sigma, 1.0, 3.0)
    assert w.min() > 0 and w.max() <= 1.0
    assert w[0, sigma[0].argmin()] > w[0, sigma[0].argmax()]  # rigid where σ is small
    k = int(sigma[0].argmax()) - 1  # interior index of the highest-variance waypoint
    e = torch.zeros(1, N - 2, 1, dtype=torch.float64)
    e[0, k] = 1.0
    reach = {}
    for name, wt in (("tgo", w), ("chomp", torch.ones_like(w))):
        resp = BandedCholesky(metric_band(wt, N)).solve(e)[0, :, 0]
        assert resp.abs().argmax() == k
        reach[name] = (resp[2 * N // 3 - 1 :].abs().max() / resp[k]).item()
    assert reach["tgo"] < 0.5 * reach["chomp"], reach


@pytest.mark.parametrize("step", ["lm", "covariant"])
@pytest.mark.parametrize("method", ["tgo", "chomp"])
def test_batch_plans_equal_one_at_a_time_plans(setup, method, step):
    """Per-problem scenes and weights, and problems that stop at different passes, do not couple
    the problems of a batch: each plans as it does alone, to round-off, with either step."""
    robot, guide = setup
    far = tgo.Scene.spheres(torch.tensor([[5.0, 5.0]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    scenes = [obstacle_on_mean(guide, p) for p in (0.2, 0.45, 0.8)] + [far]
    init = guide.mean_q.expand(4, -1, -1)
    weights = torch.tensor([[1.0, 1000.0, 0.1, 0.0], [1.0, 30.0, 0.0, 0.0], [2.0, 300.0, 0.05, 0.01], [1.0, 1000.0, 0.1, 0.0]],
                           dtype=torch.float64)
    planner = tgo.Planner(robot, config(method, step=step, iterations=40))
    batch = planner.plan(init, tgo.Scene.stack(scenes), guide, weights)
    if step == "lm":  # the problems stop at different iterations (covariant ones all run to the cap)
        assert len(set(batch.iterations.tolist())) > 1
    for i, scene in enumerate(scenes):
        alone = planner.plan(init[i : i + 1], scene, guide, weights[i])
        # batched and single BLAS calls round differently: 1e-9 rad is far below any planning effect
        assert (batch.trajectory[i] - alone.trajectory[0]).abs().max() <= 1e-9
        assert abs(float(batch.cost[i, -1] - alone.cost[0, -1])) <= 1e-9 * abs(float(alone.cost[0, -1]))
        assert batch.iterations[i] == alone.iterations[0] and batch.status[i] == alone.status[0]
        assert bool(batch.collision_free[i]) == bool(alone.collision_free[0])


def test_autograd_gradient_source_agrees(setup):
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.8)
    a = tgo.Planner(robot, config("tgo", iterations=60)).plan(guide.mean_q, scene, guide)
    b = tgo.Planner(robot, config("tgo", iterations=60, gradient="autograd")).plan(guide.mean_q, scene, guide)
    assert b.collision_free.item() == a.collision_free.item()
    assert abs(a.cost[0, -1] - b.cost[0, -1]) / a.cost[0, -1] < 0.05


def test_joint_limits_are_corrected_covariantly(setup):
    robot, guide = setup
    planner = tgo.Planner(robot, config("chomp"))
    chol = planner.metric(None, 1, 30, guide.mean_q)
    traj = torch.zeros(1, 30, 3, dtype=torch.float64)
    traj[0, :, 1] = torch.linspace(0, 1, 30, dtype=torch.float64) * 0 + 2.0
    traj[0, 10:20, 1] = 3.2  # beyond the 2.6 rad limit of joint2
    out = planner._project_limits(traj, chol)
    assert robot.within_limits(out).all()
    clipped = torch.clamp(traj[0, :, 1], max=2.6)
    # not a mere clip: neighbours of the violation move too, smoothly
    assert (out[0, 5:10, 1] - clipped[5:10]).abs().max() > 1e-3
    assert torch.equal(out[:, 0], traj[:, 0]) and torch.equal(out[:, -1], traj[:, -1])


def test_manipulability_weight_raises_the_plans_manipulability(setup):
    """λ_man > 0 trades some of the other terms for a better-conditioned arm: the plan's
    manipulability (the planar closed form) is higher than without the term, and the reported
    man cost is the closed-form value of the returned trajectory."""
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.8)
    plans = {}
    for man in (0.0, 2.0):
        cfg = tgo.PlannerConfig(method="tgo", weights=tgo.Weights(1.0, 1000.0, 0.1, man), iterations=50)
        plans[man] = tgo.Planner(robot, cfg).plan(guide.mean_q, scene, guide)
        assert plans[man].status_names == ["converged"] and plans[man].collision_free.item()
    value = {m: planar_arm.manipulability_cost(r.trajectory.numpy())[0] for m, r in plans.items()}
    assert value[2.0] < value[0.0] - 2e-3, value  # c_man = −∫√det(JJᵀ): lower is better conditioned
    torch.testing.assert_close(plans[2.0].term_costs["man"][0, -1], torch.tensor(value[2.0], dtype=torch.float64), rtol=1e-9, atol=0)
    assert torch.all(torch.diff(plans[2.0].cost, dim=1) <= 0)


def test_bad_inputs(setup):
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.5)
    planner = tgo.Planner(robot, config("tgo"))
    with pytest.raises(ValueError, match=r"expected \(B, N, 3\)"):
        planner.plan(guide.mean_q[..., :2], scene, guide)
    bad = guide.mean_q.clone()
    bad[0, 0, 1] = 3.0
    with pytest.raises(ValueError, match="start: expected joint values within limits"):
        planner.plan(bad, scene, guide)
    bad = guide.mean_q.clone()
    bad[0, -1, 2] = -3.0
    with pytest.raises(ValueError, match="goal: expected joint values within limits"):
        planner.plan(bad, scene, guide)
    with pytest.raises(ValueError, match="distribution over 30 waypoints"):
        planner.plan(guide.mean_q[:, :30], scene, guide)
    with pytest.raises(ValueError, match="finite"):
        planner.plan(guide.mean_q * float("nan"), scene, guide)
    with pytest.raises(ValueError, match="unknown value 'rrt'"):
        tgo.PlannerConfig(method="rrt")
    with pytest.raises(ValueError, match="weights"):
        planner.plan(guide.mean_q, scene, guide, weights=[1.0, 2.0])


def test_exact_gradient_plans_equal_autograd_plans_and_functional_gradient_stalls():
    """gradient="exact" (analytic gradients of the discretized costs) plans as autograd does. The
    paper's functional gradients (eq. 17, with the null-space projection of eq. 25) are not the
    gradient of the cost the step acceptance measures: with the covariant step some avoidance
    problems stall (no step lowers the cost) within 20 iterations, and they are reported as
    stalled, never as converged, although their gradient in the metric is still large."""
    from tgo.tuning.avoidance import AvoidanceSet

    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin(data.robot)
    guide = data.guide(robot)
    init = guide.mean_q.expand(len(data), -1, -1).contiguous()
    weights = tgo.Weights(*data.theta_star)
    res = {g: tgo.Planner(robot, data.planner_config(gradient=g, iterations=20)).plan(init, data.scenes(), guide, weights)
           for g in ("exact", "autograd")}
    assert (res["exact"].trajectory - res["autograd"].trajectory).abs().max() < 1e-9
    assert res["exact"].status_names == res["autograd"].status_names
    cfg = data.planner_config(gradient="functional", step="covariant", iterations=20)
    ended = {}  # problem -> the pass after which it stopped

    def note(p, cost, active):
        for b in (~active).nonzero().flatten().tolist():
            ended.setdefault(b, p)

    functional = tgo.Planner(robot, cfg).plan(init, data.scenes(), guide, weights, callback=note)
    stalled = [i for i, s in enumerate(functional.status_names) if s == "stalled"]
    assert stalled
    steps = torch.diff(functional.cost, dim=1)
    assert (steps <= 0).all()  # accepted on a decrease only
    for b in stalled:  # every pass but the last stepped (strictly down); the last one found no decrease
        p = ended[b]
        assert int(functional.iterations[b]) == p - 1 < cfg.iterations
        assert (steps[b, : p - 1] < 0).all() and steps[b, p - 1] == 0
    # the stalled plans are not stationary: the exact gradient in the metric is far from zero
    exact = tgo.Planner(robot, data.planner_config())
    lam = exact.term_weights(weights, len(data), init)
    terms = exact.build_terms(data.scenes(), guide, init, lam)
    ev = exact.evaluate(functional.trajectory, terms, lam)
    band = exact.metric_band(guide, len(data), init.shape[1], init)
    problem = tgo.optim.problem.Problem(terms, BandedCholesky(band), band, lam)
    gm = exact._metric_gradient(problem, functional.trajectory, ev.gradient)
    assert (gm[stalled] > 100 * exact.config.gradient_tolerance * ev.total[stalled].abs()).all()


def planar_variant(name: str, spheres: int | None = None, shift: float = 0.0) -> tgo.Robot:
    """The planar arm under another name, with its first ``spheres`` body spheres only, or with
    every body sphere moved by ``shift`` (m) along its link."""
    from importlib import resources

    import yaml
    from tgo.robot.spheres.body_spheres import BodySpheres

    root = resources.files("tgo") / "robots"
    spec = yaml.safe_load((root / "planar3.yaml").read_text())
    body = BodySpheres.from_spec(spec["body_spheres"])
    keep = np.arange(len(body.links)) < (spheres if spheres is not None else len(body.links))
    body = BodySpheres(body.links, body.offsets + np.array([shift, 0.0, 0.0]), body.radii).subset(keep)
    return tgo.Robot((root / spec["urdf"]).read_text(), spec["end_effector"], body, spec["task_axes"], name=name)


@pytest.mark.parametrize("method", ["tgo", "chomp"])
def test_a_guide_made_for_another_robot_is_refused(setup, method):
    """The guide's body-sphere variances set the margins sphere by sphere: a guide of another
    sphere set (fewer spheres, or as many elsewhere on the links) is an error that names both
    robots; the same arm under another name plans as the original does."""
    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.5)
    U = robot.num_body_spheres
    fewer = planar_variant("planar3_short", spheres=20)
    with pytest.raises(ValueError, match=rf"guide: made for robot 'planar3' \(3 joints, {U} body spheres\), but the "
                                         r"planner's robot is 'planar3_short' \(3 joints, 20 body spheres\)"):
        tgo.Planner(fewer, config(method, iterations=2)).plan(guide.mean_q, scene, guide)
    moved = planar_variant("planar3_moved", shift=0.02)
    with pytest.raises(ValueError, match=rf"guide: made for robot 'planar3' \(3 joints, {U} body spheres\), but the "
                                         rf"planner's robot is 'planar3_moved' \(3 joints, {U} body spheres, another "
                                         r"body-sphere set\)"):
        tgo.Planner(moved, config(method, iterations=2)).plan(guide.mean_q, scene, guide)
    same = planar_variant("my_arm")
    got = tgo.Planner(same, config(method, iterations=5)).plan(guide.mean_q, scene, guide)
    ref = tgo.Planner(robot, config(method, iterations=5)).plan(guide.mean_q, scene, guide)
    assert torch.equal(got.trajectory, ref.trajectory)
    # the robot travels with the guide through its copies and selections
    assert guide.to(dtype=torch.float32).robot == guide.robot == guide[0].robot
    assert tgo.ConditionalDistribution.cat([guide, guide]).robot == guide.robot


def test_a_cost_near_zero_still_converges(setup):
    """The tolerances are relative to max(|C|, ``cost_floor``): a constant term that puts the
    cost's minimum at 0 (as a negative manipulability term can) leaves the problem as it was,
    and it still converges, to its minimum. The relative test alone (``cost_floor`` 0) would ask
    for decreases below the round-off of C there: that plan never converges."""
    from tgo.optim.cost_term import CostTerm, TermEvaluation

    class Offset(CostTerm):
        name = "offset"
        needs_kinematics = False

        def __init__(self, value: float):
            super().__init__(None, 1, weight=1.0)
            self.value = value

        def evaluate(self, tk, order=1):
            return TermEvaluation(tk.traj.new_full(tk.traj.shape[:1], self.value),
                                  joint_gradient=torch.zeros_like(tk.traj) if order >= 1 else None)

    robot, guide = setup
    scene = obstacle_on_mean(guide, 0.5)
    for method, step in (("tgo", "lm"), ("chomp", "covariant")):
        # the minimum as closely as the arithmetic finds it: no tolerance, until no trial lowers the cost
        exact = dict(tolerance=0.0, gradient_tolerance=0.0, iterations=400)
        ref = tgo.Planner(robot, config(method, step=step, **exact)).plan(guide.mean_q, scene, guide)
        assert ref.status_names == ["stalled"]
        offset = Offset(-float(ref.cost[0, -1]))  # the terms are about 4 there
        res = tgo.Planner(robot, config(method, step=step), terms=[offset]).plan(guide.mean_q, scene, guide)
        assert res.status_names == ["converged"], (step, res.status_names, res.iterations)
        assert abs(float(res.cost[0, -1])) < 1e-10
        assert (res.trajectory - ref.trajectory).abs().max() < 1e-5
        if step == "lm":
            relative = tgo.Planner(robot, config(method, step=step, cost_floor=0.0), terms=[offset])
            assert relative.plan(guide.mean_q, scene, guide).status_names != ["converged"]


def test_plan_in_an_empty_scene():
    """Scene.empty() has no obstacle: the plan is collision-free with the FAR clearance."""
    robot = tgo.Robot.builtin("planar3")
    init = torch.zeros(2, 12, 3, dtype=torch.float64)
    init[..., 0] = torch.linspace(0, 1, 12, dtype=torch.float64)
    res = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", iterations=5)).plan(init, tgo.Scene.empty(2))
    assert res.collision_free.all() and (res.min_clearance > 1e3).all()
    assert torch.isfinite(res.trajectory).all()


@pytest.mark.parametrize("method", ["tgo", "chomp"])
@pytest.mark.parametrize("trials", [2, 3, 5])
def test_trials_per_round_plan_exactly_as_one_at_a_time(setup, method, trials):
    """Evaluating several step sizes of the line search in one call changes nothing but the
    speed: same trajectories, cost histories, iteration counts and stops (only the number of
    evaluations grows). With tolerance 0 the problems run until their line search fails (the
    functional gradient makes some fail), and 7 backtracks are not a multiple of 2, 3 or 5, so
    the last, shorter round is exercised too."""
    robot, guide = setup
    scenes = tgo.Scene.stack([obstacle_on_mean(guide, p) for p in (0.2, 0.45, 0.8)])
    init = guide.mean_q.expand(3, -1, -1)
    kw = dict(step="covariant", gradient="functional", iterations=150, tolerance=0.0, max_backtracks=7, step_size=4.0,
              max_step_size=8.0)
    ref = tgo.Planner(robot, config(method, **kw)).plan(init, scenes, guide)
    got = tgo.Planner(robot, config(method, trials_per_round=trials, **kw)).plan(init, scenes, guide)
    assert bool((ref.iterations < 150).any()) and "stalled" in ref.status_names  # some line search failed
    for name in ("trajectory", "cost", "iterations", "status", "backed_off", "collision_free"):
        assert torch.equal(getattr(got, name), getattr(ref, name)), name


def test_normalized_cost_scale_divides_by_the_demonstrations_own_smoothness():
    robot, guide = planar_guide()
    scene = obstacle_on_mean(guide, 0.5)
    raw = tgo.Planner(robot, tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS))
    norm = tgo.Planner(robot, tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS, cost_scale="normalized"))
    init = guide.mean_q.clone()
    assert torch.equal(raw.cost_scales(init, guide), torch.ones(1, 4, dtype=init.dtype))
    scales = norm.cost_scales(init, guide)
    mean = guide.mean_q[0].numpy()
    smooth_of_mean = torch.tensor([0.5 * (np.diff(mean, axis=0) ** 2).sum() * (len(mean) - 1)])  # ½∫‖q̇‖²dt, t in [0, 1]
    torch.testing.assert_close(scales[:, 0], 1.0 / smooth_of_mean, rtol=1e-12, atol=0)
    assert scales[0, 2] == 2.0 / robot.task_dim and scales[0, 1] == 1.0 and scales[0, 3] == 1.0
    result = norm.plan(init, scene, guide)
    theta = PLANAR_WEIGHTS.as_tensor(init) * scales[0]
    terms = torch.stack([result.term_costs[n][:, -1] for n in norm.term_names], -1)
    torch.testing.assert_close(result.cost[:, -1], (terms * theta).sum(-1), rtol=1e-12, atol=0)
    # without a guide the reference is the straight line: ½‖q_goal − q_start‖²
    chomp = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", weights=PLANAR_WEIGHTS, cost_scale="normalized"))
    line = 0.5 * (init[:, -1] - init[:, 0]).pow(2).sum(-1)
    torch.testing.assert_close(chomp.cost_scales(init)[:, 0], 1.0 / line, rtol=1e-12, atol=0)
    still = init[:, :1].expand(-1, init.shape[1], -1).clone()  # start = goal: the raw weight is kept
    assert chomp.cost_scales(still)[0, 0] == 1.0
    with pytest.raises(ValueError, match="cost_scale|CostScale"):
        tgo.PlannerConfig(cost_scale="per_robot")
