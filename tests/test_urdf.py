"""URDFs of real robots: every URDF that example-robot-data ships, encodings and bytes, package://
paths, floating bases, joints without limits, and memory bounds for any mesh."""

from __future__ import annotations

import contextlib
import glob
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import tgo
from tgo import cli
from tgo.robot.packages import find_example_robot_data, package_roots
from tgo.robot.spheres.primitive_covers import MESH_MAX_VOXELS, mesh_spheres
from tgo.robot.urdf import planning_urdf

CORPUS = Path(__file__).parent / "corpus"
ROBOTS = find_example_robot_data() / "robots"
URDFS = sorted(glob.glob(str(ROBOTS / "**" / "*.urdf"), recursive=True))
# The URDFs that tgo cannot plan for, and the reason it gives for each.
REFUSED = {
    "ur_description/urdf/ur3.urdf": "it is a xacro file or wrapper",  # an empty <robot> (macros only)
    "iris_description/robots/iris_simple.urdf": "the URDF has no movable",  # a drone body, fixed joints only
    "hector_description/robots/quadrotor_base.urdf": "the URDF has no movable",  # one link, no joint
}
MEMORY_LIMIT_MB = 2048.0


def _info(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


PEAK_KB = "int(open('/proc/self/status').read().split('VmHWM:')[1].split()[0])"  # this process's own peak RSS
# (ru_maxrss would not do: a child inherits its parent's at fork, and a test run's parent is large)


def _sweep(paths) -> dict:
    """``tgo info --json`` on each URDF of ``paths``, in this process: {name: (exit code,
    stdout, stderr)} and the process's peak memory (MB). Load times are measured by the
    benchmark (``python scripts/bench.py only=[urdf_info]``), not asserted here."""
    calls = {}
    for path in paths:
        code, out, err = _info(["info", path, "--json"])
        calls[str(Path(path).relative_to(ROBOTS))] = (code, out, err)
    return {"calls": calls, "peak_mb": eval(PEAK_KB) / 1024}


@pytest.mark.slow
def test_every_example_robot_data_urdf_loads_or_gets_a_reason():
    """``tgo info`` on each of the 69 URDFs, in two fresh interpreters side by side (half each):
    exit 0 with the robot summary (and its fitted body spheres), or exit 2 with one line that
    says why (never 3); each interpreter's peak memory under 2 GB."""
    assert len(URDFS) == 69
    here = str(Path(__file__).parent)
    procs = []
    for half in (URDFS[0::2], URDFS[1::2]):
        code = f"import json, sys; sys.path.insert(0, {here!r}); from test_urdf import _sweep; print(json.dumps(_sweep({half!r})))"
        procs.append(subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                      env={**os.environ, "OMP_NUM_THREADS": "1"}))
    result = {"calls": {}, "peak_mb": 0.0}
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=1800)
        assert proc.returncode == 0, stderr[-3000:]
        part = json.loads(stdout.strip().splitlines()[-1])
        result["calls"].update(part["calls"])
        result["peak_mb"] = max(result["peak_mb"], part["peak_mb"])
    assert len(result["calls"]) == 69
    loaded, refused = [], {}
    for name, (code, out, err) in result["calls"].items():
        assert code in (cli.EXIT_OK, cli.EXIT_INPUT), (name, code, err)
        if code == cli.EXIT_OK:
            summary = json.loads(out)
            assert summary["kind"] == "robot URDF" and summary["dof"] >= 1, name
            assert len(summary["joints"]) == summary["dof"] == len(summary["lower"]) == len(summary["upper"])
            assert summary["default_end_effector"] in summary["links"] and summary["reach_m"] > 0
            loaded.append(name)
        else:
            assert len(err.strip().splitlines()) == 1 and "error:" in err and "Traceback" not in err, (name, err)
            refused[name] = err
    assert len(loaded) >= 60, sorted(refused)
    assert sorted(refused) == sorted(REFUSED), sorted(refused)
    for name, reason in REFUSED.items():
        assert reason in refused[name], refused[name]
    assert result["peak_mb"] < MEMORY_LIMIT_MB, result["peak_mb"]


@pytest.mark.parametrize("name", ["ur_description/urdf/ur5_robot.urdf", "talos_data/robots/talos_full_v2.urdf",
                                  "panda_description/urdf/panda.urdf"])
