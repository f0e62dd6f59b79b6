"""tgo.viz.recording, tgo.viz.drawing, tgo.viz.blueprint: write .rrd files (no viewer, no network) and read them back."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rerun as rr
import torch

from tgo.viz.blueprint import read_blueprint
from tgo.viz.drawing import covariance_ellipsoids, covariance_outlines
from tgo.viz.recording import Recording, read_recording

M, N, T, L = 3, 10, 4, 4


@pytest.fixture(autouse=True)
def _strict_no_viewer(monkeypatch):
    """Raise on rerun logging errors; fail if anything tries to reach a viewer or the network."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("RERUN", raising=False)

    def forbidden(*args, **kwargs):
        raise AssertionError("tgo.viz.recording must not spawn a viewer or open a connection")

    for name in ("spawn", "connect_grpc", "serve_grpc", "serve_web", "serve_web_viewer"):
        if hasattr(rr, name):
            monkeypatch.setattr(rr, name, forbidden)
        if hasattr(rr.RecordingStream, name):
            monkeypatch.setattr(rr.RecordingStream, name, forbidden)
    prev = rr.error_utils.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(prev)


def _synthetic(P: int, torch_inputs: bool):
    g = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, N)
    base = np.stack([s, np.sin(math.pi * s), 0.5 * s][:P], axis=-1)  # (N, P)
    demos = base[None] + 0.02 * g.standard_normal((M, N, P))
    mean = demos.mean(0)
    dev = demos - mean
    cov = np.einsum("mni,mnj->nij", dev, dev) / (M - 1) + 1e-6 * np.eye(P)
    hist = base[None] + 0.1 * np.linspace(1.0, 0.0, T)[:, None, None]  # (T, N, P)
    links = np.cumsum(0.3 * g.standard_normal((N, L, P)), axis=1)
    data = dict(
        demos=demos,
        mean=mean,
        cov=cov,
        centers=np.array([[0.5, 0.6, 0.0][:P], [0.2, 0.1, 0.3][:P]]),
        radii=np.array([0.1, 0.05]),
        cloud=g.standard_normal((20, P)),
        hist_tgo=hist,
        hist_chomp=hist[::-1].copy(),
        links=links,
    )
    if torch_inputs:
        data = {k: torch.tensor(v, requires_grad=(k == "hist_tgo")) for k, v in data.items()}
    costs = {"smooth": np.linspace(3.0, 1.0, T), "obs": np.zeros(T), "demo": torch.linspace(2.0, 0.5, T)}
    return data, costs


@pytest.mark.parametrize("P,torch_inputs", [(2, False), (3, True)])
def test_write_and_read_back(tmp_path, P, torch_inputs):
    d, costs = _synthetic(P, torch_inputs)
    path = tmp_path / "sub" / f"exp_p{P}.rrd"
    with Recording(path, recording_name=f"test P={P}") as rec:
        rec.log_demonstrations(d["demos"])
        rec.log_distribution(d["mean"], d["cov"], n_sigma=2.0, every=2)
        rec.log_spheres(d["centers"], d["radii"])
        rec.log_points(d["cloud"], "world/cloud")
        rec.log_path("initial", d["hist_tgo"][0])
        rec.log_iterations("tgo", d["hist_tgo"])
        rec.log_iterations("chomp", d["hist_chomp"])
        rec.log_costs("tgo", costs)
        rec.log_costs("chomp", {"smooth": costs["smooth"]})
        rec.log_arm("tgo", d["links"])
    assert rec.closed
    rec.close()  # idempotent
    with pytest.raises(RuntimeError):
        rec.log_path("late", d["mean"])
    assert path.is_file() and path.stat().st_size > 0

    info = read_recording(path)
    assert set(info) == {"entities", "timelines", "num_chunks"}
    assert info["entities"] == sorted(info["entities"])
    ents = set(info["entities"])
    expected = {
        "world",
        *(f"world/demos/{m}" for m in range(M)),
        "world/distribution/mean",
        "world/distribution/covariance",
        "world/obstacles",
        "world/cloud",
        "world/paths/initial",
        "world/plans/tgo/ee",
        "world/plans/chomp/ee",
        "world/arm/tgo",
        "world/arm/tgo/joints",
        "world/arm/tgo/ee_trace",
        "costs/tgo/smooth",
        "costs/tgo/obs",
        "costs/tgo/demo",
        "costs/chomp/smooth",
    }
    assert expected <= ents, expected - ents
    assert "world/demos/3" not in ents
    assert "costs/chomp/obs" not in ents
    assert not any(e.startswith("/") or e.startswith("__") for e in ents)
    assert {"iteration", "waypoint"} <= set(info["timelines"])
    assert info["num_chunks"] >= len(expected)


