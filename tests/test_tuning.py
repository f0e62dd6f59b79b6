"""Tests of the CMA-ES weight tuning (tgo.tuning.tuner, scripts/tune.py, the shipped avoidance set).

The fast tests plan with a few iterations of the planner on the shipped avoidance set; the Fit
and Generalisation criteria (from random weights, 5 seeds, L(θ̂) <= 1.1·L(θ*) on the training and
on the held-out scenes) are ``slow``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import tgo
from tgo.tuning.avoidance import AvoidanceSet, planner_config_to_dict
from tgo.tuning.config import TuningConfig
from tgo.tuning.tuner import tune
from tgo.tuning.objective import Objective, trajectory_distance

ROOT = Path(__file__).resolve().parents[1]
FAST_PLANNER = dict(iterations=4, gradient="exact", subsamples=1)
TINY = dict(popsize=4, generations=3, sigma0=0.3)


@pytest.fixture(scope="module")
def data():
    return AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))


@pytest.fixture(scope="module")
def robot():
    return tgo.Robot.builtin("planar3")


@pytest.fixture(scope="module")
def objective(data, robot):
    torch.set_num_threads(1)
    train = data.subset("train")
    return Objective(robot, data.planner_config(**FAST_PLANNER), data.guide(robot), train.demos, train.scenes())


def numpy_distance(a: np.ndarray, b: np.ndarray) -> float:
    d = np.linalg.norm(a - b, axis=-1)
    t = np.linspace(0.0, 1.0, len(d))
    return float(np.sum(0.5 * (d[1:] + d[:-1]) * np.diff(t)))


# ------------------------------------------------------------------ the shipped data set
def test_shipped_avoidance_set(data):
    assert len(data) == 8 and list(data.split).count("train") == 4 and list(data.split).count("heldout") == 4
    assert data.demos.shape == (8, data.num_waypoints, 3) and data.centers.shape[0] == 8
    assert np.isfinite(data.theta_star).all() and data.settings["theta_star"]["obs"] == data.theta_star[1]
    assert data.settings["planner"]["method"] == "tgo" and data.settings["seed"] == 4
    # the phases differ from scene to scene
    phases = [s["phase"] for s in data.settings["scenes"]]
    assert len(set(np.round(phases, 3))) == 8
    # the demonstrations start and end where the guide does
    g = data.guide_demos.mean(0)
    np.testing.assert_allclose(data.demos[:, 0], np.broadcast_to(g[0], (8, 3)), atol=1e-9)
    np.testing.assert_allclose(data.demos[:, -1], np.broadcast_to(g[-1], (8, 3)), atol=1e-9)


def test_avoidance_set_roundtrip_without_pickle(data, tmp_path):
    path = data.save(tmp_path / "a.npz")
    with np.load(path, allow_pickle=False) as f:
        assert all(f[k].dtype != object for k in f.files)
    back = AvoidanceSet.load(path)
    np.testing.assert_array_equal(back.demos, data.demos)
    assert back.settings == data.settings and list(back.split) == list(data.split)


# ------------------------------------------------------------------ the objective
@pytest.mark.parametrize("space", ["ee", "joint"])
def test_objective_equals_numpy(objective, robot, space):
    demos = objective.demos
    rng = np.random.default_rng(0)
    traj = demos + torch.as_tensor(rng.normal(0, 0.01, demos.shape)) * torch.linspace(0, 1, demos.shape[1])[:, None].sin()
    got = trajectory_distance(robot, traj, demos, space).numpy()
    if space == "ee":
        a = robot.kinematic_state(traj).positions[..., 0, :].numpy()
        b = robot.kinematic_state(demos).positions[..., 0, :].numpy()
    else:
        a, b = traj.numpy(), demos.numpy()
    want = [numpy_distance(a[i], b[i]) for i in range(len(a))]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # and L of a candidate is the sum over the demos of that integral of its own plans
    ev = objective.evaluate([[1.0, 500.0, 0.03, 0.05]])
    plans = robot.kinematic_state(ev.trajectories[0]).positions[..., 0, :].numpy()
    dem = robot.kinematic_state(demos).positions[..., 0, :].numpy()
    np.testing.assert_allclose(ev.L[0], sum(numpy_distance(plans[i], dem[i]) for i in range(len(dem))), rtol=1e-12)


@pytest.mark.parametrize("gradient", ["functional", "exact", "autograd"])
def test_batched_generation_equals_per_candidate(data, robot, gradient):
    train = data.subset("train")
    step = "covariant" if gradient == "functional" else None  # the functional gradient is the covariant step's
    objective = Objective(robot, data.planner_config(iterations=6, step=step, gradient=gradient, subsamples=1),
                          data.guide(robot), train.demos, train.scenes())
    thetas = [[1.0, 500.0, 0.03, 0.05], [1.0, 100.0, 0.2, 0.01], [1.0, 2000.0, 0.006, 0.2]]
    batched = objective.evaluate(thetas, batched=True)
    single = objective.evaluate(thetas, batched=False)
    np.testing.assert_allclose(batched.L, single.L, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(batched.trajectories.numpy(), single.trajectories.numpy(), atol=1e-9)
    assert len({round(x, 9) for x in batched.L}) == 3  # the candidates really differ


def test_one_generation_is_one_planner_call(objective, monkeypatch):
    calls = []
    plan = objective.planner.plan

    def spy(init, scene, guide, weights=None, **kw):
        calls.append(tuple(weights.shape))
        return plan(init, scene, guide, weights=weights, **kw)

    monkeypatch.setattr(objective.planner, "plan", spy)
    tune(objective, TuningConfig(popsize=5, generations=2, seed=3), progress=False)
    M = objective.num_demos
    assert calls == [(5 * M, 4), (5 * M, 4)]


# ------------------------------------------------------------------ search space
@pytest.mark.parametrize("fixed", ["smooth", "obs"])
def test_fixed_weight_stays_fixed_and_others_within_bounds(objective, fixed, monkeypatch):
    seen = []
    evaluate = objective.evaluate

    def spy(thetas, batched=True, settings=None):
        seen.append(np.array(thetas))
        return evaluate(thetas, batched, settings)

    monkeypatch.setattr(objective, "evaluate", spy)
    cfg = TuningConfig(fixed=fixed, fixed_value=2.5, popsize=6, generations=3, sigma0=1.0, seed=5, widen=0)
    res = tune(objective, cfg, progress=False)
    thetas = np.concatenate(seen)
    col = tgo.optim.planner_config.TERM_NAMES.index(fixed)
    assert (thetas[:, col] == 2.5).all() and res.theta_best[col] == 2.5
    for j, name in enumerate(tgo.optim.planner_config.TERM_NAMES):
        if name != fixed:
            lo, hi = cfg.bounds[name]
            assert (thetas[:, j] >= lo * (1 - 1e-12)).all() and (thetas[:, j] <= hi * (1 + 1e-12)).all()
    assert res.evaluations == 18 and len(res.L_history) == 3


def test_config_validation():
    with pytest.raises(ValueError, match="seed"):
        TuningConfig(seed=0)
    with pytest.raises(ValueError, match="fixed weight"):
        TuningConfig(fixed="speed")
    with pytest.raises(ValueError, match="bounds"):
        TuningConfig(bounds={"obs": (10, 1), "demo": (0.1, 1), "man": (0.1, 1)})
    with pytest.raises(ValueError, match="outside its bounds"):
        TuningConfig(init=[1.0, 1e6, 0.03, 0.05])


# ------------------------------------------------------------------ robustness
def test_nonfinite_L_becomes_the_penalty_and_is_reported(objective, monkeypatch):
    plan = objective.planner.plan

    def diverging(init, scene, guide, weights=None, **kw):
        res = plan(init, scene, guide, weights=weights, **kw)
        bad = weights[:, 1] > 300  # "diverges" for large λ_obs
        res.trajectory[bad] = float("nan")
        return res

    monkeypatch.setattr(objective.planner, "plan", diverging)
    ev = objective.evaluate([[1.0, 500.0, 0.03, 0.05], [1.0, 100.0, 0.03, 0.05]])
    assert ev.penalized.tolist() == [True, False] and ev.L[0] == objective.penalty and np.isfinite(ev.L).all()
    assert not np.isfinite(ev.raw[0])
    res = tune(objective, TuningConfig(popsize=6, generations=3, sigma0=0.5, seed=2), progress=False)
    assert res.penalties > 0 and res.penalties == sum(res.penalties_history)
    assert res.best_L < objective.penalty and res.theta_best[1] <= 300


def test_a_raising_batch_falls_back_to_per_candidate_penalties(objective, monkeypatch):
    plan = objective.planner.plan

    def fragile(init, scene, guide, weights=None, **kw):
        if (weights[:, 2] > 0.1).any():
            raise RuntimeError("linalg: factorization failed")
        return plan(init, scene, guide, weights=weights, **kw)

    monkeypatch.setattr(objective.planner, "plan", fragile)
    ev = objective.evaluate([[1.0, 500.0, 0.03, 0.05], [1.0, 500.0, 0.3, 0.05]])
    assert ev.penalized.tolist() == [False, True] and ev.L[1] == objective.penalty


def test_missing_scene_is_a_clear_error(data, robot, tmp_path):
    train = data.subset("train")
    guide = data.guide(robot)
    cfg = data.planner_config(**FAST_PLANNER)
    three = train.scenes().take(torch.arange(3))
    with pytest.raises(ValueError, match="demonstration 3 has no scene"):
        Objective(robot, cfg, guide, train.demos, three)
    with pytest.raises(ValueError, match="one obstacle scene per demonstration"):
        AvoidanceSet(train.demos, train.centers[:3], train.radii[:3], train.split, train.guide_demos,
                     train.theta_star, train.settings)
    centers = train.centers.copy()
    centers[2] = np.nan
    with pytest.raises(ValueError, match="demonstration 2 has no scene"):
        AvoidanceSet(train.demos, centers, train.radii, train.split, train.guide_demos, train.theta_star, train.settings)
    # and through a file missing a demo's scene
    path = tmp_path / "broken.npz"
    np.savez(path, version=np.array(1), demos=train.demos, centers=train.centers[:2], radii=train.radii[:2],
             split=train.split, guide_demos=train.guide_demos, theta_star=train.theta_star,
             settings_json=np.array(json.dumps(train.settings)))
    with pytest.raises(ValueError, match="demonstration 2 has no scene"):
        AvoidanceSet.load(path)


class Interrupt(Exception):
    pass


def test_resume_continues_from_the_last_generation(objective, data, tmp_path):
    cfg = TuningConfig(popsize=4, generations=5, seed=11, sigma0=0.3)
    full = tune(objective, cfg, checkpoint=tmp_path / "full.json", progress=False)

    def stop_after_2(gen, info):
        if gen == 2:
            raise Interrupt

    ckpt = tmp_path / "part.json"
    with pytest.raises(Interrupt):
        tune(objective, cfg, checkpoint=ckpt, progress=False, callback=stop_after_2)
    state = json.loads(ckpt.read_text())
    assert state["generation"] == 2 and len(state["z"]) == 2 and state["seed"] == 11
    assert np.asarray(state["C"]).shape == (3, 3) and state["sigma"] > 0
    evaluated = []
    resumed = tune(objective, cfg, checkpoint=ckpt, progress=False, callback=lambda g, i: evaluated.append(g))
    assert resumed.resumed_from == 2 and evaluated == [3, 4, 5]
    assert resumed.L_history == full.L_history and resumed.best_L == full.best_L
    np.testing.assert_array_equal(resumed.theta_best, full.theta_best)
    assert resumed.mean_history == full.mean_history and resumed.evaluations == full.evaluations
    # other settings, or another objective, with the same checkpoint: refused
    with pytest.raises(ValueError, match="other settings"):
        tune(objective, TuningConfig(popsize=4, generations=5, seed=12), checkpoint=ckpt, progress=False)
    other = Objective(objective.robot, data.planner_config(**{**FAST_PLANNER, "iterations": 5}), objective.guide,
                      objective.demos, objective.scenes)
    with pytest.raises(ValueError, match="other settings"):
        tune(other, cfg, checkpoint=ckpt, progress=False)


def test_seeded_runs_are_reproducible(objective):
    a = tune(objective, TuningConfig(seed=7, **TINY), progress=False)
    b = tune(objective, TuningConfig(seed=7, **TINY), progress=False)
    c = tune(objective, TuningConfig(seed=8, **TINY), progress=False)
    assert a.L_history == b.L_history and a.mean_history == b.mean_history
    np.testing.assert_array_equal(a.theta_best, b.theta_best)
    assert a.mean_history != c.mean_history
    assert not Path("outcmaes").exists()


# ------------------------------------------------------------------ the Hydra app
KEYS = {"L_history", "theta_best", "best_L", "L_theta_star", "heldout_L", "heldout_L_theta_star", "evaluations",
        "wall_time_s", "penalties"}


def run_script(script, args, cwd):
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def test_script_end_to_end(tmp_path):
    from tgo.viz.blueprint import read_blueprint
    from tgo.viz.recording import read_recording

    out = tmp_path / "run"
    args = [f"hydra.run.dir={out}", "popsize=3", "generations=2", "planner.iterations=3", "planner.gradient=exact",
            "planner.subsamples=1", "seed=3"]
    run_script("tune.py", args, tmp_path)
    m = json.loads((out / "metrics.json").read_text())
    assert KEYS <= set(m) and len(m["L_history"]) == 2 and m["evaluations"] == 6 and m["resumed_from"] == 0
    assert m["L_theta_star"] > 0 and m["heldout_L"] > 0 and m["heldout_L_theta_star"] > 0
    w = yaml.safe_load((out / "tuned_weights.yaml").read_text())
    assert set(w) == {"smooth", "obs", "demo", "man"} and w["smooth"] == 1.0
    assert yaml.safe_load((out / "weights" / "tuned.yaml").read_text()) == w
    np.testing.assert_allclose([w[k] for k in ("smooth", "obs", "demo", "man")], m["theta_best"])
    assert (out / "convergence.png").stat().st_size > 0 and (out / "checkpoint.json").is_file()
    info = read_recording(out / "tuning.rrd")
    assert {"world/train/0/demonstration", "world/train/0/tuned", "world/train/0/obstacles",
            "world/heldout/3/theta_star"} <= set(info["entities"])
    bp = read_blueprint(out / "tuning.rrd")
    assert [(v["kind"], v["name"]) for v in bp["views"]][1:] == [("TimeSeries", "L(θ) per generation")]
    assert bp["views"][0]["kind"] == "2D" and bp["views"][1]["contents"] == ["costs/tuning/best_of_generation",
                                                                             "costs/tuning/best_so_far"]
    # the same run dir again: resumes from the checkpoint (nothing left to plan but the final evaluation)
    run_script("tune.py", args, tmp_path)
    m2 = json.loads((out / "metrics.json").read_text())
    assert m2["resumed_from"] == 2 and m2["L_history"] == m["L_history"] and m2["theta_best"] == m["theta_best"]
    # planar.py accepts the tuned weights
    pout = tmp_path / "planar"
    run_script("planar.py", ["--config-dir", str(out), "weights=tuned", f"hydra.run.dir={pout}", "waypoints=20",
                             "optimizer.iterations=3", "compare=false", "rerun=false", "figures=false"], tmp_path)
    pm = json.loads((pout / "metrics.json").read_text())
    assert pm["weights"] == pytest.approx(w)


@pytest.mark.slow
def test_generator_reproduces_the_shipped_set(data, tmp_path):
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import make_planar_avoidance
    finally:
        sys.path.pop(0)
    made = make_planar_avoidance.make(seed=4)
    for k in ("demos", "centers", "radii", "guide_demos", "theta_star"):
        np.testing.assert_allclose(getattr(made, k), getattr(data, k), rtol=0, atol=1e-12)
    assert list(made.split) == list(data.split)
    # the settings to round-off (their floats are diagnostics of the expert's plans); a planner
    # setting added since the set was made must be at its default, which plans the same
    made_settings = dict(made.settings)
    planner = dict(made_settings.pop("planner"))
    defaults = planner_config_to_dict(tgo.PlannerConfig())
    for key in set(planner) - set(data.settings["planner"]):
        assert planner.pop(key) == defaults[key], key
    assert planner == data.settings["planner"]
    assert_close_tree(made_settings, {k: v for k, v in data.settings.items() if k != "planner"})


def assert_close_tree(a, b, path="settings"):
    """Nested dicts/lists equal, floats within 1e-12 absolute or 1e-9 relative."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            assert_close_tree(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_close_tree(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


