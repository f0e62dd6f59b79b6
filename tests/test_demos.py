"""Tests for tgo.demos.demonstrations.Demonstrations: validation, DTW alignment, resampling, npz I/O."""

import json

import numpy as np
import pytest
import torch

from tgo.demos.demonstrations import Demonstrations


def smooth_q(t: np.ndarray) -> np.ndarray:
    """A smooth 3-joint trajectory q(t), t in [0, 1] -> (T, 3)."""
    return np.stack([np.sin(1.5 * np.pi * t), t**2, 0.5 * np.cos(np.pi * t) + 0.3 * t], axis=-1)


def rel_err(a: np.ndarray, ref: np.ndarray) -> float:
    """max |a - ref| / range(ref), per joint, worst joint."""
    return float((np.abs(a - ref) / (ref.max(0) - ref.min(0))).max())


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


# ---------------------------------------------------------------------- construction / validation
def test_basic_properties(rng):
    trajs = [rng.normal(size=(T, 4)) for T in (30, 50, 40)]
    ctx = rng.normal(size=(3, 2))
    d = Demonstrations(trajs, contexts=ctx)
    assert d.dof == 4
    assert d.num_demos == 3 and len(d) == 3
    assert d.lengths == (30, 50, 40)
    assert d.context_dim == 2
    np.testing.assert_array_equal(d.contexts, ctx)
    assert d.names == ("demo_000", "demo_001", "demo_002")
    for a, b in zip(d.trajectories, trajs):
        np.testing.assert_array_equal(a, b)
    # copies: mutating the input does not change the demos
    trajs[0][0, 0] = 99.0
    assert d.trajectories[0][0, 0] != 99.0


def test_accepts_tensors_and_3d_array(rng):
    a = rng.normal(size=(3, 20, 2))
    d1 = Demonstrations(a)
    d2 = Demonstrations([torch.as_tensor(x) for x in a])
    assert d1.lengths == d2.lengths == (20, 20, 20)
    np.testing.assert_array_equal(d1.as_tensor().numpy(), a)
    np.testing.assert_array_equal(d2.as_tensor().numpy(), a)


@pytest.mark.parametrize(
    "trajs, match",
    [
        ([np.zeros((10, 3))], "at least 2 demonstrations"),
        ([], "at least 2 demonstrations"),
        ([np.zeros((10, 3)), np.zeros(10)], r"demo 1: expected a 2-D array \(T, D\), got shape \(10,\)"),
        ([np.zeros((10, 3)), np.zeros((2, 10, 3))], "2-D"),
        ([np.zeros((10, 3)), np.zeros((12, 4))], r"expected \(T, D\) with D=3, got \(12, 4\)"),
        ([np.zeros((10, 3)), np.zeros((1, 3))], "at least T=2"),
        ([np.zeros((10, 3)), "abc"], "numeric"),
        (np.zeros((10, 3)), "shape"),
    ],
)
def test_malformed_trajectories(trajs, match):
    with pytest.raises(ValueError, match=match):
        Demonstrations(trajs)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_reports_demo_and_sample(bad):
    b = np.zeros((10, 3))
    b[7, 2] = bad
    with pytest.raises(ValueError, match=r"demo 1: expected finite values, got .* at sample 7 \(joint 2\)"):
        Demonstrations([np.zeros((10, 3)), b])


@pytest.mark.parametrize(
    "ctx, match",
    [
        (np.zeros((3, 2)), r"expected \(M, S\) with M=2"),
        (np.zeros(2), r"expected \(M, S\)"),
        (np.zeros((2, 2, 1)), r"expected \(M, S\)"),
        (np.array([[0.0, 1.0], [np.nan, 0.0]]), "finite"),
        (np.array([[0.0, np.inf], [1.0, 0.0]]), "finite"),
    ],
)
def test_malformed_contexts(ctx, match):
    with pytest.raises(ValueError, match=match):
        Demonstrations([np.zeros((10, 3)), np.zeros((11, 3))], contexts=ctx)