def test_no_arm_means_no_waypoint_timeline(tmp_path):
    d, costs = _synthetic(2, False)
    path = tmp_path / "static.rrd"
    rec = Recording(path)
    rec.log_demonstrations(d["demos"])
    rec.log_spheres(d["centers"], d["radii"])
    rec.close()
    info = read_recording(path)
    assert "waypoint" not in info["timelines"]
    assert "iteration" not in info["timelines"]
    assert "world/arm/tgo" not in info["entities"]
    assert {"world/demos/0", "world/obstacles"} <= set(info["entities"])

    path2 = tmp_path / "iters.rrd"
    with Recording(path2) as rec:
        rec.log_iterations("tgo", d["hist_tgo"])
    info2 = read_recording(path2)
    assert "iteration" in info2["timelines"] and "waypoint" not in info2["timelines"]


def test_read_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "nope.rrd")


def test_bad_shapes_raise(tmp_path):
    with Recording(tmp_path / "bad.rrd") as rec:
        with pytest.raises(ValueError):
            rec.log_demonstrations(np.zeros((N, 2)))  # missing M axis
        with pytest.raises(ValueError):
            rec.log_arm("tgo", np.zeros((N, L, 4)))  # P = 4


@pytest.mark.parametrize("P", [2, 3])
def test_covariance_ellipsoids_reconstruct(P):
    g = np.random.default_rng(1)
    A = g.standard_normal((5, P, P))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(P)
    half, quat = covariance_ellipsoids(cov, n_sigma=2.0)
    assert half.shape == (5, 3) and quat.shape == (5, 4)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0)
    for k in range(5):
        x, y, z, w = quat[k]
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        S = R @ np.diag((half[k] / 2.0) ** 2) @ R.T  # (n_sigma = 2) -> covariance
        np.testing.assert_allclose(S[:P, :P], cov[k], atol=1e-9)
        if P == 2:
            np.testing.assert_allclose(half[k, 2], 1e-3)
            np.testing.assert_allclose(R[2], [0.0, 0.0, 1.0], atol=1e-12)


# ---------------------------------------------------------------------- blueprint and 2-D logging
def _chunk_columns(path, entity):
    """{component name: last value} of the recording-store chunks of ``entity``."""
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") == entity:
            batch = chunk.to_record_batch()
            for name, column in zip(batch.schema.names, batch.columns):
                out.setdefault(name, []).extend(column.to_pylist() if ":" in name else [])
    return out


def _experiment(path, P, torch_inputs):
    """A recording as the experiments write one: two planners, zero-weight terms, arm and body."""
    d, _ = _synthetic(P, torch_inputs)
    weights = {"tgo": {"smooth": 1.0, "obs": 1000.0, "demo": 0.01, "man": 0.0},
               "chomp": {"smooth": 1.0, "obs": 1000.0, "demo": 0.0, "man": 0.0}}
    terms = {"total": np.linspace(5.0, 1.0, T), "smooth": np.linspace(3.0, 1.0, T), "obs": np.linspace(1e-3, 0.0, T),
             "demo": np.linspace(20.0, 10.0, T), "man": np.zeros(T)}
    with Recording(path, application_id="tgo_test") as rec:
        rec.log_demonstrations(d["demos"])
        rec.log_distribution(d["mean"], d["cov"], n_sigma=2.0)
        rec.log_spheres(d["centers"], d["radii"])
        for name in ("tgo", "chomp"):
            rec.log_iterations(name, d[f"hist_{name}"])
            rec.log_costs(name, terms, weights=weights[name])
            rec.log_arm(name, d["links"])
            rec.log_body(name, d["links"][:, 1:], np.full(L - 1, 0.05))
    return terms, weights


