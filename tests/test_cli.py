"""The ``tgo`` command-line tool: the malformed-input corpus, exit codes, outputs and ``tgo info``.

Each corpus case (tests/corpus/cases.yaml) runs ``tgo.cli.main`` in-process and must exit with
code 2, print its expected message on one error line, show no traceback and leave no output file
(nor a staging folder) behind. A few cases also run through the installed console script.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import tgo
from tgo import cli
from tgo.viz.blueprint import read_blueprint
from tgo.viz.recording import read_recording

CORPUS = Path(__file__).parent / "corpus"
CASES = yaml.safe_load((CORPUS / "cases.yaml").read_text())["cases"]
PLANAR = ["--robot", "planar3", "--demos", str(tgo.data_path("planar_demos.npz"))]


def run(argv, capsys):
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _argv(template: str, out: Path) -> list[str]:
    return shlex.split(template.format(corpus=CORPUS, data=tgo.data_path(""), out=out))


def test_corpus_holds_at_least_30_malformed_files():
    files = {p.name for p in CORPUS.iterdir()} - {"cases.yaml", "make_corpus.py", "README.md"}
    good = {"demos_ok.npz", "csv_ok_a.csv", "csv_ok_b.csv", "csv_with_context.csv", "two_link.urdf",
            "mesh_box.dae", "mesh_huge_box.stl"}  # the last two: meshes the corpus URDFs use
    malformed = files - good
    assert len(malformed) >= 30, sorted(malformed)
    referenced = {Path(w).name for args, _ in CASES.values() for w in shlex.split(args) if "{corpus}/" in w}
    unused = malformed - referenced
    assert not unused, f"corpus files no case uses: {sorted(unused)}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_input(name, tmp_path, capsys):
    template, message = CASES[name]
    out = tmp_path / "out"
    code, stdout, stderr = run(_argv(template, out), capsys)
    assert code == cli.EXIT_INPUT, (code, stderr)
    assert message in stderr, stderr
    assert "Traceback" not in stderr and "Traceback" not in stdout
    errors = [l for l in stderr.splitlines() if "error:" in l]
    assert len(errors) == 1, stderr
    assert not out.exists(), "bad input must leave no output folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == [], "no staging folder may be left behind"


def test_plan_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    obstacles = tmp_path / "scene.yaml"
    obstacles.write_text("spheres:\n  - {name: ball, center: [1.1, 0.5], radius: 0.1}\n")
    code, stdout, stderr = run(["plan", *PLANAR, "--obstacles", obstacles, "--iterations", 60, "--cost-scale", "raw",
                                "--out", out], capsys)
    assert code == cli.EXIT_OK, stderr
    assert "collision-free" in stdout and "NOT" not in stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(cli.plan_output_files())
    with np.load(out / "trajectory.npz", allow_pickle=False) as f:
        q, t, qd, qdd, wp = f["q"], f["time"], f["qd"], f["qdd"], f["waypoints"]
        assert [str(n) for n in f["joint_names"]] == ["joint1", "joint2", "joint3"]
        np.testing.assert_allclose(np.diff(f["time"]), 1 / float(f["rate"]), atol=1e-12)
    assert wp.shape == (64, 3) and np.isfinite(wp).all() and q.shape[1] == 3
    np.testing.assert_allclose(q[[0, -1]], wp[[0, -1]], atol=1e-12)
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    csv = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    names = ["joint1", "joint2", "joint3"]
    assert (out / "trajectory.csv").read_text().splitlines()[0] == ",".join(
        ["time", *names, *(f"{n}.velocity" for n in names), *(f"{n}.acceleration" for n in names)])
    np.testing.assert_allclose(csv, np.hstack([t[:, None], q, qd, qdd]), rtol=0, atol=1e-15)
    m = json.loads((out / "metrics.json").read_text())
    assert m["collision_free"] is True and m["min_clearance_m"] > 0 and m["backed_off"] is False
    assert m["status"] == "converged" and m["converged"] is True and m["evaluations"] > m["iterations"] > 0
    assert "converged in" in stdout
    assert m["obstacles"] == {"sphere": 1} and m["planner"]["method"] == "tgo"
    # the plan in the files is the planner's: re-check its clearance independently of the CLI
    robot = tgo.Robot.builtin("planar3")
    import torch

    scene = tgo.Scene.spheres(torch.tensor([[1.1, 0.5]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    free, clearance = tgo.collision_check(robot, scene, torch.as_tensor(wp)[None])
    assert bool(free[0]) and abs(float(clearance[0]) - m["min_clearance_m"]) < 1e-12
    # and the timed samples, as written, against the timed check (on a grid at least as fine)
    free, clearance = tgo.collision_check(robot, scene, torch.as_tensor(q)[None], resolution=1)
    timed = m["timing"]["check"]
    assert bool(free[0]) and timed["collision_free"] and timed["min_clearance_m"] <= float(clearance[0]) + 1e-12
    info = read_recording(out / "plan.rrd")
    for entity in ("world/demos/0", "world/distribution/covariance", "world/scene/sphere", "world/paths/tgo", "costs/tgo/total",
                   "world/arm/tgo", "world/arm/tgo/links", "world/timed/tgo", "timing/velocity/joint1",
                   "timing/velocity/joint1_limit"):
        assert entity in info["entities"], entity
    assert "time" in info["timelines"]
    # planar3: a 2-D scene, one plot of tgo's weighted terms, the velocities against their limits, as fractions
    bp = read_blueprint(out / "plan.rrd")
    assert [v["kind"] for v in bp["views"]] == ["2D"] + ["TimeSeries"] * 3 and bp["timeline"] == "iteration"
    assert bp["views"][2]["contents"][:2] == ["timing/velocity/joint1", "timing/velocity/joint1_limit"]
    weights = m["planner"]["weights"]
    assert bp["views"][1]["contents"] == ["costs/tgo/total"] + [f"costs/tgo/{k}" for k in weights if weights[k] > 0]
    assert "tgo plan (tgo, lm)" in stderr  # the progress bar


def test_a_plan_stuck_in_collision_says_so_and_seeds_escape_it(tmp_path, capsys):
    """With the ball at (0.9, 0.6) and the planar experiment's raw weights, the single default
    start ends in a local minimum where a link stays pierced by the ball: exit 1, NOT
    collision-free, a hint to use --seeds, and the status says how the optimizer ended. Four
    seeds find a collision-free plan."""
    ball = tmp_path / "ball.yaml"
    ball.write_text("spheres:\n  - {name: ball, center: [0.9, 0.6], radius: 0.1}\n")
    raw = ["--cost-scale", "raw"]
    code, stdout, stderr = run(["plan", *PLANAR, *raw, "--obstacles", ball, "--out", tmp_path / "one", "--quiet"], capsys)
    m = json.loads((tmp_path / "one" / "metrics.json").read_text())
    assert code == cli.EXIT_COLLISION and "NOT collision-free" in stdout and m["collision_free"] is False
    assert m["status"] in ("converged", "max_iterations", "stalled") and "--seeds 4" in stderr
    code, stdout, _ = run(["plan", *PLANAR, *raw, "--obstacles", ball, "--seeds", 4, "--out", tmp_path / "four", "--quiet"],
                          capsys)
    m = json.loads((tmp_path / "four" / "metrics.json").read_text())
    assert code == cli.EXIT_OK and m["collision_free"] is True and m["status"] == "converged"


def test_plan_that_is_not_collision_free_exits_1(tmp_path, capsys):
    """With no iterations the plan is the conditional mean; a ball on its middle waypoint's end
    effector (clear of start and goal) makes it collide: written, reported, exit code 1."""
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(64)
    mean = tgo.TrajectoryDistribution(robot, demos, bandwidth=0.1).condition().mean_q[0]
    ee = robot.end_effector(mean)[0]
    x, y = ee[32].tolist()
    ball = tmp_path / "ball.yaml"
    ball.write_text(f"spheres:\n  - {{name: ball, center: [{x}, {y}], radius: 0.05}}\n")
    out = tmp_path / "run"
    code, stdout, stderr = run(["plan", *PLANAR, "--obstacles", ball, "--iterations", 0, "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_COLLISION, stderr
    assert "NOT collision-free" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["collision_free"] is False and m["min_clearance_m"] < 0
    assert sorted(p.name for p in out.iterdir()) == sorted(cli.plan_output_files())
    # and with iterations the planner gets around the ball: exit code 0
    code, stdout, stderr = run(["plan", *PLANAR, "--obstacles", ball, "--iterations", 100, "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stdout + stderr


def test_csv_demonstrations_plan_and_columns_by_name(tmp_path, capsys):
    """CSV demos plan; joint columns named as the robot's joints may come in any order."""
    a, b = CORPUS / "csv_ok_a.csv", CORPUS / "csv_ok_b.csv"
    rows = [l.split(",") for l in b.read_text().splitlines()]
    swapped = tmp_path / "b_swapped.csv"
    swapped.write_text("\n".join(",".join([r[0], r[3], r[1], r[2]]) for r in rows) + "\n")
    outs = []
    for i, demos in enumerate(((a, b), (a, swapped))):
        out = tmp_path / f"run{i}"
        code, _, stderr = run(["plan", "--robot", "planar3", "--demos", *demos, "--iterations", 10, "--duration", "demos",
                               "--out", out, "--quiet"], capsys)
        assert code == cli.EXIT_OK, stderr
        with np.load(out / "trajectory.npz") as f:
            outs.append(f["waypoints"])
        m = json.loads((out / "metrics.json").read_text())
        assert m["duration_s"] == m["timing"]["duration_s"] >= 2.0  # --duration demos: at least the CSVs' 2 s
    np.testing.assert_array_equal(outs[0], outs[1])


