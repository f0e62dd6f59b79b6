"""Fitted body spheres kept on disk: read back instead of refitted, a new entry when the URDF, a
mesh or the settings change, a corrupted entry refitted (with a warning) and never used, and the
``tgo cache`` command that lists and clears them."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import trimesh

from tgo import cli
from tgo.robot.spheres import fit_cache
from tgo.robot.spheres.fit import SphereFitConfig, fit_urdf, forget_fits

URDF = """<robot name="boxes">
  <link name="base"/>
  <link name="l1"><collision><geometry><mesh filename="meshes/l1.stl"/></geometry></collision></link>
  <link name="l2"><collision><origin xyz="0 0 0.1"/><geometry><box size="0.05 0.05 0.2"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>"""

FAST = SphereFitConfig(budget=4, surface_samples=300, interior_samples=100, volume_samples=2000, iterations=5)


@pytest.fixture
def robot_dir(tmp_path):
    (tmp_path / "meshes").mkdir()
    box = trimesh.creation.box((0.06, 0.06, 0.3))
    box.apply_translation((0, 0, 0.15))
    box.export(tmp_path / "meshes" / "l1.stl")
    (tmp_path / "arm.urdf").write_text(URDF)
    return tmp_path


def fit(folder, cache, urdf=URDF, config=FAST):
    forget_fits()  # what a new process sees: only the disk
    return fit_urdf(urdf, base_dir=folder, config=config, cache=cache)


def test_a_fit_is_read_back_from_disk(robot_dir, tmp_path):
    cache = tmp_path / "cache"
    first = fit(robot_dir, cache)
    (entry, _), = fit_cache.entries(cache)
    again = fit(robot_dir, cache)
    assert again.body.links == first.body.links and again.summary() == first.summary()
    np.testing.assert_array_equal(again.body.offsets, first.body.offsets)
    np.testing.assert_array_equal(again.body.radii, first.body.radii)
    # it is the file that is read: an edited (still valid) radius comes back
    data = json.loads(entry.read_text())
    data["links"][0]["radii"][0] = 0.123
    entry.write_text(json.dumps(data))
    assert fit(robot_dir, cache).links[0].radii[0] == 0.123


def test_a_changed_urdf_mesh_or_budget_is_a_new_entry(robot_dir, tmp_path):
    cache = tmp_path / "cache"
    base = fit(robot_dir, cache)
    fit(robot_dir, cache, config=SphereFitConfig(**{**FAST.__dict__, "budget": 6}))
    assert len(fit_cache.entries(cache)) == 2
    fit(robot_dir, cache, urdf=URDF.replace('size="0.05 0.05 0.2"', 'size="0.05 0.05 0.25"'))
    assert len(fit_cache.entries(cache)) == 3
    bigger = trimesh.creation.box((0.12, 0.12, 0.3))
    bigger.apply_translation((0, 0, 0.15))
    bigger.export(robot_dir / "meshes" / "l1.stl")
    refit = fit(robot_dir, cache)
    assert len(fit_cache.entries(cache)) == 4
    assert refit.links[0].radii.max() > base.links[0].radii.max()  # fitted to the new mesh, not read back


@pytest.mark.parametrize("damage", ["truncate", "garbage", "other_key"])
def test_a_corrupted_entry_is_refitted_with_a_warning_never_used(robot_dir, tmp_path, damage):
    cache = tmp_path / "cache"
    fresh = fit(robot_dir, cache)
    (entry, _), = fit_cache.entries(cache)
    text = entry.read_text()
    entry.write_text({"truncate": text[: len(text) // 2], "garbage": "\x00not json",
                      "other_key": text.replace(entry.stem, "0" * 64)}[damage])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = fit(robot_dir, cache)
    assert any("cannot be read" in str(w.message) and "fitting again" in str(w.message) for w in caught)
    np.testing.assert_array_equal(again.body.radii, fresh.body.radii)
    assert json.loads(entry.read_text())["key"] == entry.stem  # rewritten whole


def test_tgo_cache_lists_and_clears_and_no_sphere_cache_writes_none(robot_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TGO_CACHE_DIR", str(tmp_path / "home"))
    spheres = ["spheres", str(robot_dir / "arm.urdf"), "--sphere-budget", "4"]
    assert cli.main([*spheres, "--no-sphere-cache", "--out", str(tmp_path / "a.yaml")]) == cli.EXIT_OK
    assert fit_cache.entries() == []
    forget_fits()
    assert cli.main([*spheres, "--out", str(tmp_path / "b.yaml")]) == cli.EXIT_OK
    assert len(fit_cache.entries()) == 1 and fit_cache.cache_folder() == tmp_path / "home" / "spheres"
    capsys.readouterr()
    assert cli.main(["cache", "--json"]) == cli.EXIT_OK
    listed = json.loads(capsys.readouterr().out)
    assert listed["fits"] == 1 and listed["folder"] == str(tmp_path / "home" / "spheres") and listed["bytes"] > 0
    assert cli.main(["cache", "--clear"]) == cli.EXIT_OK
    assert "removed 1 fitted sphere set" in capsys.readouterr().out and fit_cache.entries() == []
