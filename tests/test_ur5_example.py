"""The README's UR5 example: a robot tgo has no settings for (the UR5 of example-robot-data, its
mesh URDF with fitted body spheres), five demonstrations as CSV files, a box point cloud, a YAML
table and a ball on the demonstrations' mean path. With the command's defaults the plan
converges, is collision-free and keeps to the demonstrations where nothing is in the way."""

from __future__ import annotations

import json

import numpy as np
import torch

import tgo
from tgo import cli
from tgo.robot.packages import find_example_robot_data
from tgo.robot.urdf import joint_velocity_limits
from tgo.timing.limits import DEFAULT_ACCELERATION_PER_VELOCITY

from common import check_written_timing

DATA = tgo.data_path("ur5_example")


def test_the_ur5_example_plans_with_the_defaults(tmp_path, capsys):
    urdf = find_example_robot_data() / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf"
    out = tmp_path / "run"
    argv = ["plan", "--robot", str(urdf), "--ee-link", "tool0", "--demos", *sorted(map(str, DATA.glob("demo_*.csv"))),
            "--obstacles", str(DATA / "scene.yaml"), "--point-cloud", str(DATA / "box.ply"), "--rate", "1000",
            "--out", str(out), "--quiet"]
    code = cli.main(argv)
    stdout = capsys.readouterr().out
    assert code == cli.EXIT_OK, stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "converged" and m["collision_free"] and m["min_clearance_m"] > 0
    # timed within the URDF's velocity limits and the default accelerations, checked from the 1 kHz CSV
    velocity = np.array(joint_velocity_limits(urdf.read_text(), m["robot"]["joint_names"]))
    np.testing.assert_array_equal(velocity, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    timing = check_written_timing(out, velocity, DEFAULT_ACCELERATION_PER_VELOCITY * velocity)
    assert timing["check"]["collision_free"] and timing["check"]["within_limits"]
    assert m["planner"]["cost_scale"] == "normalized" and m["robot"]["dof"] == 6
    assert m["robot"]["body_spheres"] <= 40  # fitted to the meshes, not voxelized
    # the deviation from the demonstrations' mean, recomputed from the written trajectory
    robot = tgo.Robot.from_urdf(urdf, end_effector="tool0", body_spheres=None)
    with np.load(out / "trajectory.npz") as f:  # the written EE path is the samples'
        np.testing.assert_allclose(robot.end_effector(torch.as_tensor(f["q"]))[0].numpy(), f["ee"], atol=1e-9)
        q = torch.as_tensor(f["waypoints"])
    ee = robot.end_effector(q)[0].numpy()
    dev = m["ee_deviation_from_mean_m"]  # against the aligned demonstrations' conditional mean
    assert dev["mean_first_third"] < 0.01 and dev["mean_last_third"] < 0.01, dev
    assert dev["mean_middle_third"] > dev["mean_first_third"]  # it does leave the demonstrations around the ball
    # and against the plain mean of the recorded hand paths (no alignment), interpolated in time
    raw = [np.loadtxt(p, delimiter=",", skiprows=1) for p in sorted(DATA.glob("demo_*.csv"))]
    s = np.linspace(0.0, 1.0, len(q))
    paths = []
    for d in raw:
        t = (d[:, 0] - d[0, 0]) / (d[-1, 0] - d[0, 0])
        qd = np.stack([np.interp(s, t, d[:, 1 + j]) for j in range(6)], 1)
        paths.append(robot.end_effector(torch.as_tensor(qd))[0].numpy())
    gap = np.linalg.norm(ee - np.mean(paths, 0), axis=1)
    third = len(q) // 3
    assert gap[:third].mean() < 0.01 and gap[-third:].mean() < 0.01, (gap[:third].mean(), gap[-third:].mean())
