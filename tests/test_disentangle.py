"""The Panda rope-disentangling experiment: the demonstration set and its generator, conditioning,
the shipped point-cloud scenes, the winding metric, the Hydra config and the script end to end.
The full-size plans (tgo succeeding in both scenes) are marked slow."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf.errors import ConfigAttributeError, ValidationError

import tgo
from tgo.experiments.disentangle.demos import DemonstrationModel
from tgo.experiments.disentangle.experiment import fit_model, run
from tgo.experiments.disentangle.demos import (CAN_HEIGHT, DEMO_HOME, LOOP_CLEARANCE, LOOP_RADIUS, demo_task_path, load_demos,
                                               make_demos, track_poses)
from tgo.experiments.disentangle.scenes import build_scene, estimate_can_position, load_scene_files
from tgo.experiments.disentangle.task import phase_masks, winding_turns
from tgo.experiments.disentangle.config import register
from tgo.viz.blueprint import read_blueprint
from tgo.viz.recording import read_recording
from config_errors import assert_composition_fails

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "conf")
PLANAR_KEYS = {"planner", "scene", "collision_free", "joint_limits_ok", "min_clearance_m", "smoothness", "deviation",
               "deviation_profile", "deviation_thirds", "iterations", "wall_time_s"}
TASK_KEYS = {"winding_turns", "success", "deviation_loop", "deviation_end", "end_error_m"}
TINY = ["waypoints=32", "optimizer.iterations=3", "voxel.resolution=0.04"]

register()


@pytest.fixture(scope="module")
def panda():
    return tgo.Robot.builtin("panda")


@pytest.fixture(scope="module")
def demos():
    return load_demos()


@pytest.fixture(scope="module")
def model(demos, panda):
    """The default pipeline (relative DTW, N = 64) conditioned on scene mid's can; condition
    ``model.dist`` on other cans (the alignment does not depend on the context)."""
    return fit_model(demos, panda, [[0.5, 0.02, 0.015]], waypoints=64)


def composed(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("disentangle", overrides=overrides)


@pytest.mark.parametrize("overrides, folder", [([], "mid_tgo"), (["panda_scene=end", "planner=chomp"], "end_chomp")])
def test_run_folder_is_named_scene_planner_time(overrides, folder):
    """The run folder is outputs/disentangle/<scene>_<planner>_<time> (the choices' names, not
    their Enum reprs); a sweep's subfolders are named by the overrides."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("disentangle", overrides=overrides, return_hydra_config=True)
        run_dir, subdir = cfg.hydra.run.dir, cfg.hydra.sweep.subdir
    assert re.fullmatch(rf"outputs/disentangle/{folder}_\d{{8}}-\d{{6}}", run_dir), run_dir
    assert subdir == ",".join(sorted(overrides)), subdir


def test_shipped_demonstrations(demos, panda):
    assert demos.num_demos == 8 and demos.dof == 7 and demos.contexts.shape == (8, 3)
    assert len(set(demos.lengths)) > 4  # durations differ: DTW has work to do
    meta = demos.metadata
    assert meta["robot"] == "panda" and len(meta["loop_start"]) == 8 and meta["ik_max_error_m"] < 1e-4
    home = torch.tensor(DEMO_HOME, dtype=torch.float64)
    for q, c, ls, le in zip(demos.trajectories, demos.contexts, meta["loop_start"], meta["loop_end"]):
        q = torch.as_tensor(np.array(q))
        assert torch.allclose(q[0], home, atol=1e-6)
        assert bool(panda.within_limits(q).all())
        assert (q.diff(dim=0).abs().max() < 0.1)  # continuous joint trajectories (warm-started IK)
        x = panda.end_effector(q)[0]
        loop = x[ls:le]
        turns = winding_turns(loop[None], torch.tensor(c[None, :2]))
        assert abs(float(turns) - 1.0) < 0.02  # one counter-clockwise loop around the can axis
        r = (loop[:, :2] - torch.tensor(c[:2])).norm(dim=-1)
        assert (r - LOOP_RADIUS).abs().max() < 0.015
        assert float((loop[:, 2] - (c[2] + CAN_HEIGHT + LOOP_CLEARANCE)).abs().max()) < 0.015


