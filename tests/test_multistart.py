"""Multi-start planning: seed 0 is the plain plan, perturbations are smooth and pinned at the
ends, the chosen seed is the cheapest feasible one, and several seeds escape a local minimum
that traps CHOMP from the straight line."""

from __future__ import annotations

import pytest
import torch

import tgo
from tgo.core.trajectory import straight_line
from tgo.optim.multistart import multistart_initial, plan_multistart, smooth_perturbations
from common import PLANAR_WEIGHTS, generator, obstacle_on_mean, planar_guide


@pytest.fixture(scope="module")
def setup():
    return planar_guide(40)


@pytest.fixture(scope="module")
def trap():
    """planar3 swings joint 1 from -1.2 to 1.2 rad, stretched out, through a disc of radius
    0.3 m centred near the stretched arm's path (slightly off it, so the gradient is not
    degenerate): CHOMP from the straight line stops at once, deep in collision."""
    robot = tgo.Robot.builtin("planar3")
    a = torch.tensor([-1.2, 0.0, 0.0], dtype=torch.float64)
    init = straight_line(a, -a, 30)
    scene = tgo.Scene.spheres(torch.tensor([[1.1, 0.05]], dtype=torch.float64), torch.tensor([0.3], dtype=torch.float64))
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", iterations=60))
    single = planner.plan(init, scene)
    multi = plan_multistart(planner, init, scene, seeds=6, scale=0.5, generator=generator(0))
    return robot, init, scene, planner, single, multi


def test_seed0_is_the_single_plan(setup):
    """tgo with a guide (batch 1), two problems with their own scenes and weights (B, 4):
    seed 0 of each problem equals planning that problem alone."""
    robot, guide = setup
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS, iterations=30))
    scenes = [obstacle_on_mean(guide, 0.3), obstacle_on_mean(guide, 0.75)]
    weights = torch.tensor([[1.0, 1000.0, 0.1, 0.0], [1.0, 500.0, 0.2, 0.0]], dtype=torch.float64)
    init = guide.mean_q.expand(2, -1, -1)
    res = plan_multistart(planner, init, tgo.Scene.stack(scenes), guide, weights, seeds=3, generator=generator())
    assert res.all.trajectory.shape == (6, 40, 3) and res.trajectory.shape == (2, 40, 3)
    for b in range(2):
        single = planner.plan(init[b : b + 1], scenes[b], guide, weights[b])
        row = res.index(b, 0)
        assert torch.equal(res.all.initial[row], init[b])
        assert (res.all.trajectory[row] - single.trajectory[0]).abs().max() <= 1e-12
        assert abs(res.all.cost[row, -1] - single.cost[0, -1]) <= 1e-12 * single.cost[0, -1].abs()
        assert res.all.iterations[row] == single.iterations[0]


def test_perturbations_are_pinned_smooth_and_within_limits(setup):
    robot, guide = setup
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp"))
    init = guide.mean_q.expand(2, -1, -1).clone()
    N, D, S = init.shape[1], init.shape[2], 5
    delta = smooth_perturbations(planner, init, S, 0.2, generator=generator())
    assert delta.shape == (2, S, N, D)
    assert torch.equal(delta[:, 0], torch.zeros_like(delta[:, 0]))
    assert torch.equal(delta[:, :, 0], torch.zeros_like(delta[:, :, 0]))
    assert torch.equal(delta[:, :, -1], torch.zeros_like(delta[:, :, -1]))
    peak = delta[:, 1:].abs().amax(2)  # (B, S-1, D): every column peaks at the scale
    assert torch.allclose(peak, torch.full_like(peak, 0.2), rtol=0, atol=1e-12)
    # smooth: M⁻¹z is twice-summed noise. Its second differences carry a small part of its
    # energy, next to white noise (‖D²z‖/‖z‖ ≈ √6 ≈ 2.4)
    roughness = lambda x: torch.diff(x, n=2, dim=2).norm(dim=2) / x.norm(dim=2)
    noise = torch.randn(delta[:, 1:].shape, generator=generator(1), dtype=torch.float64)
    assert (roughness(delta[:, 1:]) < 0.15 * roughness(noise).min()).all()
    assert not torch.allclose(delta[:, 1], delta[:, 2])  # the seeds differ
    assert not torch.allclose(delta[0], delta[1])  # and so do the problems

    # a large scale runs into the limits: the starts are clamped, ends and seed 0 unchanged
    starts = multistart_initial(planner, init, None, S, 3.0, generator(), "perturb").reshape(2, S, N, D)
    assert robot.within_limits(starts).all()
    lo, hi = robot.limits(starts)
    assert ((starts == lo) | (starts == hi)).any()  # the clamp was needed
    assert torch.equal(starts[:, 0], init)
    assert torch.equal(starts[:, :, 0], init[:, None, 0].expand(-1, S, -1))
    assert torch.equal(starts[:, :, -1], init[:, None, -1].expand(-1, S, -1))
    # the same generator state gives the same seeds
    again = multistart_initial(planner, init, None, S, 3.0, generator(), "perturb").reshape(2, S, N, D)
    assert torch.equal(starts, again)


def test_per_joint_scale(setup):
    robot, guide = setup
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp"))
    scale = torch.tensor([0.1, 0.0, 0.3], dtype=torch.float64)
    delta = smooth_perturbations(planner, guide.mean_q, 3, scale, generator=generator())
    assert torch.allclose(delta[0, 1:].abs().amax(1), scale.expand(2, 3), atol=1e-12)