@pytest.mark.parametrize("P,torch_inputs", [(2, False), (3, True)])
def test_blueprint_read_back(tmp_path, P, torch_inputs):
    path = tmp_path / f"exp_p{P}.rrd"
    terms, weights = _experiment(path, P, torch_inputs)
    bp = read_blueprint(path)
    assert bp["application_id"] == "tgo_test" and bp["timeline"] == "iteration"
    scene, *plots = bp["views"]
    assert scene["kind"] == ("2D" if P == 2 else "3D")
    assert (scene["origin"], scene["contents"]) == (("/", ["world/**"]) if P == 2 else ("world", ["$origin/**"]))
    assert "iteration" in scene["name"] and "waypoint" in scene["name"]  # both timelines named in the layout
    assert [v["kind"] for v in plots] == ["TimeSeries", "TimeSeries"]
    assert [v["name"] for v in plots] == ["tgo cost per iteration", "chomp cost per iteration"]
    for view, name in zip(plots, ("tgo", "chomp")):  # one plot per planner: its weighted terms and the total
        expected = ["total"] + [t for t in ("smooth", "obs", "demo", "man") if weights[name][t] > 0]
        assert view["contents"] == [f"costs/{name}/{t}" for t in expected]
    drawn = {c for v in bp["views"] for c in v["contents"]}
    assert not drawn & {"costs/tgo/man", "costs/chomp/demo", "costs/chomp/man"}
    ents = set(read_recording(path)["entities"])
    assert not ents & {"costs/tgo/man", "costs/chomp/demo", "costs/chomp/man"}  # zero weight: not logged either
    assert {"world/arm/tgo/links", "world/arm/chomp/links", "costs/chomp/obs"} <= ents
    # the scene view takes most of the viewport
    assert scene["area"] == pytest.approx(0.75) and all(v["area"] < scene["area"] for v in plots)
    assert sum(v["area"] for v in bp["views"]) == pytest.approx(1.0)


def test_weighted_costs_read_back(tmp_path):
    path = tmp_path / "costs.rrd"
    terms, weights = _experiment(path, 2, False)
    for term in ("smooth", "obs", "demo"):
        cols = _chunk_columns(path, f"costs/tgo/{term}")
        values = np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1) for v in cols["Scalars:scalars"]])
        np.testing.assert_allclose(values, weights["tgo"][term] * terms[term], rtol=1e-6)  # float32 in the file
        assert cols["SeriesLines:names"][-1] == [f"tgo: {weights['tgo'][term]:g} × {term}"]
    total = _chunk_columns(path, "costs/tgo/total")["Scalars:scalars"]
    np.testing.assert_allclose(np.concatenate([np.asarray(v).reshape(-1) for v in total]), terms["total"], rtol=1e-6)


def test_planar_data_are_2d(tmp_path):
    """A planar recording stores 2-D archetypes and two coordinates, never a third."""
    path = tmp_path / "planar.rrd"
    _experiment(path, 2, False)
    demo = _chunk_columns(path, "world/demos/0")
    assert "LineStrips2D:strips" in demo and not any("3D" in k for k in demo)
    assert all(len(p) == 2 for strip in demo["LineStrips2D:strips"][-1] for p in strip)
    for entity, component in (("world/obstacles", "Points2D:positions"), ("world/arm/tgo/links", "Points2D:positions"),
                              ("world/distribution/covariance", "LineStrips2D:strips"),
                              ("world/plans/tgo/ee", "LineStrips2D:strips")):
        cols = _chunk_columns(path, entity)
        assert component in cols and not any("3D" in k for k in cols), (entity, sorted(cols))
    body = _chunk_columns(path, "world/arm/tgo/links")
    assert len(body["Points2D:positions"]) == N and all(len(row) == L - 1 for row in body["Points2D:positions"])


def test_mixed_task_dimensions_raise(tmp_path):
    d2, _ = _synthetic(2, False)
    d3, _ = _synthetic(3, False)
    with Recording(tmp_path / "mixed.rrd") as rec:
        rec.log_demonstrations(d2["demos"])
        with pytest.raises(ValueError, match="P = 2"):
            rec.log_path("tgo", d3["mean"])
        with pytest.raises(ValueError, match="radii"):
            rec.log_body("tgo", d2["links"], np.ones(L + 1))


