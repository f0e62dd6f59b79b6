"""The optimizer's evaluation as one graph: no graph breaks (so no host synchronization inside it),
``compile: true`` equal to eager, and the fall-backs to eager with one warning."""

from __future__ import annotations

import dataclasses
import warnings

import pytest
import torch

import tgo
from tgo.optim import evaluation as evaluation_module
from tgo.optim.cost_term import CostTerm, TermEvaluation
from tgo.experiments.bench.suite import panda_problems

from common import PLANAR_WEIGHTS, obstacle_on_mean, planar_guide


def _planar(method="tgo", **config):
    robot, guide = planar_guide()
    scene = obstacle_on_mean(guide, 0.5)
    init = guide.mean_q.clone()
    cfg = tgo.PlannerConfig(method=method, weights=PLANAR_WEIGHTS, **config)
    return tgo.Planner(robot, cfg), init, scene, guide


def _panda(B=2, obstacles=5, **config):
    robot = tgo.Robot.builtin("panda")
    init, scene = panda_problems(robot, B, 16, obstacles)
    cfg = tgo.PlannerConfig(method="chomp", weights=[1.0, 1000.0, 0.0, 0.0], **config)
    return tgo.Planner(robot, cfg), init, scene, None


def _explain(planner, init, scene, guide, order):
    B = init.shape[0]
    lam = planner.term_weights(None, B, init)
    terms = planner.build_terms(scene, guide, init, lam)
    traj = init + 0.01 * torch.sin(torch.arange(init.numel(), dtype=init.dtype)).reshape(init.shape)
    return torch._dynamo.explain(tgo.Planner.evaluate)(planner, traj, terms, lam, order)


@pytest.mark.parametrize("order", [0, 1, 2])
@pytest.mark.parametrize("case", ["planar_tgo", "planar_chomp_functional", "panda_chomp", "panda_point_cloud"])
def test_the_evaluation_is_one_graph(case, order):
    if case == "planar_tgo":
        args = _planar()
    elif case == "planar_chomp_functional":
        args = _planar("chomp", step="covariant", gradient="functional")
    elif case == "panda_chomp":
        args = _panda()
    else:  # enough obstacle spheres for the point-cloud search (tgo.scene.signed_distance.EXACT_SPHERES)
        args = _panda(obstacles=tgo.scene.signed_distance.EXACT_SPHERES + 4)
    ex = _explain(*args, order)
    reasons = [b.reason for b in ex.break_reasons]
    assert ex.graph_break_count == 0, reasons
    assert ex.graph_count == 1


def test_a_host_sync_is_a_graph_break():
    """The check above can fail: an evaluation with a host synchronization breaks the graph."""

    class Synced(CostTerm):
        name = "synced"

        def __init__(self):
            super().__init__(None)
            self.weight = 1.0

        def evaluate(self, tk, order=1):
            scale = float(tk.traj.abs().max())  # a host sync
            return TermEvaluation(tk.traj.pow(2).sum((1, 2)) / scale, joint_gradient=2 * tk.traj / scale)

    robot, guide = planar_guide()
    planner = tgo.Planner(robot, tgo.PlannerConfig(weights=PLANAR_WEIGHTS), terms=[Synced()])
    ex = _explain(planner, guide.mean_q.clone(), obstacle_on_mean(guide, 0.5), guide, 1)
    assert ex.graph_break_count >= 1


class _HostSyncTerm(CostTerm):
    """A user term that reads a value back to the host (legal eagerly, a graph break compiled)."""

    name = "pull"

    def __init__(self, target: torch.Tensor):
        super().__init__(None)
        self.target = target
        self.weight = 1.0

    def evaluate(self, tk, order=1):
        err = tk.traj - self.target
        if float(err.abs().max()) > 1e6:  # host sync
            raise RuntimeError("unreachable")
        out = TermEvaluation(0.5 * err.pow(2).sum((1, 2)))
        if order >= 1:
            out.joint_gradient = err
        if order >= 2:
            D = err.shape[-1]
            eye = torch.eye(D, dtype=err.dtype).expand(*err.shape[:2], D, D)
            out.curvature = eye[:, None].contiguous()
        return out