def test_nonfinite_context_names_demo_and_entry():
    ctx = np.array([[0.0, 1.0], [2.0, np.nan]])
    with pytest.raises(ValueError, match=r"contexts: expected finite values, got nan for demo 1 \(entry 1\)"):
        Demonstrations([np.zeros((10, 3)), np.zeros((11, 3))], contexts=ctx)


def test_names_and_metadata_validation():
    t = [np.zeros((5, 2)), np.ones((5, 2))]
    with pytest.raises(ValueError, match="expected 2 names"):
        Demonstrations(t, names=["a"])
    with pytest.raises(ValueError, match="metadata"):
        Demonstrations(t, metadata={"x": object()})
    with pytest.raises(ValueError, match="finite"):
        Demonstrations(t, metadata={"x": [1.0, float("nan")]})
    with pytest.raises(ValueError, match="str keys"):
        Demonstrations(t, metadata={1: 2.0})


def test_check_dof():
    d = Demonstrations([np.zeros((5, 6)), np.ones((5, 6))])
    d.check_dof(6)
    with pytest.raises(ValueError, match=r"demonstrations: expected D=7 joints for robot 'panda', got 6"):
        d.check_dof(7, robot="panda")
    with pytest.raises(ValueError, match=r"expected D=3 joints, got 6"):
        d.check_dof(3)


# ---------------------------------------------------------------------- DTW alignment
@pytest.mark.parametrize(
    "phi",
    [
        lambda u: u + 0.3 * np.sin(np.pi * u) / np.pi,  # speed 0.7 .. 1.3
        lambda u: u**1.3,  # slow start, fast end
        lambda u: u - 0.2 * np.sin(2 * np.pi * u) / (2 * np.pi),  # speed 0.8 .. 1.2
    ],
)
def test_dtw_recovers_known_warp(phi):
    t = np.linspace(0.0, 1.0, 100)
    original = smooth_q(t)  # (100, 3)
    u = np.linspace(0.0, 1.0, 150)
    assert np.all(np.diff(phi(u)) > 0) and phi(0.0) == 0.0 and abs(phi(1.0) - 1.0) < 1e-15
    warped = smooth_q(phi(u))  # (150, 3): the same motion at a different, varying speed
    d = Demonstrations([original, warped])
    a = d.align(reference=0)
    assert a.lengths == (100, 100)
    np.testing.assert_array_equal(a.trajectories[0], original)
    err = rel_err(a.trajectories[1], original)
    assert err < 0.01, err
    # without alignment a plain resample of the warped demo is much worse
    assert rel_err(Demonstrations([warped, warped]).resample(100).trajectories[0], original) > 2 * err


def test_dtw_identity_warp_is_exact(rng):
    ref = smooth_q(np.linspace(0, 1, 80)) + 0.01 * rng.normal(size=(80, 3))
    d = Demonstrations([ref, ref.copy(), smooth_q(np.linspace(0, 1, 60))])
    a = d.align(reference=0)
    np.testing.assert_array_equal(a.trajectories[0], ref)
    np.testing.assert_array_equal(a.trajectories[1], ref)
    assert a.lengths == (80, 80, 80)


def test_dtw_averages_samples_mapped_to_one_reference_index():
    # reference 0, 1, 2 ; demo 0, 0.9, 1.1, 2: samples 1 and 2 both match reference sample 1
    ref = np.array([[0.0], [1.0], [2.0]])
    demo = np.array([[0.0], [0.9], [1.1], [2.0]])
    a = Demonstrations([ref, demo]).align(reference=0)
    np.testing.assert_allclose(a.trajectories[1], [[0.0], [1.0], [2.0]], rtol=0, atol=1e-15)
    # a shorter demo is stretched (samples repeated), never truncated
    short = np.array([[0.0], [2.0]])
    b = Demonstrations([np.linspace(0, 2, 5)[:, None], short]).align(reference=0)
    np.testing.assert_array_equal(b.trajectories[1][[0, -1]], [[0.0], [2.0]])
    assert b.lengths == (5, 5)