def test_millimetre_point_cloud_is_refused_unless_units_given(tmp_path, capsys):
    pts = np.array([[900.0, 600.0, 0.0], [910.0, 600.0, 0.0], [900.0, 610.0, 0.0]])
    cloud = tmp_path / "cloud.xyz"
    np.savetxt(cloud, pts)
    out = tmp_path / "run"
    # without --units: no obstacle within twice the arm's reach is an input error naming millimetres
    code, _, stderr = run(["plan", *PLANAR, "--point-cloud", cloud, "--iterations", 3, "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_INPUT and "look like millimetres read as metres: pass --units mm" in stderr
    assert not out.exists()
    # --units m given explicitly: planned as they are, with a warning
    code, _, stderr = run(["plan", *PLANAR, "--point-cloud", cloud, "--units", "m", "--iterations", 3, "--out", out, "--quiet"], capsys)
    assert code in (cli.EXIT_OK, cli.EXIT_COLLISION)
    assert "looks like millimetres" in stderr
    m = json.loads((out / "metrics.json").read_text())
    assert any("millimetres" in w for w in m["warnings"])
    shutil.rmtree(out)
    code, _, stderr = run(["plan", *PLANAR, "--point-cloud", cloud, "--units", "mm", "--iterations", 3, "--out", out, "--quiet"], capsys)
    assert "millimetres" not in stderr
    assert json.loads((out / "metrics.json").read_text())["obstacles"]["sphere"] >= 1


def test_a_context_outside_the_demonstrated_range_is_reported_once(tmp_path, capsys):
    """The CLI reports an extrapolating context among its warnings (stderr and metrics.json),
    once: the library's warning of the same finding is not repeated."""
    import warnings

    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz"))
    contexts = np.linspace(0.0, 1.0, demos.num_demos)[:, None]  # a 1-D context per demonstration
    path = tgo.Demonstrations(demos.trajectories, contexts=contexts).save(tmp_path / "with_context.npz")
    out = tmp_path / "run"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, _, stderr = run(["plan", "--robot", "planar3", "--demos", path, "--context", 3.0, "--iterations", 2,
                               "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    assert stderr.count("outside the demonstrated range [0..1]") == 1, stderr
    assert not [w for w in caught if "demonstrated range" in str(w.message)]
    m = json.loads((out / "metrics.json").read_text())
    assert sum("outside the demonstrated range" in w for w in m["warnings"]) == 1


def test_settings_that_contradict_each_other_are_input_errors(tmp_path, capsys):
    """A negative weight, or the functional gradient with the LM step, is an input error (exit
    2) that names the settings; --step covariant makes a config file's functional gradient valid."""
    code, _, stderr = run(["plan", *PLANAR, "--weights", 1, -5, 0, 0, "--out", tmp_path / "w", "--quiet"], capsys)
    assert code == cli.EXIT_INPUT and "weights: expected obs >= 0, got -5.0" in stderr, stderr
    config = tmp_path / "functional.yaml"
    config.write_text("gradient: functional\n")
    code, _, stderr = run(["plan", *PLANAR, "--config", config, "--iterations", 2, "--out", tmp_path / "lm", "--quiet"],
                          capsys)
    assert code == cli.EXIT_INPUT and "step 'lm' with gradient 'functional'" in stderr, stderr
    code, _, stderr = run(["plan", *PLANAR, "--config", config, "--step", "covariant", "--iterations", 2,
                           "--out", tmp_path / "covariant", "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr


def test_start_and_goal_overrides_are_the_plans_ends(tmp_path, capsys):
    out = tmp_path / "run"
    start, goal = [-0.6, 0.8, 0.6], [0.5, 0.4, 0.3]
    code, _, stderr = run(["plan", *PLANAR, "--start", *start, "--goal", *goal, "--iterations", 5, "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    with np.load(out / "trajectory.npz") as f:
        np.testing.assert_allclose(f["waypoints"][0], start, atol=1e-12)
        np.testing.assert_allclose(f["waypoints"][-1], goal, atol=1e-12)
        np.testing.assert_allclose(f["q"][[0, -1]], [start, goal], atol=1e-12)


def test_user_urdf_with_config_file(tmp_path, capsys):
    """A URDF of the user's with collision shapes, a planar task space, a planner YAML."""
    demos = [np.stack([np.linspace(-0.5, 0.5, 30) + 0.05 * k, np.linspace(0.3, 1.2, 30)], 1) for k in range(3)]
    tgo.Demonstrations(demos).save(tmp_path / "demos.npz")
    config = tmp_path / "planner.yaml"
    config.write_text("method: chomp\niterations: 7\nweights: {smooth: 1.0, obs: 100.0, demo: 0.0, man: 0.0}\n")
    out = tmp_path / "run"
    code, _, stderr = run(["plan", "--robot", CORPUS / "two_link.urdf", "--task-axes", 0, 1, "--demos", tmp_path / "demos.npz",
                           "--config", config, "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["robot"]["end_effector"] == "tip" and m["robot"]["dof"] == 2
    assert m["planner"]["method"] == "chomp" and m["iterations"] <= 7
    assert m["planner"]["weights"]["obs"] == 100.0


@pytest.mark.parametrize("kind", ["demos", "trajectory", "rrd", "scene", "urdf", "cloud", "csv"])
def test_info_summarizes_every_file_kind(kind, tmp_path, capsys):
    if kind in ("trajectory", "rrd"):
        out = tmp_path / "run"
        assert run(["plan", *PLANAR, "--iterations", 2, "--out", out, "--quiet"], capsys)[0] == cli.EXIT_OK
    path, expect = {
        "demos": (tgo.data_path("panda_demos.npz"), ["kind: demonstrations", "count: 8", "dof: 7", "context_dim: 3"]),
        "trajectory": (tmp_path / "run" / "trajectory.npz", ["kind: tgo plan trajectory", "waypoints: 64", "dof: 3"]),
        "rrd": (tmp_path / "run" / "plan.rrd", ["kind: rerun recording", "timelines:", "iteration"]),
        "scene": (CORPUS / "obstacles_blocking_start.yaml", ["kind: obstacle primitives", "dim: 2", "sphere: 1", "blocker"]),
        "urdf": (CORPUS / "two_link.urdf", ["kind: robot URDF", "dof: 2", "default_end_effector: tip"]),
        "cloud": (tgo.data_path("panda_scenes/mid_can.ply"), ["kind: point cloud", "points:"]),
        "csv": (CORPUS / "csv_ok_a.csv", ["kind: demonstration CSV", "samples: 15"]),
    }[kind]
    code, stdout, stderr = run(["info", path], capsys)
    assert code == cli.EXIT_OK, stderr
    for text in expect:
        assert text in stdout, stdout
    code, stdout, _ = run(["info", path, "--json"], capsys)
    assert code == cli.EXIT_OK and json.loads(stdout)["file"] == str(path)


def _console_script() -> Path:
    exe = Path(sys.executable).parent / "tgo"
    if not exe.exists():
        pytest.skip("the tgo console script is not installed next to this interpreter")
    return exe


def test_console_script_exit_codes(tmp_path):
    exe = _console_script()
    r = subprocess.run([exe, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "plan" in r.stdout and "info" in r.stdout
    for name in ("demos_nan", "urdf_not_xml", "obstacles_bad_yaml", "flag_missing_robot"):
        template, message = CASES[name]
        out = tmp_path / name
        r = subprocess.run([exe, *_argv(template, out)], capture_output=True, text=True)
        assert r.returncode == 2, (name, r.stderr)
        assert message in r.stderr and "Traceback" not in r.stderr, (name, r.stderr)
        assert not out.exists()


def test_no_pickle_and_no_eval_in_the_package():
    """Files are read without pickle, and no config value is evaluated."""
    root = Path(tgo.__file__).parent
    for path in root.rglob("*.py"):
        text = path.read_text()
        for bad in ("allow_pickle=True", "import pickle", "pickle.load", "eval(", "exec(", "yaml.load(", "torch.load("):
            assert bad not in text, f"{path.relative_to(root)} uses {bad}"


@pytest.mark.parametrize("name", ["panda", "planar"])
def test_shipped_cli_configs_are_valid(name):
    """conf/cli/*.yaml pass the same key and type checks as a user's file."""
    import argparse

    path = Path(__file__).parents[1] / "conf" / "cli" / f"{name}.yaml"
    args = argparse.Namespace(config=str(path), method=None, iterations=None, weights=None, step=None, compile=None,
                              cost_scale=None)
    cfg = cli.planner_config(args)
    data = yaml.safe_load(path.read_text())
    assert cfg.iterations == data["iterations"] and cfg.weights.obs == data["weights"]["obs"]
    assert cfg.cost_scale.value == data["cost_scale"] == "raw"  # the experiments' weights, as they were tuned


def test_step_and_compile_flags_override_the_config_file():
    path = Path(__file__).parents[1] / "conf" / "cli" / "panda.yaml"
    assert yaml.safe_load(path.read_text())["step"] == "lm"
    args = cli.build_parser().parse_args(["plan", "--robot", "panda", "--demos", "d.npz", "--out", "o", "--config", str(path),
                                          "--step", "covariant", "--compile"])
    cfg = cli.planner_config(args)
    assert cfg.step.value == "covariant" and cfg.compile is True
    args = cli.build_parser().parse_args(["plan", "--robot", "panda", "--demos", "d.npz", "--out", "o", "--config", str(path)])
    cfg = cli.planner_config(args)
    assert cfg.step.value == "lm" and cfg.compile is False


def test_csv_with_a_byte_order_mark_reads(tmp_path, capsys):
    a = tmp_path / "a.csv"
    a.write_text("\ufeff" + (CORPUS / "csv_ok_a.csv").read_text(), encoding="utf-8")
    out = tmp_path / "run"
    code, _, stderr = run(["plan", "--robot", "planar3", "--demos", a, CORPUS / "csv_ok_b.csv", "--iterations", 2,
                           "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr


def test_multiple_seeds(tmp_path, capsys):
    """--seeds S plans S initial trajectories in one batch and keeps the best collision-free one:
    the chosen plan's flag agrees with an independent dense check, its ends are the problem's."""
    import torch

    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(64)
    mean = tgo.TrajectoryDistribution(robot, demos, bandwidth=0.1).condition().mean_q[0]
    x, y = robot.end_effector(mean)[0][32].tolist()
    ball = tmp_path / "ball.yaml"
    ball.write_text(f"spheres:\n  - {{name: ball, center: [{x}, {y}], radius: 0.05}}\n")
    out = tmp_path / "run"
    code, stdout, stderr = run(["plan", *PLANAR, "--obstacles", ball, "--iterations", 20, "--seeds", 8, "--out", out], capsys)
    m = json.loads((out / "metrics.json").read_text())
    seeds = m["seeds"]
    assert seeds["count"] == 8 and len(seeds["per_seed"]) == 8
    kept = seeds["kept"]
    assert f"seed {kept} of 8 kept" in stdout
    for r in seeds["per_seed"]:  # every seed's status and cost, on stdout too
        assert r["status"] in ("converged", "stalled", "max_iterations", "backed_off") and math.isfinite(r["cost"])
        assert f"{r['seed']}: {r['status']}, cost {r['cost']:.6g}" in stdout
    # the kept seed is the plan written, and the cheapest of the feasible seeds (of all, if none is)
    assert seeds["per_seed"][kept]["cost"] == m["cost_final"] and seeds["per_seed"][kept]["collision_free"] == m["collision_free"]
    ok = [r for r in seeds["per_seed"] if r["collision_free"] and r["within_limits"]] or seeds["per_seed"]
    assert m["cost_final"] == min(r["cost"] for r in ok)
    assert code == (cli.EXIT_OK if m["collision_free"] else cli.EXIT_COLLISION)
    with np.load(out / "trajectory.npz") as f:
        q = torch.as_tensor(f["waypoints"])[None]
    scene = tgo.Scene.spheres(torch.tensor([[x, y]], dtype=torch.float64), torch.tensor([0.05], dtype=torch.float64))
    free, clearance = tgo.collision_check(robot, scene, q)
    assert bool(free[0]) == m["collision_free"] and float(clearance[0]) == pytest.approx(m["min_clearance_m"], abs=1e-12)
    np.testing.assert_allclose(q[0, [0, -1]].numpy(), mean[[0, -1]].numpy(), atol=1e-12)


def test_device_flag(tmp_path, capsys):
    """--device cuda plans on the GPU where there is one (the result equals the CPU plan to
    1e-9); without CUDA it is bad input with one message."""
    import torch

    out = tmp_path / "run"
    code, _, stderr = run(["plan", *PLANAR, "--iterations", 10, "--device", "cuda", "--out", out, "--quiet"], capsys)
    if not torch.cuda.is_available():
        assert code == cli.EXIT_INPUT and "CUDA is not available" in stderr and not out.exists()
        return
    assert code == cli.EXIT_OK, stderr
    cpu = tmp_path / "cpu"
    assert run(["plan", *PLANAR, "--iterations", 10, "--out", cpu, "--quiet"], capsys)[0] == cli.EXIT_OK
    with np.load(out / "trajectory.npz") as a, np.load(cpu / "trajectory.npz") as b:
        np.testing.assert_allclose(a["waypoints"], b["waypoints"], atol=1e-9)


@pytest.mark.slow
def test_readme_panda_example(tmp_path, capsys):
    """The README's worked Panda example prints what the README says it prints (its summary line
    is read from the README), exits with 0 and converges."""
    D = tgo.data_path("panda_scenes")
    out = tmp_path / "panda_mid"
    config = Path(__file__).parents[1] / "conf" / "cli" / "panda.yaml"
    code, stdout, stderr = run(["plan", "--robot", "panda", "--demos", tgo.data_path("panda_demos.npz"),
                                "--context", 0.5, 0.02, 0.015, "--point-cloud", D / "mid_can.ply",
                                "--point-cloud", D / "mid_obstacles.ply", "--config", config, "--smooth", 3,
                                "--out", out, "--quiet"], capsys)
    assert code == cli.EXIT_OK, stderr
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    section = readme[readme.index("### A worked example on the Panda"):readme.index("### Your own robot")]
    printed = re.search(r"It prints `([^`]+)`", section).group(1)
    assert printed in stdout, (printed, stdout)
    m = json.loads((out / "metrics.json").read_text())
    assert m["obstacles"] == {"sphere": 290} and m["status"] == "converged"


def test_the_command_defaults_to_normalized_cost_scale(tmp_path):
    """`tgo plan` without --config plans with cost_scale normalized and its own weights; a raw
    scale without weights falls back to the library's (the planar experiment's) weights."""
    base = ["plan", "--robot", "panda", "--demos", "d.npz", "--out", "o"]
    cfg = cli.planner_config(cli.build_parser().parse_args(base))
    assert cfg.cost_scale is tgo.CostScale.NORMALIZED
    assert dataclasses.asdict(cfg.weights) == cli.NORMALIZED_WEIGHTS
    cfg = cli.planner_config(cli.build_parser().parse_args([*base, "--cost-scale", "raw"]))
    assert cfg.cost_scale is tgo.CostScale.RAW and cfg.weights == tgo.Weights()
    own = tmp_path / "mine.yaml"
    own.write_text("weights: {smooth: 2.0, obs: 500.0, demo: 3.0, man: 0.0}\n")
    cfg = cli.planner_config(cli.build_parser().parse_args([*base, "--config", str(own)]))
    assert cfg.cost_scale is tgo.CostScale.NORMALIZED and cfg.weights == tgo.Weights(2.0, 500.0, 3.0, 0.0)