def test_generator_is_seeded_and_ik_tracks_the_path(panda):
    a, b = make_demos(num=2, seed=11, robot=panda), make_demos(num=2, seed=11, robot=panda)
    for qa, qb in zip(a.trajectories, b.trajectories):
        assert np.array_equal(qa, qb)
    path, ls, le = demo_task_path([0.5, 0.0, 0.02], np.random.default_rng(0), panda.end_effector(torch.tensor(DEMO_HOME))[0].numpy(), 120)
    assert 0 < ls < le < 120 and path.shape == (120, 3)
    R = panda.link_frames(torch.tensor(DEMO_HOME))["panda_hand_tcp"][:3, :3].numpy()
    q, err = track_poses(panda, path, R, DEMO_HOME)
    assert err < 1e-4
    frames = panda.link_frames(torch.as_tensor(q))["panda_hand_tcp"]
    assert (frames[:, :3, :3] - torch.as_tensor(R)).abs().max() < 1e-4  # the hand keeps pointing down


@pytest.mark.slow
def test_shipped_demonstrations_are_reproduced_by_the_script(demos, tmp_path):
    out = tmp_path / "demos.npz"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_panda_demos.py"), "--out", str(out)], check=True, timeout=600)
    again = tgo.Demonstrations.load(out)
    for a, b in zip(demos.trajectories, again.trajectories):
        assert np.allclose(a, b, atol=1e-9)
    assert np.array_equal(demos.contexts, again.contexts)


def test_conditional_spread_is_small_in_the_loop_and_large_at_the_end(model, panda):
    cond = model.dist.condition(torch.tensor([[0.5, 0.02, 0.015], [0.47, -0.06, 0.03]], dtype=torch.float64))
    g = DemonstrationModel(model.demos, model.dist, cond, model.loop)
    assert g.cond.mean_q.shape == (2, 64, 7)
    masks = phase_masks(64, g.loop)
    std = g.cond.cov_ee_raw.diagonal(dim1=-2, dim2=-1).amax(-1).sqrt()  # (B, N)
    assert float(std[:, masks["loop"]].max()) < 0.006
    assert float(std[:, -1].min()) > 0.04
    assert float(std[:, masks["end"]].mean()) > 5 * float(std[:, masks["loop"]].mean())
    # conditioning moves the prediction with the can: the loop is centred on the new can axis
    for b, c in enumerate(([0.5, 0.02], [0.47, -0.06])):
        loop = g.cond.mean_ee[b, masks["loop"]]
        r = (loop[:, :2] - torch.tensor(c, dtype=torch.float64)).norm(dim=-1)
        assert (r - LOOP_RADIUS).abs().max() < 0.02
    # the joint-space prediction reaches the predicted end
    end = panda.end_effector(g.cond.mean_q[:, -1])[0]
    assert float((end - g.cond.mean_ee[:, -1]).norm(dim=-1).max()) < 0.05


def test_relative_dtw_keeps_the_loop_that_joint_dtw_warps(demos, panda, model):
    """DTW on joint trajectories matches offset loops (different cans) at the wrong phases, and the
    prediction's loop shrinks; DTW on the TCP path relative to the can keeps it."""
    out = {}
    for features in ("relative", "joints"):
        g = model if features == "relative" else fit_model(demos, panda, [[0.5, 0.02, 0.015]], waypoints=64, features=features)
        loop = phase_masks(64, g.loop)["loop"]
        radius = (g.cond.mean_ee[0, loop, :2] - torch.tensor([0.5, 0.02], dtype=torch.float64)).norm(dim=-1)
        std = g.cond.cov_ee_raw[0, loop].diagonal(dim1=-2, dim2=-1).amax(-1).sqrt()
        out[features] = (float(radius.min()), float(std.max()))
        assert set(g.demos.lengths) == {64}
    assert out["relative"][0] > 0.09 and out["relative"][1] < 0.004
    assert out["joints"][0] < 0.08 and out["joints"][1] > 0.006


