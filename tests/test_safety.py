"""Numerical safety of the planner: non-finite costs and gradients, bad inputs, the callback.

Non-finite values are injected by a :class:`tgo.Planner` subclass whose ``evaluate`` poisons
the cost and/or gradient of chosen problems of a batch (recognised by their fixed start row,
since the optimizer evaluates sub-batches of the problems still searching), either in a
region of trajectory space the optimizer wants to cross or after a number of evaluations.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import tgo

DT = torch.float64
N = 16
NAN, INF = float("nan"), float("inf")


@pytest.fixture(scope="module")
def robot():
    return tgo.Robot.builtin("planar3")


@pytest.fixture(scope="module")
def guide(robot):
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(N)
    return tgo.TrajectoryDistribution(robot, demos).condition()


def problems(robot, B: int = 6, seed: int = 7):
    """B straight-line problems with distinct starts, each with a circle on its initial path
    (so the optimizer has to move the trajectory away from the initial one)."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.lower.numpy(), robot.upper.numpy()
    start = rng.uniform(lo + 0.3, hi - 0.3, size=(B, robot.dof))
    goal = np.clip(start + rng.uniform(-1.2, 1.2, size=(B, robot.dof)), lo, hi)
    s = np.linspace(0.0, 1.0, N)[None, :, None]
    init = torch.as_tensor(start[:, None] + s * (goal - start)[:, None])
    x = robot.kinematic_state(init).positions[:, N // 2, 1 + 18]  # a body sphere on link 2, mid-path
    scenes = [tgo.Scene.spheres(x[b : b + 1], torch.tensor([0.12], dtype=DT)) for b in range(B)]
    return init, scenes


def config(method: str, **kw) -> tgo.PlannerConfig:
    kw.setdefault("iterations", 40)
    return tgo.PlannerConfig(method=method, weights=tgo.Weights(1.0, 1000.0, 0.1, 0.0), check_resolution=10, **kw)


STEPS = ("lm", "covariant")


class Poisoned(tgo.Planner):
    """Replaces the cost (``cost``: a value such as NaN/±inf, or None) and/or puts a NaN into the
    gradient (``grad_nan``) of the problems whose start row is one of ``starts`` (their index in
    ``starts`` is the key of ``deviation`` / ``after``), where:

    * ``deviation[k]`` given: an interior waypoint lies more than that (rad) from ``init[k]``;
    * ``after[k]`` given: the problem has been evaluated more than that many times."""

    def __init__(self, robot, cfg, starts, init=None, cost=None, grad_nan=False, deviation=None, after=None):
        super().__init__(robot, cfg)
        self.starts, self.init = starts, init
        self.cost, self.grad_nan = cost, grad_nan
        self.deviation, self.after = deviation or {}, after or {}
        self.count = torch.zeros(len(starts), dtype=torch.long)
        self.poisoned = 0  # evaluations poisoned, over all problems

    def evaluate(self, traj, terms, weights, order=1, check=False):
        C, vals, g, H = super().evaluate(traj, terms, weights, order, check)
        match = (traj[:, None, 0] == self.starts[None]).all(-1)  # (b, K)
        bad = torch.zeros(traj.shape[0], dtype=torch.bool)
        for row, col in match.nonzero().tolist():
            self.count[col] += 1
            hit = False
            if col in self.deviation:
                hit |= bool((traj[row, 1:-1] - self.init[col, 1:-1]).abs().max() > self.deviation[col])
            if col in self.after:
                hit |= int(self.count[col]) > self.after[col]
            bad[row] = hit
        self.poisoned += int(bad.sum())
        if self.cost is not None:
            C = torch.where(bad, torch.full_like(C, self.cost), C)
        if self.grad_nan and g is not None:
            g = g.clone()
            g[bad, N // 2, 0] = NAN
        return tgo.optim.evaluation.Evaluation(C, vals, g, H)


def max_deviation(traj: torch.Tensor, init: torch.Tensor) -> torch.Tensor:
    return (traj[:, 1:-1] - init[:, 1:-1]).abs().flatten(1).amax(1)


def assert_safe(res: tgo.PlanResult) -> None:
    """Finite everywhere, non-increasing cost, and the returned trajectory is the lowest-cost
    iterate of the recorded history (which holds finite iterates only)."""
    assert torch.isfinite(res.trajectory).all() and torch.isfinite(res.min_clearance).all()
    assert torch.isfinite(res.cost).all() and all(torch.isfinite(v).all() for v in res.term_costs.values())
    assert (torch.diff(res.cost, dim=1) <= 0).all()
    assert res.history is not None and torch.isfinite(res.history).all()
    best = res.cost.argmin(1)
    for b in range(res.trajectory.shape[0]):
        assert torch.equal(res.trajectory[b], res.history[b, best[b]])
        assert torch.equal(res.trajectory[b], res.history[b, -1])
        assert res.cost[b, best[b]] == res.cost[b, -1]


def rerun_cost(planner, res, scene, guide, weights=None):
    """The (unpoisoned) cost of the returned trajectories, evaluated afresh."""
    clean = tgo.Planner(planner.robot, planner.config)
    lam = clean.term_weights(weights, res.trajectory.shape[0], res.trajectory)
    terms = clean.build_terms(scene, guide, res.trajectory, lam)
    return clean.evaluate(res.trajectory, terms, lam, order=0).total


# ---------------------------------------------------------------------- non-finite trial costs
@pytest.mark.parametrize("method,step", [("chomp", "lm"), ("tgo", "lm"), ("chomp", "covariant")])
def test_nonfinite_cost_region_is_backed_off(robot, guide, method, step):
    """Problems 1 (NaN), 3 (+inf) and 4 (−inf) get a non-finite cost beyond half the deviation
    their clean plan reaches: they stop at the edge, flagged; the others are untouched."""
    init, scenes = problems(robot)
    scene = tgo.Scene.stack(scenes)
    g = guide if method == "tgo" else None
    cfg = config(method, step=step)
    clean = tgo.Planner(robot, cfg).plan(init, scene, g, record=True)
    assert not clean.backed_off.any()
    reach = max_deviation(clean.trajectory, init)
    affected = {1: NAN, 3: INF, 4: -INF}
    results = {}
    for k, value in affected.items():
        assert reach[k] > 0.05  # the optimizer wants to cross the region's boundary
        planner = Poisoned(robot, cfg, init[:, 0], init, cost=value, deviation={k: 0.5 * float(reach[k])})
        res = planner.plan(init, scene, g, record=True)
        results[k] = res
        assert planner.poisoned > 0
        expected = torch.zeros(len(scenes), dtype=torch.bool)
        expected[k] = True
        assert torch.equal(res.backed_off, expected)
        assert_safe(res)
        # the poisoned problem never accepted an iterate inside the region, and ended elsewhere
        assert (max_deviation(res.history[k], init[k].expand_as(res.history[k])) <= 0.5 * reach[k]).all()
        assert (res.trajectory[k] - clean.trajectory[k]).abs().max() > 1e-3
        # its reported cost is the true (finite) cost of the returned trajectory
        torch.testing.assert_close(res.cost[:, -1], rerun_cost(planner, res, scene, g), rtol=1e-12, atol=0)
        # every other problem of the batch plans exactly as in the clean run
        others = torch.arange(len(scenes)) != k
        assert (res.trajectory[others] - clean.trajectory[others]).abs().max() <= 1e-12
        assert torch.equal(res.iterations[others], clean.iterations[others])
        assert torch.equal(res.cost[others, -1], clean.cost[others, -1])
    # the unaffected problems give the same result when planned alone
    for b in (0, 2, 5):
        alone = tgo.Planner(robot, cfg).plan(init[b : b + 1], scenes[b], g)
        assert (alone.trajectory[0] - results[1].trajectory[b]).abs().max() <= 1e-12
        assert alone.iterations[0] == results[1].iterations[b] and not alone.backed_off[0]


@pytest.mark.parametrize("step", STEPS)
def test_several_affected_problems_in_one_batch(robot, step):
    """NaN for problems 0 and 2, +inf for 5 after a few evaluations each (one call): exactly those
    three are flagged and end backed off; each one's trajectory is an iterate of the clean run
    from before its plan ended (everything before the poison is identical)."""
    init, scenes = problems(robot)
    scene = tgo.Scene.stack(scenes)
    cfg = config("chomp", step=step)
    clean = tgo.Planner(robot, cfg).plan(init, scene, record=True)
    planner = Poisoned(robot, cfg, init[:, 0], cost=NAN, after={0: 3, 2: 6, 5: 1})
    planner_inf = Poisoned(robot, cfg, init[:, 0], cost=INF, after={5: 1})
    res = planner.plan(init, scene, record=True)
    expected = torch.tensor([True, False, True, False, False, True])
    assert torch.equal(res.backed_off, expected)
    assert res.status_names[5] == "backed_off"  # NaN from its first trial on
    assert_safe(res)
    T = clean.history.shape[1]
    for b in range(len(scenes)):
        if expected[b]:
            k = next(k for k in range(T) if torch.equal(res.trajectory[b], clean.history[b, k]))
            assert k < T - 1 and torch.equal(res.cost[b, -1], clean.cost[b, k])
            assert int(res.iterations[b]) < int(clean.iterations[b])
            # stopped by the poison, never "converged": backed off where every trial of its last
            # streak met NaN, stalled where one of them was finite (and rejected)
            assert res.status_names[b] in ("backed_off", "stalled")
        else:
            assert torch.equal(res.trajectory[b], clean.trajectory[b])
            assert res.status_names[b] == clean.status_names[b]
    res_inf = planner_inf.plan(init, scene, record=True)
    assert torch.equal(res_inf.backed_off, torch.tensor([False] * 5 + [True]))
    assert torch.equal(res_inf.trajectory[5], res.trajectory[5])
    assert_safe(res_inf)


class NanThenWorse(Poisoned):
    """After ``after[k]`` evaluations of problem k: one NaN cost, then a finite cost far above
    any the plan reached (every later trial is rejected, but not for a non-finite value)."""

    def evaluate(self, traj, terms, weights, order=1, check=False):
        ev = super().evaluate(traj, terms, weights, order, check)
        match = (traj[:, None, 0] == self.starts[None]).all(-1)  # (b, K)
        C = ev.total.clone()
        for row, col in match.nonzero().tolist():
            if col in self.after and int(self.count[col]) > self.after[col] + 1:
                C[row] = 1e6
        return tgo.optim.evaluation.Evaluation(C, ev.values, ev.gradient, ev.curvature)


@pytest.mark.parametrize("step", STEPS)
def test_a_stall_is_backed_off_only_when_every_trial_of_it_was_nonfinite(robot, step):
    """Problem 0 meets one NaN trial, and every trial after it is finite but worse: it is
    stalled (a non-finite value was met, so ``backed_off`` flags it, but the stall is not on
    non-finite values). Problem 2 meets NaN in every trial it makes: backed off."""
    init, scenes = problems(robot, B=3)
    scene = tgo.Scene.stack(scenes)
    cfg = config("chomp", step=step)
    worse = NanThenWorse(robot, cfg, init[:, 0], cost=NAN, after={0: 3}).plan(init, scene, record=True)
    assert worse.status_names[0] == "stalled" and bool(worse.backed_off[0])
    assert not worse.backed_off[1:].any()
    assert_safe(worse)
    nan = Poisoned(robot, cfg, init[:, 0], cost=NAN, after={2: 1}).plan(init, scene, record=True)
    assert nan.status_names[2] == "backed_off" and bool(nan.backed_off[2])


def test_nonfinite_cost_with_large_steps(robot):
    """Large step sizes (η up to 100, growing ×4 after every success) walk into the poisoned
    region at once; the line search backs off (η halves until the trial is finite; 20 halvings
    allowed, so it can get back from η = 20 to steps that stay outside the region) and the
    poisoned problems still make progress up to the region's edge."""
    init, scenes = problems(robot, B=3)
    scene = tgo.Scene.stack(scenes)
    cfg = config("chomp", step_size=20.0, max_step_size=100.0, step_growth=4.0, max_backtracks=20)
    clean = tgo.Planner(robot, cfg).plan(init, scene)
    reach = max_deviation(clean.trajectory, init)
    assert (reach > 0.1).all()
    edge = {0: 0.5 * float(reach[0]), 2: 0.5 * float(reach[2])}
    planner = Poisoned(robot, cfg, init[:, 0], init, cost=NAN, deviation=edge)
    res = planner.plan(init, scene, record=True)
    assert torch.equal(res.backed_off, torch.tensor([True, False, True]))
    assert_safe(res)
    for b, limit in edge.items():
        assert res.cost[b, -1] < res.cost[b, 0]  # progress despite the rejected trials
        dev = max_deviation(res.history[b], init[b].expand_as(res.history[b]))
        assert (dev <= limit).all() and dev[-1] > 0.5 * limit
    assert (res.trajectory[1] - clean.trajectory[1]).abs().max() <= 1e-12


# ---------------------------------------------------------------------- NaN gradients
def test_nan_gradient_at_finite_cost_is_rejected(robot, guide):
    """A finite cost with a NaN gradient beyond half the clean deviation: the trial is rejected
    like a non-finite cost; trajectory finite, flagged, others unchanged."""
    init, scenes = problems(robot)
    scene = tgo.Scene.stack(scenes)
    cfg = config("tgo")
    clean = tgo.Planner(robot, cfg).plan(init, scene, guide)
    reach = max_deviation(clean.trajectory, init)
    planner = Poisoned(robot, cfg, init[:, 0], init, grad_nan=True, deviation={2: 0.5 * float(reach[2])})
    res = planner.plan(init, scene, guide, record=True)
    assert planner.poisoned > 0
    assert torch.equal(res.backed_off, torch.arange(6) == 2)
    assert_safe(res)
    assert (max_deviation(res.history[2], init[2].expand_as(res.history[2])) <= 0.5 * reach[2]).all()
    others = torch.arange(6) != 2
    assert (res.trajectory[others] - clean.trajectory[others]).abs().max() <= 1e-12


@pytest.mark.parametrize("step", STEPS)
def test_nan_gradient_at_the_initial_trajectory(robot, step):
    """A NaN gradient from the first evaluation on (finite costs): no step can be taken, the
    problem returns its (projected) initial trajectory, flagged and backed off, with a finite cost."""
    init, scenes = problems(robot, B=3)
    scene = tgo.Scene.stack(scenes)
    cfg = config("chomp", step=step)
    planner = Poisoned(robot, cfg, init[:, 0], grad_nan=True, after={1: 0})
    res = planner.plan(init, scene, record=True)
    assert torch.equal(res.backed_off, torch.tensor([False, True, False]))
    assert_safe(res)
    assert torch.equal(res.trajectory[1], init[1]) and res.iterations[1] == 0
    assert res.status_names[1] == "backed_off" and not res.converged[1]
    clean = tgo.Planner(robot, cfg).plan(init, scene)
    assert torch.equal(res.cost[1, -1], clean.cost[1, 0])
    assert (res.trajectory[[0, 2]] - clean.trajectory[[0, 2]]).abs().max() <= 1e-12


# ---------------------------------------------------------------------- invalid inputs
@pytest.mark.parametrize("value", [NAN, INF, -INF])
@pytest.mark.parametrize("where", ["interior", "start"])
def test_nonfinite_initial_trajectory_raises(robot, value, where):
    init, scenes = problems(robot, B=2)
    init = init.clone()
    init[1, N // 2 if where == "interior" else 0, 1] = value
    with pytest.raises(ValueError, match=r"initial trajectory: expected finite values, got NaN or inf"):
        tgo.Planner(robot, config("chomp")).plan(init, tgo.Scene.stack(scenes))


@pytest.mark.parametrize("value", [NAN, INF])
def test_nonfinite_initial_cost_raises(robot, value):
    """A non-finite cost at the initial trajectory is an input error, not something to back
    off from: the message names the problem and the term values."""
    init, scenes = problems(robot, B=3)
    planner = Poisoned(robot, config("chomp"), init[:, 0], cost=value, after={2: 0})
    with pytest.raises(ValueError, match=r"initial trajectory: the cost is not finite \(problem 2: .*smooth.*obs"):
        planner.plan(init, tgo.Scene.stack(scenes))


def test_nonfinite_guide_raises(robot, guide):
    """A corrupted guide (NaN precision) gives a NaN demonstration cost at the start."""
    init, scenes = problems(robot, B=2)
    bad = guide.index(0)
    bad.prec_ee = bad.prec_ee.clone()
    bad.prec_ee[0, 3] = NAN
    with pytest.raises(ValueError, match=r"the cost is not finite \(problem 0: .*check the guide distribution"):
        tgo.Planner(robot, config("tgo")).plan(init, tgo.Scene.stack(scenes), bad)


# ---------------------------------------------------------------------- the callback
@pytest.mark.parametrize("step", STEPS)
def test_callback_once_per_pass(robot, guide, step):
    """The callback runs after every pass of the loop (an iteration of the covariant step, one
    trial of the LM step) with the costs and which problems are still active."""
    init, scenes = problems(robot, B=4)
    calls = []

    def callback(iteration, cost, active):
        calls.append((iteration, cost.clone(), active.clone()))

    cfg = config("tgo", iterations=25, step=step)
    res = tgo.Planner(robot, cfg).plan(init, tgo.Scene.stack(scenes), guide, callback=callback)
    T = res.cost.shape[1] - 1
    cap = 25 if step == "covariant" else 25 * (cfg.max_backtracks + 1)
    assert [c[0] for c in calls] == list(range(1, T + 1)) and 1 <= T <= cap
    for it, cost, active in calls:
        assert cost.shape == (4,) and cost.dtype == DT and torch.equal(cost, res.cost[:, it])
        assert active.shape == (4,) and active.dtype == torch.bool
    actives = torch.stack([c[2] for c in calls])  # (T, B)
    assert (actives[1:] <= actives[:-1]).all()  # a problem that stopped stays stopped
    assert not actives[-1].any() and (res.status >= 0).all()  # every plan ended with a status
    # problem b takes part in iteration 1 and in every iteration after a call that saw it active
    took_part = 1 + actives[:-1].sum(0)
    assert (res.iterations <= took_part).all()
    if step == "covariant":  # every iteration but possibly the last steps
        assert (res.iterations >= took_part - 1).all()
    if T < cap:
        assert not actives[-1].any()  # the loop ends early only when every problem stopped
    if step == "lm":  # one evaluation per pass it took part in, plus the initial one
        assert torch.equal(res.evaluations, 1 + took_part)

    calls.clear()
    res = tgo.Planner(robot, config("chomp", iterations=0, step=step)).plan(init, tgo.Scene.stack(scenes), callback=callback)
    assert calls == [] and res.status_names == ["max_iterations"] * 4


@pytest.mark.parametrize("step", STEPS)
def test_callback_sees_backed_off_problems_stop(robot, step):
    """With a poisoned problem the callback still runs once per pass and shows it inactive
    from the pass where it ran out of finite trial steps."""
    init, scenes = problems(robot, B=3)
    calls = []
    planner = Poisoned(robot, config("chomp", step=step), init[:, 0], cost=NAN, after={0: 2})
    res = planner.plan(init, tgo.Scene.stack(scenes), callback=lambda i, c, a: calls.append((i, a.clone())))
    assert [i for i, _ in calls] == list(range(1, res.cost.shape[1]))
    assert res.backed_off.tolist() == [True, False, False]
    stopped = next(i for i, a in calls if not a[0])
    if step == "covariant":  # the iteration whose whole line search met NaN
        assert stopped == int(res.iterations[0]) + 1
    else:  # one pass per trial, each rejected, until the damping passed max_damping
        assert stopped == int(res.evaluations[0]) - 1
    # its first trial was finite and rejected, every later one NaN: the NaN is flagged (backed_off
    # above), but the stall is not on non-finite values alone
    assert res.status_names[0] == "stalled"


@pytest.mark.parametrize("trials", [2, 3])
def test_trials_after_the_taken_one_do_not_count(robot, trials):
    """With several step sizes per line-search round, the ones after the first that passes count
    as never tried: a NaN there must not flag the problem or change its plan. The poison is a
    band of small deviations from the initial trajectory, which in one iteration only the trial
    steps smaller than the taken one reach (the one-at-a-time search never evaluates them)."""
    init, scenes = problems(robot, B=3)
    scene = tgo.Scene.stack(scenes)
    clean = tgo.Planner(robot, config("chomp", iterations=1, step="covariant")).plan(init, scene, record=True)
    first = max_deviation(clean.trajectory, init)  # deviation after the accepted step
    assert (first > 0).all()

    class Band(Poisoned):
        def evaluate(self, traj, terms, weights, order=1, check=False):
            C, vals, g, H = tgo.Planner.evaluate(self, traj, terms, weights, order, check)
            k = (traj[:, None, 0] == self.starts[None]).all(-1).long().argmax(1)  # problem of each row
            dev = max_deviation(traj, self.init[k])
            bad = (dev > 0) & (dev < 0.75 * first[k])
            self.poisoned += int(bad.sum())
            return tgo.optim.evaluation.Evaluation(torch.where(bad, torch.full_like(C, NAN), C), vals, g, H)

    sequential = Band(robot, config("chomp", iterations=1, step="covariant"), init[:, 0], init)
    ref = sequential.plan(init, scene, record=True)
    batched = Band(robot, config("chomp", iterations=1, trials_per_round=trials, step="covariant"), init[:, 0], init)
    res = batched.plan(init, scene, record=True)
    assert sequential.poisoned == 0 and batched.poisoned > 0  # only the batched search saw the band
    assert not bool(res.backed_off.any())
    assert torch.equal(res.trajectory, clean.trajectory) and torch.equal(res.cost, clean.cost)
    assert torch.equal(ref.trajectory, clean.trajectory)
    assert_safe(res)
