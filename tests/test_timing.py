"""Timing a plan within velocity and acceleration limits (TOPP-RA), the checks of the timed
trajectory, and the files it is written to: the CSV against finite differences, a straight line
against the closed-form bang-coast-bang time, the bags read back by rosbags, and bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import tgo
from tgo import cli
from tgo.robot.builtin import builtin_arguments
from tgo.robot.urdf import joint_velocity_limits
from tgo.timing.limits import DEFAULT_ACCELERATION_PER_VELOCITY, motion_limits
from tgo.timing.parameterize import time_parameterize

from common import check_written_timing, readme_plan

PLANAR = ["--robot", "planar3", "--demos", str(tgo.data_path("planar_demos.npz"))]


@pytest.fixture(scope="module")
def planar():
    robot, scene, result = readme_plan()
    return robot, scene, result, tgo.time_parameterize(result, robot, rate=1000.0)


def planar3_without_a_velocity_limit():
    urdf, *rest = builtin_arguments("planar3")
    return tgo.Robot(urdf.replace('velocity="2"', 'velocity="0"', 1), *rest), urdf


def test_urdf_velocity_limits_are_read():
    robot = tgo.Robot.builtin("panda")
    np.testing.assert_array_equal(robot.max_velocity.numpy(), [2.175] * 4 + [2.61] * 3)  # panda_collision.urdf
    text = builtin_arguments("planar3")[0]
    assert joint_velocity_limits(text, ["joint1"]) == [2.0]
    assert math.isnan(joint_velocity_limits(text.replace('velocity="2"', 'velocity="0"', 1), ["joint1"])[0])


def test_the_planar_plan_timed_keeps_its_limits_passes_its_waypoints_and_reaches_a_limit(planar):
    robot, scene, result, timed = planar
    limits = timed.limits
    np.testing.assert_array_equal(limits.velocity, [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(limits.acceleration, DEFAULT_ACCELERATION_PER_VELOCITY * limits.velocity)
    # finite differences of the samples at 1 kHz, within the limits (1 %)
    dt = 1.0 / timed.rate
    np.testing.assert_allclose(np.diff(timed.time), dt, rtol=0, atol=1e-12)
    v = np.abs(np.diff(timed.q, axis=0) / dt) / limits.velocity
    a = np.abs(np.diff(timed.q, 2, axis=0) / dt**2) / limits.acceleration
    assert v.max() <= 1.01 and a.max() <= 1.01
    # not needlessly slow: a limit active (within 2 %) over part of the motion; above the lower bound
    assert max(v.max(), a.max()) >= 0.98 and timed.active_fraction() > 0.1
    length = np.abs(np.diff(timed.at(np.linspace(0, timed.duration, 20001))[0], axis=0)).sum(0)
    assert timed.duration >= timed.lower_bound == pytest.approx((length / limits.velocity).max(), rel=1e-3)
    # the path is the plan's: through every waypoint, at rest at both ends
    q_wp, qd_wp, _ = timed.at(timed.waypoint_time)
    np.testing.assert_allclose(q_wp, result.trajectory[0].numpy(), rtol=0, atol=1e-6)
    assert np.all(np.diff(timed.waypoint_time) > 0) and timed.waypoint_time[0] == 0 and timed.waypoint_time[-1] == timed.duration
    np.testing.assert_allclose(timed.qd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(qd_wp[[0, -1]], 0.0, atol=1e-9)
    # the samples' derivatives are those of the positions (central differences)
    np.testing.assert_allclose((timed.q[2:] - timed.q[:-2]) / (2 * dt), timed.qd[1:-1], atol=2e-3)
    check = tgo.check_timed(robot, scene, timed)
    assert check.ok and check.min_clearance > 0
    free, clearance = tgo.collision_check(robot, scene, torch.as_tensor(timed.q)[None], resolution=1)
    assert bool(free[0]) and float(clearance[0]) >= check.min_clearance - 1e-4


def bang_coast_bang(length, v, a):
    """Rest-to-rest minimum time of a straight line of ``length`` under speed v, acceleration a."""
    return length / v + v / a if length >= v * v / a else 2.0 * math.sqrt(length / a)


@pytest.mark.parametrize("scale, accel", [(1.0, None), (1.0, 40.0), (0.25, 1.0)])
def test_a_straight_line_takes_the_closed_form_time(scale, accel):
    """On a straight joint-space line the time-optimal motion is bang-coast-bang (or bang-bang)
    on the joint that binds first: its duration in closed form."""
    robot = tgo.Robot.builtin("planar3")
    q0, q1 = np.array([-0.5, 0.3, 0.2]), np.array([0.7, -0.4, 0.9])
    path = q0 + (q1 - q0) * np.linspace(0, 1, 25)[:, None]
    limits = motion_limits(robot, velocity={"joint2": 1.0}, acceleration=accel, velocity_scale=scale)
    timed = time_parameterize(path, robot, limits, rate=10000.0)
    L = np.abs(q1 - q0)
    vs, as_ = (limits.velocity / L).min(), (limits.acceleration / L).min()  # along the path, s in [0, 1]
    expected = bang_coast_bang(1.0, vs, as_)
    assert timed.duration == pytest.approx(expected, rel=2e-3, abs=2e-4)
    assert timed.lower_bound == pytest.approx(1.0 / vs, rel=1e-9)


def test_min_duration_stretches_uniformly(planar):
    robot, _, result, fast = planar
    slow = time_parameterize(result, robot, rate=1000.0, min_duration=2 * fast.duration)
    assert slow.duration == pytest.approx(2 * fast.duration, abs=1e-3)
    np.testing.assert_allclose(slow.waypoint_time, fast.waypoint_time * slow.duration / fast.duration, rtol=1e-9)
    np.testing.assert_allclose(np.abs(slow.qd).max(0), np.abs(fast.qd).max(0) / 2, rtol=5e-3)


@pytest.mark.parametrize("kwargs, message", [
    ({"velocity": 0.0}, "velocity limit"),
    ({"velocity": -1.0}, "velocity limit"),
    ({"velocity": {"joint2": math.inf}}, "joint 'joint2'"),
    ({"acceleration": {"joint9": 1.0}}, "no joint named 'joint9'"),
    ({"acceleration": [1.0, 2.0]}, "expected 3 values"),
    ({"velocity_scale": math.nan}, "velocity scale"),
])
def test_bad_limits_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        motion_limits(tgo.Robot.builtin("planar3"), **kwargs)


def test_a_joint_without_a_velocity_limit_is_refused_until_one_is_given(tmp_path):
    robot, _ = planar3_without_a_velocity_limit()
    assert math.isnan(robot.max_velocity[0])
    with pytest.raises(ValueError, match="--max-velocity joint1=V"):
        motion_limits(robot)
    assert motion_limits(robot, velocity={"joint1": 1.5}).velocity.tolist() == [1.5, 2.0, 2.0]


def test_tgo_plan_writes_a_timed_trajectory_and_bags_that_equal_it(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / "run"
    code = cli.main(["plan", *PLANAR, "--iterations", "20", "--rate", "1000", "--max-velocity", "0.5x",
                     "--out", str(out), "--quiet"])
    stdout = capsys.readouterr().out
    assert code == cli.EXIT_OK, stdout
    assert "timed" in stdout and "lower bound" in stdout
    timing = check_written_timing(out, np.full(3, 1.0), np.full(3, 2.0))
    assert timing["limits_used"]["joint1"] == {"velocity": 1.0, "velocity_source": "urdf x 0.5",
                                               "acceleration": 2.0, "acceleration_source": "default"}
    assert timing["check"]["collision_free"] and timing["rate_hz"] == 1000.0
    csv = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    names = ["joint1", "joint2", "joint3"]
    for bag, store in (("trajectory.bag", Stores.ROS1_NOETIC), ("trajectory_ros2", Stores.ROS2_HUMBLE)):
        with AnyReader([out / bag], default_typestore=get_typestore(store)) as reader:
            (conn,) = reader.connections
            assert conn.topic == "/joint_trajectory" and conn.msgtype == "trajectory_msgs/msg/JointTrajectory"
            msgs = [reader.deserialize(raw, conn.msgtype) for _, _, raw in reader.messages()]
        assert len(msgs) == 1 and list(msgs[0].joint_names) == names
        pts = msgs[0].points
        t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in pts])
        table = np.column_stack([t, [p.positions for p in pts], [p.velocities for p in pts], [p.accelerations for p in pts]])
        np.testing.assert_allclose(table, csv, rtol=0, atol=1e-9)
    with np.load(out / "trajectory.npz") as f:
        np.testing.assert_allclose(f["q"], csv[:, 1:4], atol=1e-12)
        assert f["waypoints"].shape == (64, 3) and f["waypoint_time"][-1] == csv[-1, 0]


def test_the_timed_check_catches_a_spline_that_cuts_an_obstacle_between_free_waypoints(tmp_path, capsys):
    """Three waypoints, and a ball placed where the arm passes along the spline through them (a
    parabola per joint) but not along their linear interpolation: the waypoints' dense check
    passes, tgo time exits 1 and names the time of the first contact, which the written samples
    confirm."""
    from tgo.core.trajectory import upsample

    robot = tgo.Robot.builtin("planar3")
    wp = np.array([[0.0, 0.0, 0.0], [0.6, 1.6, -1.0], [1.2, 0.0, 0.0]])
    timed = time_parameterize(wp, robot, rate=1000.0)
    spline = robot.sphere_centers(torch.as_tensor(timed.at(np.linspace(0, timed.duration, 101))[0]))[0].reshape(-1, 2)
    linear = robot.sphere_centers(upsample(torch.as_tensor(wp)[None], 50)[0])[0].reshape(-1, 2)
    away = (torch.cdist(spline, linear) - robot.body_radii.max()).amin(1)  # clearance from the linear sweep
    tip = spline[int(away.argmax())]  # a body sphere's centre on the spline, far from the linear sweep
    radius = 0.5 * float(away.max())
    assert radius > 0.05
    scene = tmp_path / "ball.yaml"
    scene.write_text(f"spheres:\n  - {{name: ball, center: [{float(tip[0])!r}, {float(tip[1])!r}], radius: {radius!r}}}\n")
    ball = tgo.Scene.spheres(tip[None], torch.tensor([radius], dtype=torch.float64))
    free, clearance = tgo.collision_check(robot, ball, torch.as_tensor(wp)[None])
    assert bool(free[0]) and float(clearance[0]) > 0.04  # the waypoints' check passes
    path = tmp_path / "path.csv"
    np.savetxt(path, wp, delimiter=",", header="joint1,joint2,joint3", comments="")
    out = tmp_path / "timed"
    code = cli.main(["time", str(path), "--robot", "planar3", "--obstacles", str(scene), "--rate", "1000",
                     "--out", str(out)])
    stdout = capsys.readouterr().out
    assert code == cli.EXIT_COLLISION, stdout
    m = json.loads((out / "metrics.json").read_text())["timing"]["check"]
    assert not m["collision_free"] and m["first_contact"]["clearance_m"] <= 0
    t_hit = m["first_contact"]["time_s"]
    assert f"first touches an obstacle at t = {t_hit:.3f} s" in stdout
    # the written samples, checked independently, first collide at that time (within a sample)
    with np.load(out / "trajectory.npz") as f:
        t, q = f["time"], torch.as_tensor(f["q"])
    c = tgo.configuration_clearance(robot, ball, q[None])[0].amin(-1).numpy()
    assert (c <= 0).any() and abs(t[np.flatnonzero(c <= 0)[0]] - t_hit) <= 1.5e-3


@pytest.mark.parametrize("flags, message", [
    (["--max-velocity", "joint1=0"], "--max-velocity joint1: expected a positive finite number"),
    (["--max-velocity", "-1"], "--max-velocity: expected a positive finite number"),
    (["--max-acceleration", "joint2=inf"], "--max-acceleration joint2: expected a positive finite number"),
    (["--max-acceleration", "nan"], "--max-acceleration: expected a positive finite number"),
    (["--max-velocity", "0x"], "scale"),
    (["--max-velocity", "elbow=1.0"], "no joint named 'elbow'"),
    (["--rate", "0"], "--rate: expected a positive number"),
    (["--rate", "-100"], "--rate: expected a positive number"),
    (["--rate", "inf"], "--rate"),
])
def test_bad_timing_input_is_exit_2_with_one_line_and_no_output(tmp_path, capsys, flags, message):
    out = tmp_path / "run"
    code = cli.main(["plan", *PLANAR, "--iterations", "3", *flags, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_INPUT and message in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_a_limits_yaml_and_the_flags_that_win_over_it(tmp_path, capsys):
    limits = tmp_path / "limits.yaml"
    limits.write_text("velocity: {joint1: 1.0}\nvelocity_scale: 0.5\nacceleration: 3.0\n")
    out = tmp_path / "run"
    code = cli.main(["plan", *PLANAR, "--iterations", "5", "--limits", str(limits), "--max-acceleration", "joint3=1.5",
                     "--out", str(out), "--quiet"])
    assert code == cli.EXIT_OK, capsys.readouterr().err
    used = json.loads((out / "metrics.json").read_text())["timing"]["limits_used"]
    assert [used[j]["velocity"] for j in ("joint1", "joint2", "joint3")] == [0.5, 1.0, 1.0]
    assert [used[j]["acceleration"] for j in ("joint1", "joint2", "joint3")] == [3.0, 3.0, 1.5]  # the flag wins for its joint
    bad = tmp_path / "bad.yaml"
    bad.write_text("velocity: {joint1: 1.0}\nspeed: 2\n")
    code = cli.main(["plan", *PLANAR, "--limits", str(bad), "--out", str(tmp_path / "bad"), "--quiet"])
    assert code == cli.EXIT_INPUT and "unknown key 'speed'" in capsys.readouterr().err


def test_the_readme_panda_example_timed_at_1khz(tmp_path, capsys):
    """The README's Panda command, sampled at 1 kHz: the CSV's finite differences keep the
    URDF's velocity limits and the default accelerations (1 %), some limit is active, and the
    timed trajectory is as collision-free as the plan."""

    D = tgo.data_path("panda_scenes")
    out = tmp_path / "panda_mid"
    config = Path(__file__).parents[1] / "conf" / "cli" / "panda.yaml"
    code = cli.main(["plan", "--robot", "panda", "--demos", str(tgo.data_path("panda_demos.npz")), "--context", "0.5",
                     "0.02", "0.015", "--point-cloud", str(D / "mid_can.ply"), "--point-cloud", str(D / "mid_obstacles.ply"),
                     "--config", str(config), "--smooth", "3", "--rate", "1000", "--out", str(out), "--quiet"])
    assert code == cli.EXIT_OK, capsys.readouterr().err
    velocity = np.array([2.175] * 4 + [2.61] * 3)  # panda_collision.urdf
    timing = check_written_timing(out, velocity, DEFAULT_ACCELERATION_PER_VELOCITY * velocity)
    assert timing["check"]["collision_free"] and timing["check"]["min_clearance_m"] > 0.01
    with np.load(out / "trajectory.npz") as f:
        assert f["waypoints"].shape == (64, 7) and f["q"].shape[0] == round(timing["duration_s"] * 1000) + 1


def test_tgo_time_refuses_a_joint_without_a_velocity_limit_and_reads_back_a_written_csv(tmp_path, capsys):
    """A URDF joint without <limit velocity> is exit 2 naming the flag until --max-velocity gives
    it; a timed trajectory.csv reads back as a path (tgo time) and as a demonstration (tgo plan)."""
    _, urdf = planar3_without_a_velocity_limit()
    path = tmp_path / "arm.urdf"
    path.write_text(urdf.replace('velocity="2"', 'velocity="0"', 1))
    waypoints = tmp_path / "path.csv"
    np.savetxt(waypoints, [[0.0, 0.2, 0.1], [0.5, 0.6, 0.3], [1.0, 0.4, 0.2]], delimiter=",",
               header="joint1,joint2,joint3", comments="")
    spheres = str(Path(tgo.__file__).parent / "robots" / "planar3.yaml")
    argv = ["time", str(waypoints), "--robot", str(path), "--body-spheres", spheres, "--task-axes", "0", "1"]
    code = cli.main([*argv, "--out", str(tmp_path / "no")])
    err = capsys.readouterr().err
    assert code == cli.EXIT_INPUT and "--max-velocity joint1=V" in err and not (tmp_path / "no").exists()
    out = tmp_path / "yes"
    assert cli.main([*argv, "--max-velocity", "joint1=1.0", "--rate", "1000", "--out", str(out)]) == cli.EXIT_OK
    timing = check_written_timing(out, np.array([1.0, 2.0, 2.0]), np.array([2.0, 4.0, 4.0]))
    assert timing["limits_used"]["joint1"]["velocity_source"] == "given"
    capsys.readouterr()
    # the written CSV as a path again: the same waypoints, up to the samples (the first and last exactly)
    again = tmp_path / "again"
    assert cli.main(["time", str(out / "trajectory.csv"), "--robot", "planar3", "--out", str(again)]) == cli.EXIT_OK
    with np.load(again / "trajectory.npz") as f, np.load(out / "trajectory.npz") as g:
        np.testing.assert_allclose(f["waypoints"], g["q"], atol=0)
    # and as a demonstration for tgo plan
    code = cli.main(["plan", "--robot", "planar3", "--demos", str(out / "trajectory.csv"), str(again / "trajectory.csv"),
                     "--iterations", "3", "--out", str(tmp_path / "plan"), "--quiet"])
    assert code == cli.EXIT_OK, capsys.readouterr().err


def test_waypoints_on_a_joint_limit_get_a_path_that_keeps_it():
    """A cubic spline through waypoints that rest on a joint's upper limit overshoots it (the
    timed check says when and by how much); "auto" then takes the monotone PCHIP path instead,
    which stays within the limits and still passes every waypoint."""
    robot = tgo.Robot.builtin("planar3")
    j2 = np.array([1.6, 2.2, 2.6, 2.6, 2.6, 2.2, 1.6])
    wp = np.stack([np.linspace(0.0, 1.2, 7), j2, np.full(7, 0.3)], 1)
    cubic = time_parameterize(wp, robot, rate=1000.0, interpolation="cubic")
    check = tgo.check_timed(robot, None, cubic)
    assert cubic.interpolation == "cubic" and not check.within_limits and not check.ok
    t, joint, value, bound = check.first_limit_violation
    assert joint == "joint2" and value > bound == 2.6 and cubic.waypoint_time[2] < t < cubic.waypoint_time[4]
    assert "leaves the position limits at t = " in check.problems()[0]
    auto = time_parameterize(wp, robot, rate=1000.0)
    assert auto.interpolation == "pchip" and tgo.check_timed(robot, None, auto).ok
    assert auto.q[:, 1].max() <= 2.6
    np.testing.assert_allclose(auto.at(auto.waypoint_time)[0], wp, atol=1e-12)
    dt = 1.0 / auto.rate
    assert np.abs(np.diff(auto.q, 2, axis=0) / dt**2).max(0).max() <= 1.01 * 4.0
    with pytest.raises(ValueError, match="interpolation"):
        time_parameterize(wp, robot, interpolation="linear")