def test_tgo_info_console_script_memory(name):
    """Three of them through the console script: an encoding declaration with .dae meshes, a
    ``package:///`` path, mimic fingers; each child within 2 GB (its own peak RSS)."""
    launcher = ("import atexit, runpy, sys; atexit.register(lambda: print('peak_kb', " + PEAK_KB + ", file=sys.stderr)); "
                "runpy.run_module('tgo.cli', run_name='__main__', alter_sys=True)")  # python -m tgo.cli, reporting its peak
    r = subprocess.run([sys.executable, "-c", launcher, "info", str(ROBOTS / name)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    peak_mb = int(r.stderr.split("peak_kb")[-1].split()[0]) / 1024
    assert "kind: robot URDF" in r.stdout
    assert peak_mb < MEMORY_LIMIT_MB, peak_mb


def test_mimic_fingers_follow_their_leader():
    code, out, _ = _info(["info", ROBOTS / "panda_description/urdf/panda.urdf", "--json"])
    summary = json.loads(out)
    assert code == 0 and summary["dof"] == 8 and "panda_finger_joint2" not in summary["joints"]
    assert summary["mimic_links"] == {"panda_rightfinger": "follows joint 'panda_finger_joint1'"}


def test_encodings_and_bytes(tmp_path):
    text = (CORPUS / "two_link.urdf").read_text()
    body = tgo.BodySpheres(("tip",), np.zeros((1, 3)), np.zeros(1))
    q = torch.tensor([0.3, -0.4], dtype=torch.float64)
    ref = tgo.Robot(text, "tip", body).end_effector(q)[0]
    latin = text.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="ISO-8859-1"?>').replace("valid", "v\xe1lid")
    for urdf in (text.encode(), latin.encode("latin-1"), text.replace('version="1.0"', 'version="1.0" encoding="utf-8"'),
                 "\n  " + text):
        x = tgo.Robot(urdf, "tip", body).end_effector(q)[0]
        assert torch.equal(x, ref)
    path = tmp_path / "latin.urdf"
    path.write_bytes(latin.encode("latin-1"))
    assert tgo.Robot.from_urdf(path, "tip").dof == 2
    cleaned, notes = planning_urdf((CORPUS / "urdf_unneeded_elements.urdf").read_bytes())
    assert notes == [] and "<?xml" not in cleaned
    assert not any(tag in cleaned for tag in ("transmission", "texture", "gazebo", "visual", "inertial", "material"))


def test_floating_base_is_fixed_and_said_so():
    code, out, _ = _info(["info", CORPUS / "urdf_floating_base.urdf", "--json"])
    summary = json.loads(out)
    assert code == 0 and summary["dof"] == 2 and summary["joints"] == ["j1", "j2"]
    assert "floating joint 'root_joint' from the root link 'world' treated as fixed" in summary["notes"][0]
    assert "fixed in the world" in summary["base"]


def test_joint_without_limits_is_an_error_only_for_planning(tmp_path, capsys):
    code, out, _ = _info(["info", CORPUS / "urdf_nolimit.urdf", "--json"])
    summary = json.loads(out)
    assert code == 0 and summary["joints_without_limits"] == ["j1"] and summary["lower"][0] is None
    robot = tgo.Robot.from_urdf(CORPUS / "urdf_nolimit.urdf", "tip")
    with pytest.raises(ValueError, match=r"joint 'j1' has no <limit .*--joint-limit j1=LOWER,UPPER"):
        tgo.Planner(robot)
    limited = tgo.Robot.from_urdf(CORPUS / "urdf_nolimit.urdf", "tip", limits={"j1": (-1.0, 1.5)})
    assert limited.lower.tolist() == [-1.0, -3.0] and limited.upper.tolist() == [1.5, 3.0]
    tgo.Planner(limited)
    demos = [np.stack([np.linspace(-0.5, 0.5, 30) + 0.05 * k, np.linspace(0.3, 1.2, 30)], 1) for k in range(3)]
    tgo.Demonstrations(demos).save(tmp_path / "demos.npz")
    out_dir = tmp_path / "run"
    argv = ["plan", "--quiet", "--robot", str(CORPUS / "urdf_nolimit.urdf"), "--joint-limit", "j1=-1,1.5",
            "--demos", str(tmp_path / "demos.npz"), "--iterations", "3", "--out", str(out_dir)]
    # without a <limit> tag the joint has no velocity limit either: timing needs one
    assert cli.main(argv) == cli.EXIT_INPUT and "--max-velocity j1=V" in capsys.readouterr().err
    code = cli.main([*argv, "--max-velocity", "j1=1.0"])
    assert code in (cli.EXIT_OK, cli.EXIT_COLLISION), capsys.readouterr().err
    assert json.loads((out_dir / "metrics.json").read_text())["robot"]["dof"] == 2


def test_package_roots(tmp_path, monkeypatch):
    pkg = tmp_path / "ws" / "my_robot"
    (pkg / "meshes").mkdir(parents=True)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws"))
    assert pkg in package_roots("my_robot")
    other = tmp_path / "other"
    assert package_roots("x", package_dirs=[other])[0] == other / "x"
    assert package_roots("other", package_dirs=[other])[0] == other  # the package folder itself
    # example-robot-data's share folder, also for package:///name/... (an empty host)
    assert any((r / "robots").is_dir() for r in package_roots("example-robot-data"))


def test_mesh_voxels_are_bounded_and_cover_the_mesh():
    """A 2 km box (millimetres read as metres) at the default 2 cm pitch would need ~10^14
    voxels; the grid is capped, and every surface sample still lies in a sphere."""
    import trimesh

    mesh = trimesh.load(str(CORPUS / "mesh_huge_box.stl"), force="mesh")
    centres, radii = mesh_spheres(mesh, 0.02)
    assert 0 < len(radii) <= MESH_MAX_VOXELS
    samples, _ = trimesh.sample.sample_surface(mesh, 300, seed=0)
    gap = np.min(np.linalg.norm(samples[:, None] - centres[None], axis=-1) - radii[None], axis=1)
    assert gap.max() <= 1e-9


@pytest.mark.slow
def test_body_spheres_of_a_fine_mesh_stay_within_memory():
    """``body_spheres="auto"`` (what ``tgo plan`` builds) on the URDF with the finest collision
    mesh of example-robot-data (a 48k-triangle COLLADA base): a child process under 2 GB."""
    path = ROBOTS / "borinot_description/urdf/borinot_flying_arm_2.urdf"
    code = ("import sys; from tgo import inputs; fitted = inputs.load_robot(sys.argv[1]); "
            "voxels = inputs.load_robot(sys.argv[1], sphere_options={'fit': 'none'}); "
            "print(fitted.num_body_spheres, voxels.num_body_spheres, " + PEAK_KB + " // 1024)")
    r = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    fitted, voxels, peak_mb = map(int, r.stdout.split())
    # the fitted spheres (the default) and the voxel cover of the same mesh, both within the bound
    assert 0 < fitted < voxels and voxels > 100 and peak_mb < MEMORY_LIMIT_MB, (fitted, voxels, peak_mb)