def test_covariance_outlines_lie_on_the_n_sigma_ellipse():
    g = np.random.default_rng(2)
    A = g.standard_normal((6, 2, 2))
    cov = A @ np.swapaxes(A, 1, 2) + 0.05 * np.eye(2)
    mean = g.standard_normal((6, 2))
    pts = covariance_outlines(mean, cov, n_sigma=2.0, segments=40)  # (6, 41, 2)
    assert pts.shape == (6, 41, 2)
    np.testing.assert_allclose(pts[:, 0], pts[:, -1])  # closed
    dev = pts - mean[:, None]
    maha = np.einsum("ksi,kij,ksj->ks", dev, np.linalg.inv(cov), dev)
    np.testing.assert_allclose(maha, 4.0, rtol=1e-9)  # (x-mu)^T C^-1 (x-mu) = n_sigma^2


def test_read_blueprint_without_one(tmp_path):
    path = tmp_path / "plain.rrd"
    stream = rr.RecordingStream("tgo_plain", default_enabled=True)
    stream.save(path)
    stream.log("world/p", rr.Points3D(np.zeros((2, 3))), static=True)
    stream.flush()
    stream.disconnect()
    with pytest.raises(ValueError, match="no blueprint"):
        read_blueprint(path)
    with pytest.raises(FileNotFoundError):
        read_blueprint(tmp_path / "nope.rrd")


@pytest.fixture(scope="module")
def normalized_plans():
    """tgo and CHOMP plans of the planar arm with ``cost_scale: normalized`` and the weights
    (1, 1000, 1, 0), which the planner scales (smoothness by 1/c_smooth of the demos' mean)."""
    import tgo
    from common import obstacle_on_mean, planar_guide

    robot, guide = planar_guide(30)
    scene = obstacle_on_mean(guide, 0.5)
    given = tgo.Weights(smooth=1.0, obs=1000.0, demo=1.0, man=0.0)
    results = {m: tgo.Planner(robot, tgo.PlannerConfig(method=m, cost_scale="normalized", weights=given,
                                                       iterations=3)).plan(guide.mean_q, scene, guide)
               for m in ("tgo", "chomp")}
    return robot, results


def test_cost_labels_name_the_weights_as_given(tmp_path, normalized_plans):
    """The legend names the weights the user gave, (1, 1000, 1, 0), and marks a term whose weight
    the normalization scaled; each curve is the term as it enters the total."""
    robot, results = normalized_plans
    path = tmp_path / "normalized.rrd"
    with Recording(path) as rec:
        for m, res in results.items():
            rec.log_plan(m, robot, res)
    expected = {"tgo": {"smooth": "tgo: 1 × smooth (normalized)", "obs": "tgo: 1000 × obs", "demo": "tgo: 1 × demo"},
                "chomp": {"smooth": "chomp: 1 × smooth (normalized)", "obs": "chomp: 1000 × obs"}}
    for m, res in results.items():
        applied = res.term_weights(0)
        assert applied["smooth"] != pytest.approx(1.0) and applied["obs"] == pytest.approx(1000.0)  # what was scaled
        for term, label in expected[m].items():
            cols = _chunk_columns(path, f"costs/{m}/{term}")
            assert cols["SeriesLines:names"][-1] == [label], (m, term)
            values = np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1) for v in cols["Scalars:scalars"]])
            np.testing.assert_allclose(values, applied[term] * res.term_costs[term][0].numpy(), rtol=1e-6)
    ents = set(read_recording(path)["entities"])
    assert not ents & {"costs/tgo/man", "costs/chomp/demo", "costs/chomp/man"}  # zero weight: not logged


def test_scene_title_names_both_timelines_without_a_history(tmp_path, normalized_plans):
    """A plan without its per-iteration history (as ``tgo plan`` and the batch experiments record)
    still has both timelines, and the scene view's title names both."""
    robot, results = normalized_plans
    assert results["tgo"].history is None
    path = tmp_path / "no_history.rrd"
    with Recording(path) as rec:
        rec.log_plan("tgo", robot, results["tgo"])
    assert {"iteration", "waypoint"} <= set(read_recording(path)["timelines"])
    scene = read_blueprint(path)["views"][0]
    assert "timeline iteration" in scene["name"] and "timeline waypoint" in scene["name"], scene["name"]