def test_align_median_reference_keeps_contexts_and_metadata(rng):
    lengths = [50, 80, 60, 70, 90]
    trajs = [smooth_q(np.linspace(0, 1, T)) + 0.001 * rng.normal(size=(T, 3)) for T in lengths]
    ctx = rng.normal(size=(5, 2))
    d = Demonstrations(trajs, contexts=ctx, names=list("abcde"), metadata={"k": 1})
    a = d.align()  # median length 70 -> demo 3
    assert a.lengths == (70,) * 5
    np.testing.assert_array_equal(a.trajectories[3], trajs[3])
    np.testing.assert_array_equal(a.contexts, ctx)
    assert a.names == tuple("abcde") and a.metadata == {"k": 1}
    # even M: lower median; ties: first demo with that length
    assert Demonstrations(trajs[:4]).align().lengths == (60,) * 4
    e = Demonstrations([trajs[0], trajs[2], trajs[2] + 1.0]).align()
    np.testing.assert_array_equal(e.trajectories[1], trajs[2])
    # negative index
    assert d.align(reference=-1).lengths == (90,) * 5


@pytest.mark.parametrize("ref", [5, -6, "mean", 1.0, True])
def test_align_bad_reference(ref):
    d = Demonstrations([np.zeros((5, 2)) for _ in range(5)])
    with pytest.raises(ValueError, match="reference"):
        d.align(reference=ref)


# ---------------------------------------------------------------------- resample / tensors
def test_resample_endpoints_and_linearity(rng):
    a0, a1 = rng.normal(size=3), rng.normal(size=3)
    lin = a0 + np.linspace(0, 1, 37)[:, None] * (a1 - a0)  # (37, 3), linear in time
    other = rng.normal(size=(23, 3))
    r = Demonstrations([lin, other]).resample(64)
    assert r.lengths == (64, 64)
    expected = a0 + np.linspace(0, 1, 64)[:, None] * (a1 - a0)
    np.testing.assert_allclose(r.trajectories[0], expected, rtol=0, atol=1e-14)
    for new, old in zip(r.trajectories, (lin, other)):
        np.testing.assert_array_equal(new[0], old[0])
        np.testing.assert_array_equal(new[-1], old[-1])
    # downsampling an upsampled trajectory onto the original grid is exact at the shared nodes
    grid = Demonstrations([other, other]).resample(2 * 23 - 1)
    np.testing.assert_allclose(grid.trajectories[0][::2], other, rtol=0, atol=1e-14)


def test_resample_numpy_golden(rng):
    x = rng.normal(size=(11, 2))
    r = Demonstrations([x, x]).resample(7).trajectories[0]
    tq, to = np.linspace(0, 1, 7), np.linspace(0, 1, 11)
    # independent linear interpolation
    idx = np.clip(np.searchsorted(to, tq, side="right") - 1, 0, 9)
    frac = (tq - to[idx]) / (to[idx + 1] - to[idx])
    np.testing.assert_allclose(r, x[idx] * (1 - frac)[:, None] + x[idx + 1] * frac[:, None], atol=1e-14)


@pytest.mark.parametrize("N", [1, 0, -3, 2.5, True])
def test_resample_bad_N(N):
    with pytest.raises(ValueError, match="N >= 2"):
        Demonstrations([np.zeros((5, 2)), np.zeros((5, 2))]).resample(N)


def test_as_tensor(rng):
    d = Demonstrations([rng.normal(size=(10, 2)), rng.normal(size=(12, 2))], contexts=rng.normal(size=(2, 3)))
    with pytest.raises(ValueError, match=r"align\(\).*resample"):
        d.as_tensor()
    r = d.resample(16)
    x = r.as_tensor()
    assert x.shape == (2, 16, 2) and x.dtype == torch.float64
    np.testing.assert_array_equal(x[1].numpy(), r.trajectories[1])
    assert r.as_tensor(dtype=torch.float32).dtype == torch.float32
    c = r.contexts_as_tensor()
    assert c.shape == (2, 3)
    np.testing.assert_array_equal(c.numpy(), d.contexts)
    assert Demonstrations([np.zeros((3, 1)), np.zeros((3, 1))]).contexts_as_tensor() is None


