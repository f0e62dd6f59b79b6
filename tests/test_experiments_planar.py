"""Smoke tests of the planar Hydra app: every config-group choice composes and runs on a tiny
problem, the script runs end to end and writes its files, and the joblib launcher sweeps."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf.errors import ConfigAttributeError, ValidationError

from tgo.experiments.config import register
from tgo.experiments.planar import run
from tgo.timing.export import read_timed_csv
from tgo.viz.blueprint import read_blueprint
from tgo.viz.recording import read_recording
from common import check_written_timing
from config_errors import assert_composition_fails

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "conf")
TINY = ["waypoints=20", "optimizer.iterations=5", "scene.trials=3", "rerun=false", "figures=false"]
METRIC_KEYS = {
    "planner", "scene", "collision_free", "joint_limits_ok", "min_clearance_m", "smoothness",
    "deviation", "deviation_profile", "iterations", "wall_time_s",
}

register()


def composed(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("planar", overrides=overrides)


@pytest.mark.parametrize("planner", ["tgo", "chomp"])
@pytest.mark.parametrize("scene", ["early", "late", "random"])
def test_every_group_choice_composes_and_runs(tmp_path, planner, scene):
    cfg = composed([f"planner={planner}", f"scene={scene}", "robot=planar3", "weights=planar", *TINY])
    assert cfg.planner.method.value == planner and cfg.scene.kind.value == scene
    metrics = run(cfg, tmp_path, progress=False)
    assert METRIC_KEYS <= set(metrics)
    assert metrics["planner"] == planner and metrics["scene"] == scene
    if scene == "random":
        assert len(metrics["collision_free"]) == 3
        assert (tmp_path / "summary.json").is_file()
        assert set(metrics["summary"]) >= {"tgo", "chomp"}
    else:
        assert len(metrics["deviation_profile"]) == 20
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "trajectory.npz").is_file()


@pytest.mark.parametrize(
    "override, error, message, cause, cause_message",
    [
        ("optimizer.iterations=lots", ConfigCompositionException, "Error merging override optimizer.iterations=lots",
         ValidationError, "Value 'lots' of type 'str' could not be converted to Integer"),
        ("scene.kind=middle", ConfigCompositionException, "Error merging override scene.kind=middle",
         ValidationError, r"Invalid value 'middle', expected one of \[early, late, random\]"),
        ("planner.method=rrt", ConfigCompositionException, "Error merging override planner.method=rrt",
         ValidationError, r"Invalid value 'rrt', expected one of \[tgo, chomp\]"),
        ("no_such_key=1", ConfigCompositionException, "Could not override 'no_such_key'",
         ConfigAttributeError, "Key 'no_such_key' not in 'PlanarConfig'"),
        ("optimizer.no_such_setting=1", ConfigCompositionException, "Could not override 'optimizer.no_such_setting'",
         ConfigAttributeError, "Key 'no_such_setting' not in 'OptimizerConfig'"),
        ("scene=nowhere", MissingConfigException, "Could not find 'scene/nowhere'", None, None),
    ],
)
def test_bad_config_values_fail_clearly(override, error, message, cause, cause_message):
    assert_composition_fails(composed, override, error, message, cause, cause_message)


@pytest.mark.parametrize("overrides, folder", [([], "early_tgo"), (["scene=late", "planner=chomp"], "late_chomp")])
def test_run_folder_is_named_scene_planner_time(overrides, folder):
    """The run folder is outputs/planar/<scene>_<planner>_<time> (the choices' names, not their
    Enum reprs); a sweep's subfolders are named by the overrides."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("planar", overrides=overrides, return_hydra_config=True)
        run_dir, subdir = cfg.hydra.run.dir, cfg.hydra.sweep.subdir
    assert re.fullmatch(rf"outputs/planar/{folder}_\d{{8}}-\d{{6}}", run_dir), run_dir
    assert subdir == ",".join(sorted(overrides)), subdir


