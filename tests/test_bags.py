"""Demonstrations from ROS bags (:mod:`tgo.demos.bags`), written here with rosbags' own writers: ROS 1 ``.bag``
and ROS 2 folders with ``.db3`` and ``.mcap`` storage, read back through the library and ``tgo plan``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

import tgo
from tgo import cli, inputs
from tgo.demos import bags

JOINTS = ["joint1", "joint2", "joint3"]
EPOCH_NS = 1_700_000_000 * 10**9
KINDS = {"ros1": ("demo_{}.bag", "db3", ""), "ros2_db3": ("demo_{}", "db3", "demo_{}.db3"),
         "ros2_mcap": ("demo_{}", "mcap", "demo_{}.mcap")}


def clean_demo(k: int, T: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Record times (T,) in ns from EPOCH_NS, unevenly spaced, and a planar3 motion (T, D) that rests
    on neither end (its first and last samples are the poses it rests in)."""
    rng = np.random.default_rng(seed + k)
    dt = rng.uniform(15e6, 35e6, T - 1).round().astype(np.int64)  # 15-35 ms, uneven
    ns = EPOCH_NS + k * 10**10 + np.r_[0, np.cumsum(dt)]
    s = np.linspace(0.0, 1.0, T)[:, None]
    q0 = np.array([0.3 + 0.05 * k, 0.8, 0.6])
    q1 = np.array([1.8, -0.5 + 0.05 * k, 0.4])
    q = q0 + (q1 - q0) * (3 * s**2 - 2 * s**3) + 0.3 * np.sin(np.pi * s) * np.array([1.0, -0.5, 0.7 + 0.1 * k])
    return ns, q


def messy_messages(ns: np.ndarray, q: np.ndarray):
    """The clean demo as a real recording would have it: resting samples before and after, joints out
    of order plus a gripper joint, stale duplicates of some stamps (recorded first), header stamps out
    of order with the record order, and gripper-only messages from another publisher on the topic."""
    order = ["joint3", "gripper", "joint1", "joint2"]
    rest_before = ns[0] - np.arange(8, 0, -1) * 25_000_000
    rest_after = ns[-1] + np.arange(1, 7) * 25_000_000
    stamps = np.r_[rest_before, ns, rest_after]
    values = np.r_[np.repeat(q[:1], 8, 0), q, np.repeat(q[-1:], 6, 0)]
    msgs = [(int(t), order, np.r_[v[2], 0.04, v[0], v[1]]) for t, v in zip(stamps, values)]
    for i in (12, 20, 30):  # a stale message with the same stamp, recorded before the right one
        msgs.insert(msgs.index(next(m for m in msgs if m[0] == stamps[i])),
                    (int(stamps[i]), order, np.r_[9.0, 0.04, 9.0, 9.0]))
    for i in (15, 25):  # header stamps out of order: neighbours recorded swapped
        msgs[i], msgs[i + 1] = msgs[i + 1], msgs[i]
    for i in (5, 18):
        msgs.insert(i, (int(msgs[i][0]) + 1, ["gripper"], np.r_[0.04]))
    record = int(stamps[0]) + np.arange(len(msgs)) * 1_000_000  # recorded 1 ms apart, in this order
    return [m[0] for m in msgs], [m[1] for m in msgs], np.array([np.pad(m[2], (0, 4 - len(m[2]))) for m in msgs]), record


def write_bag(folder: Path, kind: str, k: int) -> Path:
    name, storage, inner = KINDS[kind]
    ns, q = clean_demo(k)
    stamps, names, positions, record = messy_messages(ns, q)
    path = bags.write_joint_states(folder / name.format(k), stamps, names, positions, record_ns=record, storage=storage)
    return path / inner.format(k) if inner else path


def write_csv(folder: Path, k: int) -> Path:
    ns, q = clean_demo(k)
    path = folder / f"demo_{k}.csv"
    t = (ns - ns[0]) * 1e-9
    np.savetxt(path, np.hstack([t[:, None], q]), delimiter=",", header="time,joint1,joint2,joint3", comments="",
               fmt="%.17g")
    return path


def plan(argv, tmp: Path, name: str, capsys) -> tuple[int, np.ndarray, str]:
    out = tmp / name
    code = cli.main(["plan", "--robot", "planar3", "--iterations", "15", "--out", str(out), *map(str, argv)])
    err = capsys.readouterr().err
    assert code == cli.EXIT_OK, err
    with np.load(out / "trajectory.npz") as f:
        return code, f["waypoints"], err


