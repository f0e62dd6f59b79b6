"""The same computations on CUDA and on the CPU (skipped without a GPU; scripts/gpu_check.sh runs
them when a GPU machine is lent). Everything follows the inputs' device: no code changes."""

import numpy as np
import pytest
import torch

import tgo
from tgo.linalg.banded import BandedCholesky
from tgo.optim.metric import metric_band

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def test_kinematics_and_vjp_on_cuda_equal_cpu():
    robot = tgo.Robot.builtin("panda")
    q = robot.lower + (robot.upper - robot.lower) * torch.rand(500, 7, dtype=torch.float64)
    g = torch.randn(500, robot.num_body_spheres + 1, 3, dtype=torch.float64)
    cpu = robot.kinematic_state(q)
    gpu = robot.kinematic_state(q.cuda())
    assert gpu.positions.is_cuda
    assert torch.allclose(gpu.positions.cpu(), cpu.positions, atol=1e-12)
    assert torch.allclose(gpu.vjp(g.cuda()).cpu(), cpu.vjp(g), atol=1e-10)
    assert torch.allclose(gpu.jacobians().cpu(), cpu.jacobians(), atol=1e-12)


def test_banded_solve_on_cuda_equals_cpu():
    w = 0.01 + torch.rand(64, 130, dtype=torch.float64)
    band = metric_band(w, 130)
    b = torch.randn(64, 128, 7, dtype=torch.float64)
    x = BandedCholesky(band).solve(b)
    xg = BandedCholesky(band.cuda()).solve(b.cuda())
    assert torch.allclose(xg.cpu(), x, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("gradient,trials", [("functional", 1), ("exact", 1), ("exact", 3)])
def test_planar_plan_on_cuda_equals_cpu(gradient, trials):
    from tgo.tuning.avoidance import AvoidanceSet

    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin(data.robot)
    step = "covariant" if gradient == "functional" else None  # the functional gradient is the covariant step's
    planner = tgo.Planner(robot, data.planner_config(step=step, gradient=gradient, iterations=15, trials_per_round=trials))
    res = {}
    for dev in ("cpu", "cuda"):
        guide = data.guide(robot, device=dev)
        init = guide.mean_q.expand(len(data), -1, -1).contiguous()
        res[dev] = planner.plan(init, data.scenes(device=dev), guide, tgo.Weights(*data.theta_star))
    assert res["cuda"].trajectory.is_cuda
    assert (res["cuda"].trajectory.cpu() - res["cpu"].trajectory).abs().max() < 1e-8
    assert torch.equal(res["cuda"].collision_free.cpu(), res["cpu"].collision_free)


def test_panda_batched_plan_on_cuda_float32():
    from tgo.experiments.bench.suite import panda_problems

    robot = tgo.Robot.builtin("panda")
    init, scene = panda_problems(robot, 32, 32, 20, dtype=torch.float32, device="cuda")
    cfg = tgo.PlannerConfig(method="chomp", iterations=20, step_size=1e-3, max_backtracks=20, subsamples=2, gradient="exact")
    r = tgo.Planner(robot, cfg).plan(init, scene)
    assert r.trajectory.is_cuda and r.trajectory.dtype == torch.float32
    assert torch.isfinite(r.trajectory).all() and r.within_limits.all()
    assert (r.cost[:, -1] <= r.cost[:, 0]).all()


def test_compiled_evaluation_on_cuda_equals_eager_across_replays():
    """compile: true on CUDA: one graph captured as a CUDA graph (mode="reduce-overhead"); its
    outputs are copies, so a result survives the next replay."""
    from common import PLANAR_WEIGHTS, obstacle_on_mean, planar_guide
    from tgo.optim.evaluation import compiled_evaluation

    robot, guide = planar_guide()
    scene = obstacle_on_mean(guide, 0.5).to(device="cuda")
    guide = guide.to(device="cuda")
    planner = tgo.Planner(robot, tgo.PlannerConfig(weights=PLANAR_WEIGHTS))
    init = guide.mean_q.expand(3, -1, -1).clone()
    init[:, 1:-1] += 0.02 * torch.randn_like(init[:, 1:-1])
    lam = planner.term_weights(None, 3, init)
    terms = planner.build_terms(scene, guide, init, lam)
    fn = compiled_evaluation(tgo.Planner.evaluate, planner.compile_key(), planner.robot, "cuda")
    ref = planner.evaluate(init, terms, lam, 2)
    first = fn(planner, init, terms, lam, 2)
    second = fn(planner, init * 1.0001, terms, lam, 2)  # a replay must not overwrite `first`
    for a, r in zip(first, ref):
        if r is not None:
            assert float((a - r).abs().max() / r.abs().max()) < 1e-12
    assert not torch.equal(first.gradient, second.gradient)


def test_compiled_plan_on_cuda_equals_eager():
    import dataclasses

    from common import PLANAR_WEIGHTS, obstacle_on_mean, planar_guide

    robot, guide = planar_guide()
    scene = obstacle_on_mean(guide, 0.5).to(device="cuda")
    guide = guide.to(device="cuda")
    cfg = tgo.PlannerConfig(weights=PLANAR_WEIGHTS, iterations=40)
    init = guide.mean_q.clone()
    eager = tgo.Planner(robot, cfg).plan(init, scene, guide)
    comp = tgo.Planner(robot, dataclasses.replace(cfg, compile=True)).plan(init, scene, guide)
    assert torch.equal(comp.status, eager.status) and torch.equal(comp.iterations, eager.iterations)
    assert float((comp.trajectory - eager.trajectory).abs().max()) < 1e-7


def test_broad_phase_on_cuda_equals_cpu():
    rng = np.random.default_rng(0)
    c = torch.tensor(rng.uniform([0.0, -0.5, 0.0], [1.5, 0.5, 0.02], size=(6000, 3)))
    scene = tgo.Scene.spheres(c, torch.full((6000,), 0.01, dtype=torch.float64)).broad_phase(0.04)
    assert "cell_slots" in scene.primitives["sphere"]
    q = torch.rand(1, 2000, 3, dtype=torch.float64) * torch.tensor([1.6, 1.1, 0.3], dtype=torch.float64)
    d, g = scene.signed_distance(q)
    dc, gc = scene.to(device="cuda").signed_distance(q.cuda())
    within = d < 0.04
    torch.testing.assert_close(dc.cpu()[within], d[within], rtol=0, atol=1e-5)
