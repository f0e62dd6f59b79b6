"""tgo.viz.timed_recording: a timed plan on the duration timeline ``time``, read back from the .rrd file."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
import torch

from tgo.timing.parameterize import time_parameterize
from tgo.viz.blueprint import make_blueprint, read_blueprint, scene_view
from tgo.viz.recording import Recording, read_recording
from tgo.viz.timed_recording import frame_indices, log_timed, timed_plots

from common import readme_plan

MAX_FRAMES = 50


@pytest.fixture(autouse=True)
def _strict():
    """Raise on rerun logging errors instead of warning."""
    prev = rr.error_utils.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(prev)


@pytest.fixture(scope="module")
def timed_plan():
    robot, _, result = readme_plan()
    return robot, result, time_parameterize(result, robot, rate=100.0)


@pytest.fixture(scope="module")
def recorded(timed_plan, tmp_path_factory):
    robot, result, timed = timed_plan
    path = tmp_path_factory.mktemp("timed") / "timed.rrd"
    with Recording(path) as rec:
        rec.log_plan("tgo", robot, result)
        logged = log_timed(rec, "tgo", robot, timed, max_frames=MAX_FRAMES)
    return path, logged


def _series(path, entity):
    """(times in s (T,), values (T, S)) of the temporal ``Scalars`` of ``entity``, sorted by time."""
    from rerun.chunk import RrdReader

    times, values = [], []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        cols = dict(zip(batch.schema.names, batch.columns))
        assert pa.types.is_duration(cols["time"].type), cols["time"].type  # rerun's duration timeline
        times.append(cols["time"].cast(pa.int64()).to_numpy() * 1e-9)
        values.extend(np.asarray(v, dtype=np.float64) for v in cols["Scalars:scalars"].to_pylist())
    assert times, f"no temporal scalars at {entity}"
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.stack(values)[order]


def _rows(path, entity, component):
    """(times in s, rows) of a temporal component of ``entity``, sorted by time."""
    from rerun.chunk import RrdReader

    times, rows = [], []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") == entity and not chunk.is_static:
            cols = dict(zip(chunk.to_record_batch().schema.names, chunk.to_record_batch().columns))
            times.append(cols["time"].cast(pa.int64()).to_numpy() * 1e-9)
            rows.extend(cols[component].to_pylist())
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], [rows[i] for i in order]


def test_timeline_and_entities(timed_plan, recorded):
    robot, _, _ = timed_plan
    path, logged = recorded
    info = read_recording(path)
    assert "time" in info["timelines"]
    ents = set(info["entities"])
    assert set(logged) <= ents, set(logged) - ents
    for joint in ("joint1", "joint2", "joint3"):
        assert {f"timing/velocity/{joint}", f"timing/velocity/{joint}_limit",
                f"timing/velocity_fraction/{joint}"} <= ents
    assert {"world/timed/tgo", "world/timed/tgo/joints", "world/timed/tgo/ee_trace", "world/timed/tgo/path"} <= ents
    assert {"iteration", "waypoint"} <= set(info["timelines"])  # the plan's own timelines are kept


def test_velocities_and_limits_read_back(timed_plan, recorded):
    _, _, timed = timed_plan
    path, _ = recorded
    T = timed.time.shape[0]
    assert T > MAX_FRAMES  # every sample is logged, not only the frames
    for j, joint in enumerate(timed.joint_names):
        t, v = _series(path, f"timing/velocity/{joint}")
        assert v.shape == (T, 1)
        np.testing.assert_allclose(t, timed.time, atol=1e-8)  # ns ticks in the file
        np.testing.assert_allclose(v[:, 0], timed.qd[:, j], rtol=0.0, atol=1e-9)
        vmax = timed.limits.velocity[j]
        t, lim = _series(path, f"timing/velocity/{joint}_limit")
        np.testing.assert_allclose(t, [0.0, timed.duration], atol=1e-8)
        np.testing.assert_allclose(lim, [[vmax, -vmax]] * 2, rtol=0.0, atol=1e-12)
        _, frac = _series(path, f"timing/velocity_fraction/{joint}")
        np.testing.assert_allclose(frac[:, 0], timed.qd[:, j] / vmax, rtol=0.0, atol=1e-9)
        assert np.abs(frac).max() <= 1.0 + 1e-6  # the timing keeps the limit
    _, unit = _series(path, "timing/velocity_fraction/limit")
    np.testing.assert_array_equal(unit, [[1.0, -1.0]] * 2)


def test_arm_frames_span_the_motion(timed_plan, recorded):
    robot, result, timed = timed_plan
    path, _ = recorded
    t, strips = _rows(path, "world/timed/tgo", "LineStrips2D:strips")
    assert len(strips) == MAX_FRAMES and all(len(row) == 1 for row in strips)
    assert t[0] == pytest.approx(0.0, abs=1e-8) and t[-1] == pytest.approx(timed.duration, abs=1e-8)
    assert np.all(np.diff(t) > 0)
    L = robot.skeleton(result.trajectory[0, :1]).shape[1]
    assert all(len(row[0]) == L for row in strips)
    # first and last frames: the arm at the plan's start and goal (positions are float32 in the file)
    ends = robot.skeleton(result.trajectory[0, [0, -1]]).numpy()
    np.testing.assert_allclose(np.asarray(strips[0][0]), ends[0], atol=1e-5)
    np.testing.assert_allclose(np.asarray(strips[-1][0]), ends[1], atol=1e-5)
    # mid frames: the arm at the logged time, evaluated through the timed trajectory's own spline
    q_mid, _, _ = timed.at(t[MAX_FRAMES // 2])
    mid = robot.skeleton(torch.as_tensor(q_mid)[None]).numpy()[0]
    np.testing.assert_allclose(np.asarray(strips[MAX_FRAMES // 2][0]), mid, atol=1e-5)
    _, trace = _rows(path, "world/timed/tgo/ee_trace", "LineStrips2D:strips")
    assert [len(row[0]) for row in trace] == list(range(1, MAX_FRAMES + 1))  # grows frame by frame
    np.testing.assert_allclose(np.asarray(trace[-1][0][-1]), ends[1, -1], atol=1e-5)


def test_timed_plots_in_a_blueprint(timed_plan, recorded, tmp_path):
    robot, result, timed = timed_plan
    _, logged = recorded
    plots = timed_plots(robot)
    assert set(plots) == {"joint velocities vs limits", "joint velocity / limit"}
    assert {e for ents in plots.values() for e in ents} <= set(logged)
    assert {f"timing/velocity/joint{j}" for j in (1, 2, 3)} <= set(plots["joint velocities vs limits"])
    path = tmp_path / "layout.rrd"
    with Recording(path) as rec:
        log_timed(rec, "tgo", robot, timed, plot_root="timing/tgo")
        rec.send_blueprint(make_blueprint(scene_view(rec.dims, None, None, []), timed_plots(robot, "timing/tgo"), "time"))
    bp = read_blueprint(path)
    assert bp["timeline"] == "time"
    view = next(v for v in bp["views"] if v["name"] == "joint velocities vs limits")
    assert view["kind"] == "TimeSeries" and "timing/tgo/velocity/joint2_limit" in view["contents"]


def test_frame_indices():
    idx = frame_indices(213, 50)
    assert idx.shape == (50,) and idx[0] == 0 and idx[-1] == 212 and np.all(np.diff(idx) > 0)
    assert np.ptp(np.diff(idx)) <= 1  # evenly spaced
    np.testing.assert_array_equal(frame_indices(7, 400), np.arange(7))
    with pytest.raises(ValueError, match="max_frames"):
        frame_indices(10, 1)


def test_bad_inputs_raise(timed_plan, tmp_path):
    robot, _, timed = timed_plan
    with Recording(tmp_path / "bad.rrd") as rec:
        with pytest.raises(ValueError, match="timed.qd"):
            log_timed(rec, "tgo", robot, dataclasses.replace(timed, qd=timed.qd[:, :2]))
        with pytest.raises(ValueError, match="max_frames"):
            log_timed(rec, "tgo", robot, timed, max_frames=1)
        rec.log_path("other", np.zeros((4, 3)))  # fixes P = 3: the planar arm does not fit
        with pytest.raises(ValueError, match="P = 3"):
            log_timed(rec, "tgo", robot, timed)