# ------------------------------------------------------------------ the Fit criterion
@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_fit_from_random_weights(data, robot, seed):
    torch.set_num_threads(1)
    train = data.subset("train")
    obj = Objective(robot, data.planner_config(), data.guide(robot), train.demos, train.scenes())
    star = obj.evaluate([data.theta_star]).L[0]
    res = tune(obj, TuningConfig(seed=seed), progress=False)  # the defaults: popsize 10, 20 generations
    assert res.penalties == 0
    assert res.best_L <= 1.1 * star, (res.best_L / star, res.theta_best)
    # Generalisation: the tuned weights on the held-out scenes, against the expert's own
    held = data.subset("heldout")
    hobj = Objective(robot, data.planner_config(), data.guide(robot), held.demos, held.scenes())
    ratio = hobj.evaluate([res.theta_best, data.theta_star]).L
    assert ratio[0] <= 1.1 * ratio[1], (ratio[0] / ratio[1], res.theta_best)


# ------------------------------------------------------------------ demonstrations tgo's planner did not make
@pytest.mark.slow
def test_tuning_imitates_an_independent_demonstrator(tmp_path):
    """On the planar set whose avoiding demonstrations come from tgo.experiments.demonstrator (no
    θ*), the weights and margins tuned by the script imitate the held-out demonstrations at most
    0.7x as badly as the experiments' default configuration, and within 1.1x of the best of a 3^5
    grid chosen on the held-out scenes themselves; whatever ends on a bound is in the report."""
    out = tmp_path / "run"
    args = [f"hydra.run.dir={out}", f"dataset={tgo.data_path('planar_avoidance_independent.npz')}", "search=margins",
            "grid=3", "seed=1", "rerun=false", "figures=false", "progress=false"]
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "tune.py"), *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=2400)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["theta_star"] is None and m["penalties"] == 0
    assert set(m["searched"]) == {"obs", "demo", "man", "min_margin", "margin_scale"}
    assert len(m["grid"]["L"]) == 3 ** 5
    assert m["ratio_heldout_default"] <= 0.7, m["ratio_heldout_default"]
    assert m["ratio_heldout_grid"] <= 1.1, m["ratio_heldout_grid"]
    for b in m["on_bound"]:  # reported, in metrics.json with its sensitivity verdict and in one printed line
        assert b["name"] in m["sensitivity"] and b["name"] in proc.stdout