# ---------------------------------------------------------------------- npz I/O
def test_npz_roundtrip_exact(tmp_path, rng):
    trajs = [rng.normal(size=(T, 3)) for T in (20, 25, 30)]
    ctx = rng.normal(size=(3, 2))
    meta = {"robot": "planar3", "dt": 0.01, "n": 3, "target": [0.1, 0.2], "nested": [[1, 2], ["a"]]}
    d = Demonstrations(trajs, contexts=ctx, names=["x", "y", "z"], metadata=meta)
    path = d.save(tmp_path / "demos")
    assert path.name == "demos.npz" and path.is_file()
    with np.load(path, allow_pickle=False) as f:  # readable without pickle
        keys = set(f.files)
        assert {"traj_000", "traj_001", "traj_002", "contexts", "meta", "names", "metadata_json"} <= keys
        np.testing.assert_array_equal(f["traj_001"], trajs[1])
        assert json.loads(str(f["metadata_json"])) == meta
        assert f["meta"].dtype == np.int64
    e = Demonstrations.load(path)
    assert e.lengths == d.lengths and e.dof == 3 and e.names == ("x", "y", "z")
    for a, b in zip(e.trajectories, trajs):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(e.contexts, ctx)
    assert e.metadata == meta


def test_npz_roundtrip_without_contexts(tmp_path):
    d = Demonstrations([np.arange(6.0).reshape(3, 2), np.ones((4, 2))])
    e = Demonstrations.load(d.save(tmp_path / "d.npz"))
    assert e.contexts is None and e.metadata == {}
    np.testing.assert_array_equal(e.trajectories[0], np.arange(6.0).reshape(3, 2))


def test_npz_malformed(tmp_path, rng):
    d = Demonstrations([rng.normal(size=(5, 2)) for _ in range(3)], contexts=rng.normal(size=(3, 1)))
    path = d.save(tmp_path / "ok.npz")
    with np.load(path) as f:
        data = {k: f[k] for k in f.files}

    def write(name, **arrays):
        p = tmp_path / name
        np.savez(p, **arrays)
        return p

    missing_traj = {k: v for k, v in data.items() if k != "traj_001"}
    with pytest.raises(ValueError, match="expected key 'traj_001'"):
        Demonstrations.load(write("a.npz", **missing_traj))
    with pytest.raises(ValueError, match="expected key 'contexts'"):
        Demonstrations.load(write("b.npz", **{k: v for k, v in data.items() if k != "contexts"}))
    with pytest.raises(ValueError, match="expected key 'meta'"):
        Demonstrations.load(write("c.npz", traj_000=np.zeros((3, 2))))
    with pytest.raises(ValueError, match="extra"):
        Demonstrations.load(write("d.npz", **data, traj_003=np.zeros((5, 2))))
    with pytest.raises(ValueError, match="pickle-free"):
        Demonstrations.load(write("e.npz", **{**data, "names": np.array([{"a": 1}], dtype=object)}))
    bad = tmp_path / "f.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="could not read"):
        Demonstrations.load(bad)
    with pytest.raises(ValueError, match="not found"):
        Demonstrations.load(tmp_path / "missing.npz")
    nan_data = dict(data, traj_002=np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="finite"):
        Demonstrations.load(write("g.npz", **nan_data))


def test_dtw_c_path_equals_the_python_path():
    """align() uses dtaidistance's C library when the wheel has it; the path must be the
    pure-Python reference path, including on read-only inputs."""
    pytest.importorskip("dtaidistance.dtw_cc")
    from dtaidistance import dtw_ndim

    from tgo.demos.time_alignment import warping_path

    rng = np.random.default_rng(3)
    for D in (1, 2, 7):
        a, b = rng.random((40, D)), rng.random((55, D))
        a.setflags(write=False)
        assert warping_path(dtw_ndim, a, b) == dtw_ndim.warping_path(a, b)