def test_bags_of_each_kind_plan_as_the_same_demonstrations_in_csv(tmp_path, capsys):
    """Three bags per kind, with out-of-order joints, an extra joint, uneven, duplicate and out-of-order
    stamps and resting ends, give the plan of the clean demonstrations written as CSV files, to 1e-9."""
    ball = tmp_path / "ball.yaml"
    ball.write_text("spheres:\n  - {name: ball, center: [0.9, 0.9], radius: 0.1}\n")
    csvs = [write_csv(tmp_path, k) for k in range(3)]
    _, q_csv, _ = plan(["--obstacles", ball, "--demos", *csvs], tmp_path, "csv", capsys)
    for kind in KINDS:
        folder = tmp_path / kind
        folder.mkdir()
        paths = [write_bag(folder, kind, k) for k in range(3)]
        _, q_bag, err = plan(["--obstacles", ball, "--topic", "/joint_states", "--demos", *paths], tmp_path,
                             f"out_{kind}", capsys)
        np.testing.assert_allclose(q_bag, q_csv, rtol=0, atol=1e-9, err_msg=kind)
        assert "1 demonstration(s) from '/joint_states' (header stamps), 2 message(s) without all" in err
        m = json.loads((tmp_path / f"out_{kind}" / "metrics.json").read_text())
        assert np.mean(m["demonstrations"]["durations_s"]) == pytest.approx(np.mean([(clean_demo(k)[0][-1] - clean_demo(k)[0][0]) * 1e-9
                                                         for k in range(3)]), abs=1e-9)


def test_library_reads_what_was_written(tmp_path):
    path = write_bag(tmp_path, "ros1", 1)
    (seg,) = bags.read_demonstrations(path, JOINTS, trim_still=1e-6)
    ns, q = clean_demo(1)
    np.testing.assert_array_equal(seg.q, q)  # sorted, the stale duplicates dropped, the rest trimmed
    np.testing.assert_allclose(seg.t, (ns - ns[0]) * 1e-9, atol=1e-12)
    assert seg.skipped == 2 and seg.trimmed == (8, 6) and seg.stamps == "header"
    # without trimming the resting samples stay, and the stale duplicates are still gone
    (whole,) = bags.read_demonstrations(path, JOINTS)
    assert whole.q.shape == (40 + 14, 3) and np.abs(whole.q).max() < 9


def test_split_gap_gives_one_demonstration_per_segment(tmp_path):
    stamps, qs = [], []
    for k in range(3):
        ns, q = clean_demo(k)
        stamps.append(ns)
        qs.append(q)
    path = bags.write_joint_states(tmp_path / "all.bag", np.concatenate(stamps), JOINTS, np.concatenate(qs))
    segs = bags.read_demonstrations(path, JOINTS, split_gap=1.0)
    assert len(segs) == 3
    for seg, q in zip(segs, qs):
        np.testing.assert_array_equal(seg.q, q)
    assert len(bags.read_demonstrations(path, JOINTS)) == 1
    demos = inputs.load_demonstrations([path], tgo.Robot.builtin("planar3"), split_gap=1.0)
    assert demos.names == ("all_0", "all_1", "all_2")


def test_record_times_when_header_stamps_are_unset(tmp_path):
    ns, q = clean_demo(0)
    path = bags.write_joint_states(tmp_path / "nostamp.bag", np.zeros_like(ns), JOINTS, q, record_ns=ns)
    (seg,) = bags.read_demonstrations(path, JOINTS)
    assert seg.stamps == "record"
    np.testing.assert_allclose(seg.t, (ns - ns[0]) * 1e-9, atol=1e-12)
    np.testing.assert_array_equal(seg.q, q)


def test_trim_keeps_the_resting_pose_once():
    q = np.array([[0.0], [0.0005], [0.0], [0.1], [0.2], [0.3], [0.3004], [0.3]])
    assert bags._trim(q, 1e-3) == (2, 6)
    assert bags._trim(q, 0.0) == (0, 8)  # every sample differs from an end, or is one
    assert bags._trim(np.zeros((5, 2)), 1e-3) == (0, 0)


def test_a_still_bag_and_bad_settings_are_refused(tmp_path):
    ns, q = clean_demo(0)
    path = bags.write_joint_states(tmp_path / "still.bag", ns, JOINTS, np.repeat(q[:1], len(ns), 0))
    with pytest.raises(ValueError, match="0 distinct sample"):
        bags.read_demonstrations(path, JOINTS, trim_still=1e-3)
    with pytest.raises(ValueError, match="--split-gap: expected a positive"):
        bags.read_demonstrations(path, JOINTS, split_gap=0.0)
    with pytest.raises(ValueError, match=r"robot joint\(s\) \['joint1', 'joint2', 'joint3'\] not in the messages"):
        empty = bags.write_joint_states(tmp_path / "other.bag", ns[:0], JOINTS, q[:0])
        bags.read_demonstrations(empty, JOINTS)


def test_info_summarizes_a_bag(tmp_path, capsys):
    path = write_bag(tmp_path, "ros2_mcap", 0)
    n_messages = len(messy_messages(*clean_demo(0))[0])
    code = cli.main(["info", str(path), "--json"])
    out = capsys.readouterr().out
    assert code == cli.EXIT_OK
    info = json.loads(out)
    topic = info["topics"]["/joint_states"]
    assert info["kind"] == "ROS 2 bag" and topic["messages"] == n_messages
    assert topic["joint_names"] == ["joint3", "gripper", "joint1", "joint2"]
    assert info["duration_s"] == pytest.approx((n_messages - 1) * 1e-3)  # record times 1 ms apart
    assert topic["rate_hz"] == pytest.approx(1000.0)
    folder = path.parent
    assert cli.main(["info", str(folder)]) == cli.EXIT_OK
    assert "joint_names: ['joint3', 'gripper', 'joint1', 'joint2']" in capsys.readouterr().out