def test_a_user_term_that_breaks_the_graph_plans_eagerly_with_one_warning():
    robot, guide = planar_guide()
    scene = obstacle_on_mean(guide, 0.5)
    init = guide.mean_q.clone()
    term = _HostSyncTerm(init.clone())
    cfg = tgo.PlannerConfig(weights=PLANAR_WEIGHTS, iterations=5)
    eager = tgo.Planner(robot, cfg, terms=[term]).plan(init, scene, guide)
    compiled = tgo.Planner(robot, dataclasses.replace(cfg, compile=True), terms=[term])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = compiled.plan(init, scene, guide)
        again = compiled.plan(init, scene, guide)
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(messages) == 1 and "fell back to eager" in messages[0] and "one graph" in messages[0], messages
    for r in (res, again):
        assert torch.equal(r.trajectory, eager.trajectory)
        assert torch.equal(r.status, eager.status)


def test_compile_must_be_a_bool():
    with pytest.raises(ValueError, match="compile"):
        tgo.PlannerConfig(compile="yes")


def _rel(a, b):
    return float((a - b).abs().max() / b.abs().max().clamp_min(1e-300))


@pytest.mark.slow
@pytest.mark.parametrize("case,order", [("planar", 1), ("planar", 2), ("panda", 2)])
def test_compiled_evaluation_equals_eager(case, order):
    """In one process: robots one after the other each get a graph of their own."""
    planner, init, scene, guide = _planar() if case == "planar" else _panda(B=1)
    B = 3
    scene = scene if scene.batch_size == 1 else scene.take(torch.zeros(B, dtype=torch.long))
    traj = init.expand(B, -1, -1) + 0.02 * torch.randn(B, *init.shape[1:], dtype=init.dtype,
                                                       generator=torch.Generator().manual_seed(0))
    traj[:, 0], traj[:, -1] = init[:, 0], init[:, -1]
    lam = planner.term_weights(None, B, traj)
    terms = planner.build_terms(scene, guide, traj, lam)
    fn = evaluation_module.compiled_evaluation(tgo.Planner.evaluate, planner.compile_key(), planner.robot, "cpu")
    ref = planner.evaluate(traj, terms, lam, order)
    for sub in (traj, traj[:2]):  # a second batch size: reused (dynamic), not wrong
        n = sub.shape[0]
        idx = torch.arange(n)
        got = fn(planner, sub, [t.take(idx) if t is not None else None for t in terms], lam[:n], order)
        for g, r in zip(got, ref):
            if r is not None:
                assert _rel(g, r[:n] if r.shape[0] == B else r) < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("step", ["lm", "covariant"])
def test_compiled_plan_equals_eager(step):
    planner, init, scene, guide = _planar(step=step, iterations=60)
    init = init.expand(4, -1, -1).clone()
    init[1:, 1:-1] += 0.05 * torch.randn(3, init.shape[1] - 2, init.shape[2], dtype=init.dtype,
                                         generator=torch.Generator().manual_seed(1))
    eager = planner.plan(init, scene, guide)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no fall-back
        compiled = tgo.Planner(planner.robot, dataclasses.replace(planner.config, compile=True)).plan(init, scene, guide)
    # each evaluation agrees to round-off (above); over a plan those differences grow a little
    assert torch.equal(compiled.status, eager.status)
    assert torch.equal(compiled.iterations, eager.iterations)
    assert _rel(compiled.trajectory, eager.trajectory) < 1e-7
    assert _rel(compiled.cost[:, -1], eager.cost[:, -1]) < 1e-8


@pytest.mark.slow
def test_without_a_working_compiler_plans_eagerly_with_one_warning(monkeypatch):
    import torch._inductor.config as inductor_config

    planner, init, scene, guide = _planar(iterations=3)
    eager = planner.plan(init, scene, guide)
    monkeypatch.setattr(evaluation_module, "_COMPILED", {})
    monkeypatch.setattr(evaluation_module, "_COMPILE_FAILED", set())
    torch._dynamo.reset()
    compiled = tgo.Planner(planner.robot, dataclasses.replace(planner.config, compile=True))
    # inductor's own patch, undone on exit (monkeypatch would delete the setting: cpp is a class)
    with inductor_config.patch({"cpp.cxx": ("/nonexistent/c++",)}), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = compiled.plan(init, scene, guide)
        again = compiled.plan(init, scene, guide)
    torch._dynamo.reset()
    assert inductor_config.cpp.cxx != ("/nonexistent/c++",)  # the compiler setting is back
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(messages) == 1 and "compiling failed on cpu" in messages[0], messages
    for r in (res, again):
        assert torch.equal(r.trajectory, eager.trajectory)