def test_winding_metric():
    t = torch.linspace(0, 1, 200, dtype=torch.float64)
    axis = torch.tensor([[0.5, 0.1]], dtype=torch.float64)
    circle = torch.stack([0.5 + 0.1 * torch.cos(2 * math.pi * t), 0.1 + 0.1 * torch.sin(2 * math.pi * t), t], -1)[None]
    assert abs(float(winding_turns(circle, axis)) - 1.0) < 1e-9
    assert abs(float(winding_turns(circle.flip(1), axis)) + 1.0) < 1e-9
    half = circle[:, :100]
    assert abs(float(winding_turns(half, axis)) - 99 / 199) < 1e-9
    line = torch.stack([0.3 + 0.4 * t, torch.full_like(t, 0.3), t], -1)[None]  # passes beside the axis
    assert abs(float(winding_turns(line, axis))) < 0.4


def test_shipped_scenes(panda, model):
    for name in ("mid", "end"):
        cfg = composed([f"panda_scene={name}"])
        can, obs = load_scene_files(cfg.panda_scene.can_cloud, cfg.panda_scene.obstacle_cloud)
        assert len(can) > 500 and len(obs) > 1000
        assert np.allclose(estimate_can_position(can), cfg.panda_scene.can, atol=0.006)  # the "Kinect" context
        sd = build_scene(can, obs, 0.02)
        d, _ = sd.scene.signed_distance(torch.as_tensor(np.concatenate([can, obs]))[None])
        assert (d <= 0).all()  # the sphere sets cover the clouds
        g = DemonstrationModel(model.demos, model.dist, model.dist.condition(torch.tensor([list(cfg.panda_scene.can)], dtype=torch.float64)), model.loop)
        free, clearance = tgo.collision_check(panda, sd.scene, g.cond.mean_q)
        assert not bool(free) and float(clearance) < -0.02  # the prediction collides: avoiding is needed
        ends = g.cond.mean_q[0, [0, -1]]
        assert float(tgo.configuration_clearance(panda, sd.scene, ends[None]).min()) > 0.03  # but start and goal are free
        x = panda.kinematic_state(g.cond.mean_q, validate=False).positions[0, :, 1:]
        dd, _ = sd.scene.signed_distance(x[None])
        hit = ((dd[0] - panda.radii(x)).amin(-1) < 0).numpy()  # where along the motion the prediction collides
        phase = np.linspace(0, 1, 64)[hit]
        if name == "mid":
            assert g.loop[0] < phase.min() and phase.max() < g.loop[1]  # inside the loop only
        else:
            assert phase.min() > g.loop[1]  # only after the loop


@pytest.mark.parametrize("planner", ["tgo", "chomp"])
@pytest.mark.parametrize("scene", ["mid", "end", "random"])
def test_every_config_choice_composes(planner, scene):
    cfg = composed([f"planner={planner}", f"panda_scene={scene}"])
    assert cfg.planner.method.value == planner and cfg.panda_scene.kind.value == scene


@pytest.mark.parametrize("override, error, message, cause, cause_message", [
    ("panda_scene.kind=middle", ConfigCompositionException, "Error merging override panda_scene.kind=middle",
     ValidationError, r"Invalid value 'middle', expected one of \[mid, end, random\]"),
    ("optimizer.iterations=lots", ConfigCompositionException, "Error merging override optimizer.iterations=lots",
     ValidationError, "Value 'lots' of type 'str' could not be converted to Integer"),
    ("no_such_key=1", ConfigCompositionException, "Could not override 'no_such_key'",
     ConfigAttributeError, "Key 'no_such_key' not in 'DisentangleConfig'"),
    ("panda_scene=nowhere", MissingConfigException, "Could not find 'panda_scene/nowhere'", None, None),
])
def test_bad_config_values_fail_clearly(override, error, message, cause, cause_message):
    assert_composition_fails(composed, override, error, message, cause, cause_message)