def test_chosen_seed_is_the_cheapest_feasible(trap):
    robot, init, scene, planner, single, multi = trap
    res = multi.all
    ok = res.collision_free & res.within_limits
    final = res.cost[:, -1]
    assert multi.num_feasible.item() == int(ok.sum()) >= 1
    assert multi.feasible.item()
    best = multi.best_seed.item()
    assert ok[best]
    assert final[best] == final[ok].min() == multi.cost[0]
    assert torch.equal(multi.trajectory[0], res.trajectory[best])


def test_no_feasible_seed_picks_the_cheapest(trap):
    robot, init, scene, _, _, _ = trap
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", iterations=1))  # too few steps to escape
    multi = plan_multistart(planner, init, scene, seeds=3, scale=0.5, generator=generator(0))
    assert not multi.feasible.item() and multi.num_feasible.item() == 0
    assert multi.cost[0] == multi.all.cost[:, -1].min()


def test_multistart_escapes_where_a_single_chomp_plan_collides(trap):
    robot, init, scene, planner, single, multi = trap
    free, _ = tgo.collision_check(robot, scene, init)
    assert not free.item()
    assert not single.collision_free.item() and single.min_clearance.item() < -0.2  # stuck deep inside
    assert multi.feasible.item() and multi.best_seed.item() != 0
    assert multi.all.min_clearance[multi.best_seed].item() > 0
    traj = multi.trajectory
    assert torch.equal(traj[:, 0], init[:, 0]) and torch.equal(traj[:, -1], init[:, -1])
    assert robot.within_limits(traj).all()


def test_demos_mode(setup):
    robot, guide = setup
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS))
    N = guide.mean_q.shape[1]
    # init = the demo mean: seed 0 is mean_q itself
    starts = multistart_initial(planner, guide.mean_q, guide, 4, 0.2, generator(), "demos")
    assert torch.equal(starts[0], guide.mean_q[0])
    # another start and goal: mean_q is moved onto them linearly, the ends are exact
    init = straight_line(guide.mean_q[0, 0] + 0.1, guide.mean_q[0, -1] - 0.1, N)
    starts = multistart_initial(planner, init, guide, 4, 0.2, generator(), "demos")
    assert torch.equal(starts[:, 0], init[0, 0].expand(4, -1)) and torch.equal(starts[:, -1], init[0, -1].expand(4, -1))
    assert torch.allclose(starts[0, 1:-1] - guide.mean_q[0, 1:-1], torch.linspace(0.1, -0.1, N, dtype=torch.float64)[1:-1, None].expand(-1, 3))
    # the tgo metric (KᵀWK) lets the perturbation bend most where the demos vary most
    delta = smooth_perturbations(planner, guide.mean_q, 2, 0.2, guide, generator())
    chomp = smooth_perturbations(tgo.Planner(robot, tgo.PlannerConfig(method="chomp")), guide.mean_q, 2, 0.2, guide, generator())
    assert not torch.allclose(delta, chomp)
    with pytest.raises(ValueError, match="needs a guide"):
        multistart_initial(planner, init, None, 4, 0.2, generator(), "demos")


def test_guide_batch_and_errors(setup):
    robot, guide = setup
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="tgo", weights=PLANAR_WEIGHTS, iterations=5))
    guide2 = tgo.ConditionalDistribution.cat([guide, guide])
    scene = obstacle_on_mean(guide, 0.5)
    init = guide.mean_q.expand(2, -1, -1)
    a = plan_multistart(planner, init, scene, guide2, seeds=2, generator=generator())
    b = plan_multistart(planner, init, scene, guide, seeds=2, generator=generator())
    assert torch.allclose(a.all.trajectory, b.all.trajectory, atol=1e-12, rtol=0)
    assert a.best_seed.shape == a.feasible.shape == a.num_feasible.shape == a.cost.shape == (2,)
    with pytest.raises(ValueError, match="unknown mode"):
        plan_multistart(planner, init, scene, guide, mode="random")
    with pytest.raises(ValueError, match="seeds >= 1"):
        plan_multistart(planner, init, scene, guide, seeds=0)
    with pytest.raises(ValueError, match="scale"):
        smooth_perturbations(planner, init, 2, -1.0)


def test_dtype_follows_the_input(trap):
    robot, init, scene, planner, _, _ = trap
    init32 = init.float()
    starts = multistart_initial(planner, init32, None, 3, 0.5, torch.Generator().manual_seed(0))
    assert starts.dtype == torch.float32 and starts.device == init32.device
    assert torch.equal(starts[0], init32[0]) and robot.within_limits(starts).all()
    quick = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", iterations=3))
    res = plan_multistart(quick, init32, scene.to(dtype=torch.float32), seeds=3, scale=0.5, generator=generator(0))
    assert res.trajectory.dtype == torch.float32 and res.cost.dtype == torch.float32


def test_anytime_rounds_stop_at_the_first_feasible_seed(trap):
    """check_every: the trap problem plus an obstacle-free copy. Both have a feasible seed after
    the first round of 10 iterations, so planning stops there (the planner's cap is 60), and
    the flags agree with an independent dense check."""
    robot, init, scene, planner, single, multi = trap
    free = tgo.Scene.spheres(torch.tensor([[5.0, 5.0]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    two = tgo.Scene.stack([scene, free])
    res = plan_multistart(planner, init.expand(2, -1, -1), two, seeds=6, scale=0.5, generator=generator(0), check_every=10)
    assert res.all is None and res.iterations_run == 10 < planner.config.iterations
    assert bool(res.feasible[1]) and bool(res.feasible[0]) == bool(multi.feasible[0])
    ok = (tgo.collision_check(robot, two, res.trajectory)[0]) & robot.within_limits(res.trajectory).all(-1)
    assert torch.equal(ok, res.feasible)
    with pytest.raises(ValueError, match="check_every >= 1"):
        plan_multistart(planner, init, scene, seeds=2, check_every=0)
