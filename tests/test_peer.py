"""The PyRoki peer planner (optional extra ``peer``): PyRoki sees exactly tgo's arm, body
spheres and obstacle, and a short PyRoki/jaxls solve of the planar problem keeps tgo's start
and goal."""

import json

import numpy as np
import pytest
import torch

pytest.importorskip("pyroki")
pytest.importorskip("jaxls")

import tgo
from tgo.experiments.config import PlanarConfig, compose
from tgo.experiments.bench.peer import (
    obstacle_geometry,
    plan_planar_pyroki,
    pyroki_available,
    pyroki_body_centers,
    pyroki_model,
)
from tgo.experiments.planar import build_problems
from tgo.optim.plan_quality import smoothness
from tgo.scene.collision_check import collision_check


def _problem(scene):
    cfg = compose(PlanarConfig, "planar", {"scene": scene})
    robot = tgo.Robot.builtin("planar3")
    return robot, build_problems(cfg, robot, torch.float64, torch.device("cpu"))


def test_available():
    assert pyroki_available()


def test_pyroki_body_spheres_are_tgos():
    robot = tgo.Robot.builtin("planar3")
    model = pyroki_model(robot)  # the model plan_planar_pyroki solves with
    gen = torch.Generator().manual_seed(0)
    lo, hi = robot.lower, robot.upper
    q = lo + (hi - lo) * torch.rand(5, robot.dof, generator=gen, dtype=torch.float64)
    q = torch.cat([q, torch.zeros(1, robot.dof, dtype=torch.float64)])
    want = robot.kinematic_state(q).positions[:, 1:].numpy()  # (6, U, 2), tgo's body spheres
    got = pyroki_body_centers(model, q.numpy())
    assert got.shape == want.shape == (6, robot.num_body_spheres, 2)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)
    radii = np.asarray(model.collision.coll.radius)[model.sphere_index]
    np.testing.assert_allclose(radii, robot.body_radii.numpy(), atol=1e-12, rtol=0)
    # the arm stays in the plane
    geom = model.collision.at_config(model.robot, q.numpy())
    assert np.abs(np.asarray(geom.pose.translation())[..., 2]).max() < 1e-9


def test_obstacle_is_tgos_circle():
    _, (_, _, _, scene, info, _) = _problem("late")
    obs = obstacle_geometry(scene)
    centre = np.asarray(obs.pose.translation())
    np.testing.assert_allclose(centre[:, :2], np.asarray([info[0]["center"]]), atol=1e-12)
    assert np.all(centre[:, 2] == 0.0)
    np.testing.assert_allclose(np.asarray(obs.radius), [info[0]["radius"]])


@pytest.mark.slow
def test_small_plan_keeps_start_and_goal():
    _, (_, _, _, _, _, init) = _problem("early")
    out = plan_planar_pyroki("early", max_iterations=5, repeats=1)
    json.dumps(out)  # JSON-able
    traj = np.asarray(out["trajectory"])
    assert traj.shape == tuple(init.shape[1:]) == (60, 3)
    assert np.all(np.isfinite(traj))
    np.testing.assert_array_equal(traj[0], init[0, 0].numpy())
    np.testing.assert_array_equal(traj[-1], init[0, -1].numpy())
    assert 0 < out["iterations"] <= 5
    assert out["dtype"] == "float64"
    assert isinstance(out["converged"], bool) and isinstance(out["collision_free"], bool)
    for key in ("compile_s", "solve_s", "min_clearance", "smoothness"):
        assert np.isfinite(out[key])
    assert out["solve_s"] > 0 and out["compile_s"] > 0
    # the judge's numbers are tgo's own, on the returned trajectory
    t = torch.as_tensor(traj)[None]
    _, clearance = collision_check(tgo.Robot.builtin("planar3"), _problem("early")[1][3], t, resolution=10)
    assert out["min_clearance"] == pytest.approx(float(clearance[0]), abs=1e-12)
    assert out["smoothness"] == pytest.approx(float(smoothness(t)[0]), rel=1e-12)
    # a few LM steps already reduce jaxls' cost
    assert out["cost_final"] < out["cost_initial"]


@pytest.mark.slow
def test_pyroki_at_its_own_defaults_runs_in_float32_in_its_own_process():
    """The "defaults" variant (JAX's float32, jaxls' default linear solver) runs in a process of
    its own, so this process keeps its precision, and is judged by tgo's check as the others."""
    import jax

    from tgo.experiments.bench.peer import PEER_VARIANTS, plan_in_subprocess

    before = bool(jax.config.read("jax_enable_x64"))
    out = plan_in_subprocess("early", "defaults", max_iterations=5, repeats=1)
    assert bool(jax.config.read("jax_enable_x64")) == before
    assert out["variant"] == "defaults" and out["dtype"] == "float32"
    assert out["settings"]["linear_solver"] == PEER_VARIANTS["defaults"]["linear_solver"] == "conjugate_gradient"
    assert out["settings"]["precision"] == "float32" and 0 < out["iterations"] <= 5
    assert "trajectory" not in out and out["cost_final"] < out["cost_initial"]
    with pytest.raises(ValueError, match="variant"):
        plan_in_subprocess("early", "fastest")