def test_random_benchmark_mode_runs_small(tmp_path):
    cfg = composed(["panda_scene=random", "panda_scene.trials=2", "panda_scene.batch=1", "rerun=false", "figures=false",
                    "timing.enabled=true", *TINY])
    metrics = run(cfg, tmp_path, progress=False)
    assert (TASK_KEYS | PLANAR_KEYS) <= set(metrics)
    assert len(metrics["success"]) == 2 and metrics["layouts"] == ["mid", "end"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {"success_rate", "success_rate_mid", "success_rate_end"} <= set(summary["tgo"]) and "chomp" in summary
    # the first trial's plans, timed
    assert set(metrics["timed"]) == {"tgo", "chomp"}
    for m, timed in metrics["timed"].items():
        assert (tmp_path / "timed" / m / "trajectory.csv").is_file()
        assert timed["timing"]["duration_s"] >= timed["timing"]["lower_bound_s"] > 0
        assert timed["check"]["within_velocity_limits"] and timed["check"]["within_acceleration_limits"]


def test_script_end_to_end_writes_its_outputs(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(ROOT / "scripts" / "disentangle.py"), f"hydra.run.dir={out}", "panda_scene=end", *TINY]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert (TASK_KEYS | PLANAR_KEYS) <= set(metrics) and metrics["scene"] == "end"
    assert (TASK_KEYS | PLANAR_KEYS) - {"planner", "scene"} <= set(metrics["comparison"]["chomp"])
    assert isinstance(metrics["success"], bool) and len(metrics["deviation_profile"]) == 32
    with np.load(out / "trajectory.npz") as npz:
        assert npz["trajectory"].shape == (1, 32, 7) and npz["ee_path"].shape == (1, 32, 3)
        assert "chomp_trajectory" in npz and npz["cost_total"].shape[1] == npz["cost_obs"].shape[1]
    for png in ("fig8_end.png", "deviation_end.png", "costs.png"):
        assert (out / png).stat().st_size > 1000
    rec = read_recording(out / "run.rrd")
    for entity in ("world/distribution/covariance", "world/pointcloud/can", "world/pointcloud/obstacles", "world/spheres/can",
                   "world/spheres/obstacles", "world/plans/tgo/ee", "world/plans/chomp/ee", "world/arm/tgo", "world/arm/tgo/links",
                   "world/arm/chomp/links", "costs/tgo/total"):
        assert entity in rec["entities"], (entity, rec["entities"])
    assert {"iteration", "waypoint"} <= set(rec["timelines"])
    bp = read_blueprint(out / "run.rrd")
    scene = bp["views"][0]
    assert scene["kind"] == "3D" and scene["origin"] == "world" and scene["contents"] == ["$origin/**"]
    assert [v["kind"] for v in bp["views"][1:]] == ["TimeSeries", "TimeSeries"]
    assert "costs/chomp/demo" not in {c for v in bp["views"] for c in v["contents"]}  # CHOMP has no demo term
    assert scene["area"] == max(v["area"] for v in bp["views"])


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["mid", "end"])
def test_tgo_succeeds_in_both_scenes(tmp_path, scene):
    """tgo succeeds (winding, collision-free, within limits, end error) at the shipped settings; it
    deviates less than CHOMP over the loop in the mid scene and mostly near the end in the end
    scene (about 8-12 s each, measured on 2 shared CPU cores, torch 2.13 CPU, float64)."""
    cfg = composed([f"panda_scene={scene}", "rerun=false", "figures=false"])
    m = run(cfg, tmp_path, progress=False)
    chomp = m["comparison"]["chomp"]
    assert m["success"] and m["winding_turns"] >= 0.9 and m["collision_free"]
    if scene == "mid":
        assert chomp["deviation_loop"] > m["deviation_loop"]
    else:
        assert m["deviation_end"] > 0.8 * m["deviation"]  # tgo deviates mainly near the end


@pytest.mark.slow
def test_shipped_scene_clouds_are_reproduced_by_the_script(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_panda_scenes.py"), "--out", str(tmp_path)], check=True, timeout=600)
    for name in ("mid_can.ply", "mid_obstacles.ply", "end_can.ply", "end_obstacles.ply"):
        shipped = load_scene_files(name, name)[0]
        again = load_scene_files(tmp_path / name, tmp_path / name)[0]
        assert shipped.shape == again.shape and np.abs(shipped - again).max() < 1e-6, name