def run_script(args, cwd):
    cmd = [sys.executable, str(ROOT / "scripts" / "planar.py"), *args]
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def test_script_end_to_end_writes_its_outputs(tmp_path):
    out = tmp_path / "run"
    run_script([f"hydra.run.dir={out}", "scene=late", "waypoints=30", "optimizer.iterations=30"], tmp_path)
    metrics = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(metrics)
    assert metrics["scene"] == "late" and "chomp" in metrics["comparison"]
    assert len(metrics["deviation_profile"]) == 30
    with np.load(out / "trajectory.npz") as npz:
        assert npz["trajectory"].shape == (1, 30, 3)
        assert npz["ee_path"].shape == (1, 30, 2)
        assert npz["cost_total"].shape[1] == npz["cost_smooth"].shape[1]
        assert "chomp_trajectory" in npz
    for png in ("fig2_late.png", "deviation_late.png", "costs.png"):
        assert (out / png).stat().st_size > 1000
    rec = read_recording(out / "run.rrd")
    for entity in (
        "world/demos/0", "world/distribution/mean", "world/distribution/covariance", "world/obstacles",
        "world/plans/tgo/ee", "world/plans/chomp/ee", "world/arm/tgo", "world/arm/chomp", "costs/tgo/total",
        "costs/chomp/obs",
    ):
        assert entity in rec["entities"], (entity, rec["entities"])
    assert {"iteration", "waypoint"} <= set(rec["timelines"])
    assert "costs/tgo/man" not in rec["entities"] and "costs/chomp/demo" not in rec["entities"]  # weight 0
    bp = read_blueprint(out / "run.rrd")
    scene = bp["views"][0]
    assert scene["kind"] == "2D" and scene["contents"] == ["world/**"] and bp["timeline"] == "iteration"
    assert [v["contents"] for v in bp["views"][1:]] == [
        ["costs/tgo/total", "costs/tgo/smooth", "costs/tgo/obs", "costs/tgo/demo"],
        ["costs/chomp/total", "costs/chomp/smooth", "costs/chomp/obs"],
    ]
    assert scene["area"] == max(v["area"] for v in bp["views"])


def test_joblib_launcher_sweep(tmp_path):
    sweep = tmp_path / "sweep"
    run_script(
        ["-m", "planner=tgo,chomp", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
         f"hydra.sweep.dir={sweep}", "compare=false", *TINY],
        tmp_path,
    )
    runs = sorted(p.parent for p in sweep.rglob("metrics.json"))
    assert len(runs) == 2
    planners = {json.loads((r / "metrics.json").read_text())["planner"] for r in runs}
    assert planners == {"tgo", "chomp"}


PLANAR3_VELOCITY = 2.0  # rad/s, every joint's <limit velocity> in planar3's URDF
PLANAR3_ACCELERATION = 4.0  # rad/s², tgo.timing's default of 2 x the velocity limit per s


def test_timed_plans_keep_the_limits_and_are_written_only_when_enabled(tmp_path):
    on, off = tmp_path / "on", tmp_path / "off"
    metrics = run(composed([*TINY, "timing.enabled=true", "timing.rate=1000"]), on, progress=False)
    assert json.loads((on / "metrics.json").read_text())["timed"] == metrics["timed"]
    assert set(metrics["timed"]) == {"tgo", "chomp"}
    for m in ("tgo", "chomp"):
        assert (on / "timed" / m / "trajectory.csv").is_file() and (on / "timed" / m / "trajectory.npz").is_file()
        assert all((on / f).exists() for f in metrics["timed"][m]["files"])
    t, _, _, _ = read_timed_csv(on / "timed" / "tgo" / "trajectory.csv", ["joint1", "joint2", "joint3"])
    assert np.allclose(np.diff(t), 1e-3)
    # finite differences within 1.01 x the limits, a limit active, the duration above its lower bound
    timing = check_written_timing(on / "timed" / "tgo", np.full(3, PLANAR3_VELOCITY), np.full(3, PLANAR3_ACCELERATION),
                                  timing=metrics["timed"]["tgo"]["timing"])
    assert timing["rate_hz"] == 1000.0 and timing["duration_s"] >= timing["lower_bound_s"] > 0
    assert metrics["timed"]["tgo"]["check"]["within_velocity_limits"]

    default = run(composed(TINY), off, progress=False)
    assert "timed" not in default and not (off / "timed").exists()


@pytest.mark.parametrize("override, field", [("timing.rate=0", "rate"), ("timing.velocity_scale=-1", "velocity_scale"),
                                             ("timing.acceleration_scale=inf", "acceleration_scale")])
def test_bad_timing_values_are_refused_before_planning(tmp_path, override, field):
    with pytest.raises(ValueError, match=rf"^timing: expected {field} > 0"):
        run(composed([*TINY, "timing.enabled=true", override]), tmp_path, progress=False)
    assert not (tmp_path / "metrics.json").exists()


def test_every_planner_setting_is_reachable_from_the_hydra_blocks():
    """The `optimizer`, `tgo` and `chomp` blocks (with `weights` and `planner`) cover every
    PlannerConfig field, so no planner setting is out of reach of the experiments."""
    import dataclasses

    from tgo.experiments.config import ChompParams, OptimizerConfig, TgoParams
    from tgo.optim.planner_config import PlannerConfig

    hydra_fields = {f.name for c in (OptimizerConfig, TgoParams) for f in dataclasses.fields(c)}
    hydra_fields |= {"method", "weights", "chomp_margin"}  # planner group, weights group, chomp.margin
    assert {f.name for f in dataclasses.fields(ChompParams)} == {"margin"}
    assert hydra_fields == {f.name for f in dataclasses.fields(PlannerConfig)}
