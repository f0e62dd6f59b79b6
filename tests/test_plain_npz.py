"""Demonstrations kept as plain arrays in an ``.npz`` (:func:`tgo.inputs.plain_npz_demonstrations`):
one (M, N, D) array, or one (T_i, D) array per demonstration, with optional (M, S) contexts."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tgo
from tgo import cli, inputs

ROBOT = tgo.Robot.builtin("planar3")


def native():
    return tgo.Demonstrations.load(tgo.data_path("planar_demos.npz"))


def test_one_array_with_contexts_loads_as_the_same_demonstrations(tmp_path):
    d = native().resample(50)
    q = np.stack(d.trajectories)  # (M, 50, 3)
    ctx = np.arange(2 * len(d), dtype=float).reshape(-1, 2)
    np.savez(tmp_path / "demos.npz", demos=q, contexts=ctx)
    got = inputs.load_demonstrations([tmp_path / "demos.npz"], ROBOT)
    assert got.num_demos == len(d) and got.context_dim == 2
    for a, b in zip(got.trajectories, d.trajectories):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got.contexts, ctx)
    assert got.metadata["read_as"].endswith(f"read 'demos' {q.shape} as {len(d)} demonstrations, "
                                            f"'contexts' {ctx.shape} as their contexts")


def test_one_array_per_demonstration_in_the_files_order(tmp_path):
    d = native()
    np.savez(tmp_path / "ragged.npz", *d.trajectories)  # arr_0, arr_1, ... of different lengths
    got = inputs.load_demonstrations([tmp_path / "ragged.npz"], ROBOT)
    assert got.lengths == d.lengths and got.names[:2] == ("arr_0", "arr_1")
    for a, b in zip(got.trajectories, d.trajectories):
        np.testing.assert_array_equal(a, b)


def test_plan_and_info_say_what_was_read_as_what(tmp_path, capsys):
    q = np.stack(native().resample(40).trajectories)
    path = tmp_path / "both.npz"
    np.savez(path, first=q, second=q[:3] + 0.01)
    out = tmp_path / "run"
    code = cli.main(["plan", "--robot", "planar3", "--iterations", "5", "--demos", f"{path}:first", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == cli.EXIT_OK, err
    assert f"read 'first' {q.shape} as {len(q)} demonstrations" in err
    assert json.loads((out / "metrics.json").read_text())["demonstrations"]["count"] == len(q)
    assert cli.main(["info", f"{path}:second", "--json"]) == cli.EXIT_OK
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "demonstrations (plain arrays)" and info["count"] == 3 and info["dof"] == 3
    assert cli.main(["info", str(path)]) == cli.EXIT_INPUT
    assert f"name the demonstration array as {path}:ARRAY" in capsys.readouterr().err


def test_checks_of_the_native_format_apply(tmp_path):
    q = np.stack(native().resample(30).trajectories)
    cases = {
        "nan": (dict(demos=np.where(np.arange(q.size).reshape(q.shape) == 3 * 30 * 3 + 5 * 3 + 2, np.nan, q)),
                r"demonstration 'demos\[3\]': expected finite values, got nan at sample 5 \(joint 'joint3'\)"),
        "rank": (dict(demos=q[0, :, 0]), r"array 'demos' has shape \(30,\): expected one \(M, N, D\) array"),
        "dof": (dict(demos=q[..., :2]), r"expected 3 joints for robot 'planar3', 'demos\[0\]' has 2"),
        "one": (dict(demos=q[:1]), "expected at least 2 demonstrations, got 1"),
        "two_2d_one_3d": (dict(a=q, b=q[0]), "ambiguous"),
        "text": (dict(demos=np.array(["a", "b"])), r"array 'demos' holds <U1, expected numbers"),
        "contexts": (dict(demos=q, contexts=np.ones((2, 2))), r"array 'contexts' float64 \(2, 2\): expected \(M, S\)"),
    }
    for name, (arrays, message) in cases.items():
        np.savez(tmp_path / f"{name}.npz", **arrays)
        with pytest.raises(inputs.InputError, match=message):
            inputs.load_demonstrations([tmp_path / f"{name}.npz"], ROBOT)


def test_a_native_file_missing_its_meta_is_not_read_as_plain_arrays(tmp_path):
    arrays = {k: v for k, v in np.load(tgo.data_path("planar_demos.npz")).items() if k != "meta"}
    np.savez(tmp_path / "broken.npz", **arrays)
    with pytest.raises(inputs.InputError, match="expected key 'meta'"):
        inputs.load_demonstrations([tmp_path / "broken.npz"], ROBOT)


def test_info_lists_other_npz_files_as_arrays(capsys):
    """An .npz of several arrays that are not all (T, D) or (M, N, D) numbers is listed, not checked."""
    assert cli.main(["info", str(tgo.data_path("planar_avoidance.npz"))]) == cli.EXIT_OK
    assert "kind: npz arrays" in capsys.readouterr().out
