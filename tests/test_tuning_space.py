"""Tests of the tuner's search space (tgo.tuning.space), its widening past a bound, the
sensitivity report and grid (tgo.tuning.report), and the objective's per-candidate settings
and chunked planner calls (tgo.tuning.objective).

The search tests run CMA-ES on closed-form objectives whose minimiser is known, so what they
check (the box widening, what ends on a bound, the verdicts) does not depend on the planner."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import tgo
from tgo.tuning.avoidance import AvoidanceSet
from tgo.optim.planner_config import TERM_NAMES
from tgo.tuning.config import TuningConfig
from tgo.tuning.tuner import tune
from tgo.tuning.objective import CandidateScores, Objective, problems_that_fit
from tgo.tuning.report import grid_search, sensitivity
from tgo.tuning.space import Parameter, SearchSpace

FAST = dict(iterations=6, subsamples=1)


# ------------------------------------------------------------------ parameters
def test_decode_is_the_closed_form_and_encode_inverts_it():
    p = Parameter("obs", 30.0, 3000.0, "log")
    z = np.array([0.0, 0.25, 0.5, 1.0])
    np.testing.assert_allclose(p.decode(z), [30.0, 30.0 * 100 ** 0.25, 300.0, 3000.0], rtol=1e-14)
    np.testing.assert_allclose(p.encode(p.decode(z)), z, atol=1e-14)
    q = Parameter("min_margin", 0.01, 0.15, "linear")
    np.testing.assert_allclose(q.decode(z), 0.01 + 0.14 * z, rtol=1e-14)
    np.testing.assert_allclose(q.decode([-0.5, 1.5]), [0.01, 0.15])  # clipped to the box


@pytest.mark.parametrize("args, match", [
    (("speed", 1, 2), "cannot search 'speed'"),
    (("iterations", 10, 20), "cannot search 'iterations'"),  # an integer setting
    (("obs", 0.0, 10.0, "log"), "linear scale"),
    (("obs", 10.0, 1.0), "lo < hi"),
    (("min_margin", 0.0, 0.1, "linear"), "leave its range"),  # min_margin > 0
    (("metric_floor", 0.1, 2.0, "linear"), "leave its range"),  # metric_floor <= 1
    (("margin_scale", -1.0, 1.0, "linear"), "leave its range"),
    (("obs", 1.0, 10.0, "cubic"), "scale"),
])
def test_bad_parameters_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        Parameter(*args)


def test_widening_moves_a_bound_out_within_the_settings_limits():
    assert Parameter("obs", 30, 3000).widened("high") == Parameter("obs", 30, 30000)
    assert Parameter("obs", 30, 3000).widened("low") == Parameter("obs", 3, 3000)
    assert Parameter("min_margin", 0.01, 0.15, "linear").widened("high").high == pytest.approx(0.29)
    # min_margin > 0: a tenth of the way to the open limit, never onto it
    assert Parameter("min_margin", 0.01, 0.15, "linear").widened("low").low == pytest.approx(0.001)
    # margin_scale >= 0 is its own limit: nothing to widen
    assert Parameter("margin_scale", 0.0, 5.0, "linear").widened("low") is None
    assert Parameter("margin_scale", 1.0, 5.0, "linear").widened("low").low == 0.0
    assert Parameter("metric_floor", 0.1, 0.8, "linear").widened("high").high == 1.0  # <= 1


def test_search_space_decodes_weights_settings_and_fixed_values():
    space = SearchSpace([Parameter("demo", 0.01, 1.0), Parameter("min_margin", 0.02, 0.1, "linear"),
                         Parameter("obs", 10.0, 1000.0)], fixed={"smooth": 2.0, "man": 0.0})
    c = space.decode([[0.5, 0.5, 1.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(c.weights, [[2.0, 1000.0, 0.1, 0.0], [2.0, 10.0, 0.01, 0.0]])
    np.testing.assert_allclose(c.settings["min_margin"], [0.06, 0.1])
    assert space.values([0.5, 0.5, 1.0]) == pytest.approx({"smooth": 2.0, "obs": 1000.0, "demo": 0.1, "man": 0.0,
                                                           "min_margin": 0.06})
    assert space.on_bounds([0.5, 0.995, 0.0]) == {"min_margin": "high", "obs": "low"}
    assert SearchSpace.from_dict(space.to_dict()) == space
    with pytest.raises(ValueError, match="either searched or fixed"):
        SearchSpace([Parameter("obs", 1, 10)], fixed={"smooth": 1.0})


def test_tuning_config_builds_the_space_from_bounds_scales_and_hold():
    cfg = TuningConfig(bounds={"obs": (30, 3000), "demo": (0.005, 0.5), "min_margin": (0.01, 0.15),
                               "margin_scale": (0, 4)}, hold={"man": 0.0})
    assert cfg.searched == ["obs", "demo", "min_margin", "margin_scale"]
    assert [p.scale for p in cfg.space.parameters] == ["log", "log", "linear", "linear"]
    assert cfg.space.fixed == {"smooth": 1.0, "man": 0.0}
    with pytest.raises(ValueError, match="no bounds for the searched weight 'man'"):
        TuningConfig(bounds={"obs": (30, 3000), "demo": (0.005, 0.5)})
    with pytest.raises(ValueError, match="scales: 'k_w2' is not searched"):
        TuningConfig(scales={"k_w2": "log"})
    with pytest.raises(ValueError, match="outside its bounds"):
        TuningConfig(bounds={**cfg.bounds}, hold={"man": 0.0}, init={"min_margin": 0.5})


# ------------------------------------------------------------------ searches on closed forms
class Quadratic:
    """A stand-in for :class:`Objective` whose L is a closed form of the candidates' values:
    Σ_j a·(u_j − u*_j)² + 1, with u = log10 for weights and centimetres for settings;
    ``flat`` names parameters L does not depend on. It counts its calls."""

    space, penalty, num_demos = "ee", 1e3, 1

    def __init__(self, optimum: dict, flat=(), scale=1.0):
        self.optimum, self.flat, self.scale, self.calls = optimum, set(flat), scale, 0

    def fingerprint(self) -> str:
        return json.dumps([self.optimum, sorted(self.flat)])

    def value(self, name, v):
        return np.log10(v) if name in TERM_NAMES else 100.0 * np.asarray(v)

    def evaluate(self, thetas, batched=True, settings=None):
        self.calls += 1
        w = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
        L = np.ones(len(w))
        for name, best in self.optimum.items():
            if name in self.flat:
                continue
            v = w[:, TERM_NAMES.index(name)] if name in TERM_NAMES else np.asarray(settings[name])
            L = L + self.scale * (self.value(name, v) - self.value(name, best)) ** 2
        C = len(w)
        return CandidateScores(L=L, raw=L, per_demo=L[:, None], penalized=np.zeros(C, bool), trajectories=torch.zeros(C, 1, 2, 1),
                          collision_free=np.ones((C, 1), bool))


BOX = {"obs": (30.0, 3000.0), "demo": (0.005, 0.5), "min_margin": (0.01, 0.15)}


def test_a_bound_the_best_point_ends_on_widens_and_the_search_goes_on(tmp_path):
    f = Quadratic({"obs": 2.0e4, "demo": 0.05, "min_margin": 0.08})  # obs lies beyond the box
    cfg = TuningConfig(bounds=BOX, hold={"man": 0.0}, popsize=8, generations=15, seed=3, widen=2)
    res = tune(f, cfg, progress=False)
    assert len(res.widenings) >= 1 and res.widenings[0]["sides"] == {"obs": "high"}
    assert res.space["parameters"]["obs"]["high"] >= 3.0e4
    assert res.values_best["obs"] == pytest.approx(2.0e4, rel=0.1) and res.on_bound == []
    assert res.values_best["min_margin"] == pytest.approx(0.08, abs=0.005)
    # no widening allowed: it ends on the bound and says so
    stuck = tune(f, TuningConfig(bounds=BOX, hold={"man": 0.0}, popsize=8, generations=15, seed=3, widen=0),
                 progress=False)
    assert stuck.widenings == []
    assert [(b["name"], b["side"], b["limit"]) for b in stuck.on_bound] == [("obs", "high", False)]
    assert stuck.on_bound[0]["bound"] == 3000.0 and stuck.on_bound[0]["value"] == pytest.approx(3000.0, rel=0.05)


def test_a_settings_own_limit_is_reported_not_widened():
    f = Quadratic({"obs": 300.0, "demo": 0.05, "margin_scale": -1.0})  # margin_scale >= 0 holds it at 0
    cfg = TuningConfig(bounds={"obs": (30, 3000), "demo": (0.005, 0.5), "margin_scale": (0.0, 5.0)}, hold={"man": 0.0},
                       popsize=8, generations=12, seed=2)
    res = tune(f, cfg, progress=False)
    assert res.widenings == []
    assert [(b["name"], b["side"], b["limit"]) for b in res.on_bound] == [("margin_scale", "low", True)]


def test_resume_after_a_widening_ends_as_an_uninterrupted_run(tmp_path):
    f = Quadratic({"obs": 2.0e4, "demo": 0.05, "min_margin": 0.08})
    cfg = TuningConfig(bounds=BOX, hold={"man": 0.0}, popsize=6, generations=6, seed=4, widen=1, widen_generations=4)
    full = tune(f, cfg, checkpoint=tmp_path / "full.json", progress=False)
    assert len(full.widenings) == 1 and full.generations == 10

    class Stop(Exception):
        pass

    def stop(gen, info):
        if gen == 8:
            raise Stop

    with pytest.raises(Stop):
        tune(f, cfg, checkpoint=tmp_path / "part.json", progress=False, callback=stop)
    state = json.loads((tmp_path / "part.json").read_text())
    assert len(state["rounds"]) == 2 and state["generation"] == 8
    back = tune(f, cfg, checkpoint=tmp_path / "part.json", progress=False)
    assert back.resumed_from == 8 and back.L_history == full.L_history and back.values_best == full.values_best
    assert back.widenings == full.widenings and back.space == full.space


def test_sensitivity_tells_determined_from_undetermined_and_one_sided():
    space = SearchSpace([Parameter("obs", 30, 3000), Parameter("demo", 0.005, 0.5),
                         Parameter("min_margin", 0.01, 0.15, "linear")], {"smooth": 1.0, "man": 0.0})
    f = Quadratic({"obs": 300.0, "demo": 0.05, "min_margin": 0.08}, flat={"demo"})
    best = {"smooth": 1.0, "obs": 300.0, "demo": 0.05, "man": 0.0, "min_margin": 0.08}
    r = sensitivity(f, space, best, step=0.1)
    assert f.calls == 1  # one batched call for all 2k + 1 points
    assert r["obs"]["verdict"] == "determined" and r["demo"]["verdict"] == "undetermined"
    # obs one step (0.2 decade) up: L = 1 + 0.2², a closed form
    assert r["obs"]["rise"][1] == pytest.approx(0.04) and r["min_margin"]["rise"][0] == pytest.approx(1.4 ** 2) and r["obs"]["values"][1] == pytest.approx(300 * 10 ** 0.2)
    # at a box edge only one side exists: a rise there bounds the value on one side
    edge = dict(best, min_margin=0.15)
    r2 = sensitivity(Quadratic({"obs": 300.0, "demo": 0.05, "min_margin": 0.3}), space, edge)
    assert r2["min_margin"]["values"][1] is None and r2["min_margin"]["verdict"] == "bounded on one side"
    # a step that lowers L: the point is not a minimum along that axis
    r3 = sensitivity(Quadratic({"obs": 300.0, "demo": 0.05, "min_margin": 0.12}), space, best)
    assert r3["min_margin"]["verdict"] == "not at a minimum" and r3["min_margin"]["rise"][1] < 0


def test_grid_search_finds_the_grid_point_of_the_closed_form():
    space = SearchSpace([Parameter("obs", 10, 1000), Parameter("margin_scale", 0.0, 2.0, "linear")],
                        {"smooth": 1.0, "demo": 0.1, "man": 0.0})
    f = Quadratic({"obs": 90.0, "margin_scale": 1.6})
    g = grid_search(f, space, points=5, chunk=7)
    assert len(g.values) == 25 and f.calls == 4  # 25 points in calls of 7
    assert g.best_values["obs"] == pytest.approx(100.0) and g.best_values["margin_scale"] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="at least 2"):
        grid_search(f, space, points=1)


# ------------------------------------------------------------------ the objective on the planner
@pytest.fixture(scope="module")
def planar():
    torch.set_num_threads(1)
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin("planar3")
    train = data.subset("train")
    return data, robot, Objective(robot, data.planner_config(**FAST), data.guide(robot), train.demos, train.scenes())


THETAS = [[1.0, 500.0, 0.03, 0.05], [1.0, 100.0, 0.2, 0.0], [1.0, 2000.0, 0.01, 0.0]]
SETTINGS = {"min_margin": [0.03, 0.08, 0.05], "margin_scale": [1.0, 0.0, 2.5]}


def test_per_candidate_settings_equal_plans_with_those_configs(planar):
    data, robot, obj = planar
    ev = obj.evaluate(THETAS, settings=SETTINGS)
    for c in range(3):
        cfg = data.planner_config(**FAST, **{k: v[c] for k, v in SETTINGS.items()})
        one = obj.with_config(cfg).evaluate([THETAS[c]])
        np.testing.assert_allclose(ev.trajectories[c].numpy(), one.trajectories[0].numpy(), atol=1e-9)
        assert ev.L[c] == pytest.approx(one.L[0], rel=1e-9)
    assert len({round(x, 6) for x in ev.L}) == 3


def test_a_loop_setting_plans_each_candidate_with_its_own_planner(planar):
    data, robot, obj = planar
    ev = obj.evaluate(THETAS[:2], settings={"damping": [1.0, 30.0], "min_margin": [0.03, 0.06]})
    for c, (damping, margin) in enumerate(((1.0, 0.03), (30.0, 0.06))):
        one = obj.with_config(data.planner_config(**FAST, damping=damping, min_margin=margin)).evaluate([THETAS[c]])
        np.testing.assert_allclose(ev.trajectories[c].numpy(), one.trajectories[0].numpy(), atol=1e-9)
    with pytest.raises(ValueError, match="damping"):
        obj.evaluate(THETAS[:1], settings={"damping": [-1.0]})


def test_chunked_calls_give_the_same_plans(planar, monkeypatch):
    data, robot, obj = planar
    whole = obj.evaluate(THETAS, settings=SETTINGS)
    chunked = Objective(robot, obj.config, obj.guide, obj.demos, obj.scenes, max_problems=5)
    sizes = []
    plan = chunked.planner.plan

    def spy(init, *a, **kw):
        sizes.append(init.shape[0])
        return plan(init, *a, **kw)

    monkeypatch.setattr(chunked.planner, "plan", spy)
    ev = chunked.evaluate(THETAS, settings=SETTINGS)
    assert sizes == [5, 5, 2]  # 3 candidates x 4 scenes
    np.testing.assert_allclose(ev.trajectories.numpy(), whole.trajectories.numpy(), atol=1e-9)
    np.testing.assert_allclose(ev.L, whole.L, rtol=1e-9)


def test_a_call_that_runs_out_of_memory_is_split(planar, monkeypatch):
    data, robot, obj = planar
    whole = obj.evaluate(THETAS)
    small = obj.with_config(obj.config)
    plan = small.planner.plan
    sizes = []

    def tight(init, *a, **kw):
        sizes.append(init.shape[0])
        if init.shape[0] > 3:
            raise torch.OutOfMemoryError("CUDA out of memory (simulated)")
        return plan(init, *a, **kw)

    monkeypatch.setattr(small.planner, "plan", tight)
    ev = small.evaluate(THETAS)
    assert sizes == [12, 6, 3, 3, 3, 3]
    np.testing.assert_allclose(ev.trajectories.numpy(), whole.trajectories.numpy(), atol=1e-9)


def test_problems_that_fit_follow_the_free_memory(planar, monkeypatch):
    data, robot, obj = planar
    import tgo.tuning.objective as module

    monkeypatch.setattr(module, "_free_memory", lambda device: 4 << 30)
    n = problems_that_fit(robot, 40, 2, obj.scenes)
    per_problem = 8 * 8 * 79 * 29 * (1 + 3 * 2 * 3 + 16)  # samples 79, U + 1 = 29 points, K = 1
    assert n == int(0.25 * (4 << 30) // per_problem)
    monkeypatch.setattr(module, "_free_memory", lambda device: 1000)
    assert problems_that_fit(robot, 40, 2, obj.scenes) == 1
