"""Body spheres fitted to collision geometry (tgo.robot.spheres.fit): coverage of fresh surface samples by
exact point-to-sphere distances, volumes against closed forms and independent Monte Carlo,
budgets, determinism, the YAML/.rrd outputs and the `tgo spheres` / `tgo info` commands."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

import tgo
from tgo import cli
from tgo.viz.recording import read_recording
from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.robot.spheres.link_geometry import distance_to_union, union_volume, winding_number
from tgo.robot.packages import find_example_robot_data
from tgo.robot.spheres.fit import SphereFitConfig, fit_links, fit_request, fit_urdf
from tgo.robot.urdf import collision_shapes, fix_joints, static_links

FAST = dict(surface_samples=1500, interior_samples=600, volume_samples=20000, max_per_link=6)
FINGER = "package://example-robot-data/robots/panda_description/meshes/collision/finger.stl"
MESH_URDF = f"""<robot name="m">
  <link name="base"><collision><geometry><box size="0.3 0.3 0.02"/></geometry></collision></link>
  <link name="arm">
    <collision><origin xyz="0 0 0.2"/><geometry><box size="0.06 0.04 0.4"/></geometry></collision>
    <collision><origin xyz="0 0 0.42"/><geometry><sphere radius="0.04"/></geometry></collision>
  </link>
  <link name="finger"><collision><origin xyz="0.01 0 0" rpy="0 0.5 0"/>
    <geometry><mesh filename="{FINGER}" scale="1.5 1.5 1.5"/></geometry></collision></link>
  <link name="rod"><collision><geometry><cylinder radius="0.02" length="0.2"/></geometry></collision></link>
  <link name="ee"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="arm"/><child link="finger"/><origin xyz="0 0 0.45"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="1" velocity="1"/></joint>
  <joint name="j3" type="fixed"><parent link="arm"/><child link="rod"/><origin xyz="0.1 0 0.1"/></joint>
  <joint name="j4" type="fixed"><parent link="finger"/><child link="ee"/><origin xyz="0 0 0.05"/></joint>
</robot>"""


def _link_surface(urdf: str, link: str, n: int, seed: int, base_dir=None) -> np.ndarray:
    """Fresh surface samples of a link's collision shapes in the link frame, built here from
    trimesh primitives / files (not through tgo.robot.spheres.fit)."""
    pts = []
    for sh in collision_shapes(urdf):
        if sh.link != link:
            continue
        if sh.kind == "box":
            m = trimesh.creation.box(extents=sh.params["size"])
        elif sh.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=4, radius=sh.params["radius"])
        elif sh.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=sh.params["radius"], height=sh.params["length"], sections=64)
        else:
            name = sh.params["filename"].replace("package://example-robot-data/", "")
            m = trimesh.load(str(find_example_robot_data() / name), force="mesh")
            m.apply_scale(sh.params["scale"])
        m.apply_transform(sh.transform)
        pts.append(trimesh.sample.sample_surface(m, n, seed=seed)[0])
    return np.concatenate(pts)


def _brute_distance(points, centres, radii):
    return np.array([max(0.0, min(np.linalg.norm(p - c) - r for c, r in zip(centres, radii))) for p in points])


def test_distance_to_union_matches_a_per_point_loop():
    rng = np.random.default_rng(0)
    c, r, p = rng.normal(size=(5, 3)), rng.uniform(0.1, 0.5, 5), rng.normal(size=(50, 3)) * 2
    np.testing.assert_allclose(distance_to_union(p, c, r), _brute_distance(p, c, r), atol=1e-12)


def test_winding_number_is_one_inside_and_zero_outside_a_sphere():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    rng = np.random.default_rng(1)
    v = rng.normal(size=(400, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    inner, outer = v * rng.uniform(0, 0.95, (400, 1)), v * rng.uniform(1.05, 3.0, (400, 1))
    np.testing.assert_allclose(winding_number(mesh, inner), 1.0, atol=1e-4)
    np.testing.assert_allclose(winding_number(mesh, outer), 0.0, atol=1e-4)


def test_one_sphere_on_a_cube_is_its_circumscribed_sphere():
    """Closed forms: the smallest ball around a cube of side a has radius a√3/2; it sticks out
    by a√3/2 - a/2 beyond the faces and has (4/3)π(a√3/2)³ volume."""
    a = 0.1
    cfg = SphereFitConfig(per_link=1, slack=0.0, tolerance=0.005, **FAST)
    fit = fit_links({"cube": [(trimesh.creation.box(extents=(a, a, a)), np.eye(4))]}, cfg)
    (f,) = fit.links
    R = a * math.sqrt(3) / 2
    assert f.count == 1 and np.linalg.norm(f.centres[0]) < 2e-3
    assert R - 1e-3 <= f.radii[0] <= R + 2e-3
    assert abs(f.hull_volume - a**3) < 1e-9
    V = 4 / 3 * math.pi * f.radii[0] ** 3
    assert abs(f.union_volume - V) <= 4 * f.union_volume_error + 1e-9
    assert abs(f.overshoot - (f.radii[0] - a / 2)) < 1e-3


def test_union_volume_of_two_overlapping_spheres_matches_the_lens_formula():
    """Two fixed spheres (a per-link fit of 2 on a capsule-like pair) against the closed form
    V = V1 + V2 - lens."""
    c = np.array([[0.0, 0, 0], [0.15, 0, 0]])
    r = np.array([0.1, 0.08])
    d = 0.15
    lens = math.pi * (r[0] + r[1] - d) ** 2 * (d * d + 2 * d * (r[0] + r[1]) - 3 * (r[0] - r[1]) ** 2) / (12 * d)
    V = 4 / 3 * math.pi * (r**3).sum() - lens
    est, err = union_volume(c, r, 200000, np.random.default_rng(5))
    assert abs(est - V) <= 4 * err and err < 0.01 * V


def test_fit_covers_fresh_surface_samples_within_the_tolerance_and_keeps_the_budget():
    cfg = SphereFitConfig(budget=9, fit="all", **FAST)
    fit = fit_urdf(MESH_URDF, config=cfg)
    body = fit.body
    assert set(body.links) == {"arm", "finger", "rod"}  # the base is static: no spheres
    assert sum(f.count for f in fit.links) <= 9
    for link in ("arm", "finger", "rod"):
        pts = _link_surface(MESH_URDF, link, 2000, seed=77)
        m = np.asarray(body.links) == link
        gap = _brute_distance(pts[::10], body.offsets[m], body.radii[m])
        assert gap.max() <= cfg.tolerance, (link, gap.max())
        assert fit.summary()["per_link"][link]["coverage_m"] <= cfg.tolerance
    again = fit_urdf(MESH_URDF, config=cfg)  # seeded: the same spheres
    np.testing.assert_array_equal(again.body.offsets, body.offsets)
    np.testing.assert_array_equal(again.body.radii, body.radii)


def test_auto_fits_meshes_and_boxes_and_keeps_exact_primitive_covers():
    fit = fit_urdf(MESH_URDF, config=SphereFitConfig(**FAST))
    assert [f.link for f in fit.links] == ["arm", "finger"]
    assert set(fit.others.links) == {"rod"}
    want = BodySpheres.from_urdf(MESH_URDF, links=["rod"])
    np.testing.assert_array_equal(fit.others.radii, want.radii)
    per = fit_urdf(MESH_URDF, config=SphereFitConfig(per_link=3, **FAST))
    assert [f.link for f in per.links] == ["arm", "finger"] and all(1 <= f.count <= 3 for f in per.links)


def test_static_links_are_the_root_and_what_is_fixed_to_it():
    assert static_links(MESH_URDF) == ["base"]
    fixed = MESH_URDF.replace('name="j1" type="revolute"', 'name="j1" type="fixed"')
    assert static_links(fixed) == ["base", "arm", "rod"]


def test_config_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="unknown fit option"):
        SphereFitConfig.from_mapping({"budgt": 3})
    with pytest.raises(ValueError, match="budget to be an integer >= 1"):
        SphereFitConfig(budget=0)
    with pytest.raises(ValueError, match="unknown fit mode 'some'"):
        SphereFitConfig(fit="some")
    with pytest.raises(ValueError, match="less than one per fitted link"):
        fit_urdf(MESH_URDF, config=SphereFitConfig(budget=1, fit="all", **FAST))


def test_yaml_round_trip_and_robot_settings(tmp_path):
    fit = fit_urdf(MESH_URDF, config=SphereFitConfig(budget=6, **FAST))
    out = fit.write_yaml(tmp_path / "s.yaml")
    back = BodySpheres.load(out)
    assert back.links == fit.body.links
    np.testing.assert_allclose(back.offsets, fit.body.offsets)
    np.testing.assert_allclose(back.radii, fit.body.radii)
    urdf = tmp_path / "m.urdf"
    urdf.write_text(MESH_URDF)
    settings = tmp_path / "budget.yaml"
    settings.write_text("body_spheres: {budget: 6, surface_samples: 1500, interior_samples: 600, volume_samples: 20000, max_per_link: 6}\n")
    assert fit_request(settings)["budget"] == 6 and fit_request(out) is None
    for body_spheres in (settings, {"budget": 6, **FAST}):
        robot = tgo.Robot.from_urdf(urdf, "ee", body_spheres=body_spheres)
        assert robot.sphere_fit is not None and robot.num_body_spheres == len(fit.body.links)
        np.testing.assert_allclose(robot.body.radii, fit.body.radii)
    robot = tgo.Robot.from_urdf(urdf, "ee", body_spheres=out)  # the edited YAML is read as spheres
    assert robot.sphere_fit is None and robot.num_body_spheres == len(fit.body.links)


def test_cli_spheres_writes_yaml_and_rrd_and_info_prints_the_figures(tmp_path, capsys):
    urdf = tmp_path / "m.urdf"
    urdf.write_text(MESH_URDF)
    out = tmp_path / "out" / "spheres.yaml"
    code = cli.main(["spheres", str(urdf), "--out", str(out), "--sphere-budget", "5", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["fitted_spheres"] <= 5
    assert BodySpheres.load(out).links.count("arm") == summary["per_link"]["arm"]["spheres"]
    entities = read_recording(out.with_suffix(".rrd"))["entities"]
    assert {"world/links/arm/spheres", "world/links/arm/collision/0", "world/links/finger/collision/0"} <= set(entities)
    code = cli.main(["info", str(urdf), "--json"])
    info = json.loads(capsys.readouterr().out)
    assert code == 0 and info["sphere_fit"]["per_link"]["finger"]["coverage_m"] <= 0.005
    code = cli.main(["spheres", str(urdf), "--out", str(out), "--sphere-budget", "0"])
    assert code == 2 and "expected an integer >= 1" in capsys.readouterr().err


# ---------------------------------------------------------------------- real robots
def _robot_copy(tmp_path: Path, rel: str) -> Path:
    """A copy of an example-robot-data URDF with the XML declaration removed and the Panda's
    finger joints fixed (mimic), next to nothing: meshes resolve through package://."""
    src = find_example_robot_data() / "robots" / rel
    text = re.sub(r"<\?xml[^>]*\?>", "", src.read_text())
    if "panda" in rel:
        text = fix_joints(text, {"panda_finger_joint1": 0.01})
    path = tmp_path / Path(rel).name
    path.write_text(text)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("rel, most", [("ur_description/urdf/ur5_robot.urdf", 40), ("ur_description/urdf/ur10_robot.urdf", 60),
                                       ("panda_description/urdf/panda.urdf", 60)])
def test_fitted_spheres_of_real_robots_meet_the_targets(tmp_path, capsys, rel, most):
    """`tgo info` figures, checked independently: fresh surface samples of every collision mesh
    (another seed, trimesh's own sampling) within 5 mm of the spheres by exact distances, and
    the union's volume (Monte Carlo here) at most twice the convex hulls'."""
    path = _robot_copy(tmp_path, rel)
    assert cli.main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    fit = info["sphere_fit"]
    assert fit["fitted_spheres"] <= most and fit["coverage_m"] <= 0.005 and fit["volume_ratio"] <= 2.0
    robot = tgo.Robot.from_urdf(path, info["default_end_effector"], body_spheres="auto")
    body, urdf = robot.body, path.read_text()
    assert robot.num_body_spheres == fit["fitted_spheres"] + sum(fit.get("primitive_spheres", {}).values())
    rng = np.random.default_rng(2024)
    hull_total = union_total = 0.0
    for link in fit["per_link"]:
        m = np.asarray(body.links) == link
        c, r = body.offsets[m], body.radii[m]
        pts = _link_surface(urdf, link, 4000, seed=99)
        assert distance_to_union(pts, c, r).max() <= 0.005, link
        hull = trimesh.convex.convex_hull(pts)
        lo, hi = (c - r[:, None]).min(0), (c + r[:, None]).max(0)
        box = rng.uniform(lo, hi, (60000, 3))
        union_total += np.prod(hi - lo) * float((distance_to_union(box, c, r) == 0).mean())
        hull_total += hull.volume
    assert union_total <= 2.0 * hull_total
    assert abs(union_total / hull_total - fit["volume_ratio"]) < 0.1
    if "ur5" in rel:  # the shoulder's spheres reach at most a few mm below the mounting plane z = 0
        frames = robot.link_frames(robot.lower.new_zeros(robot.dof))
        m = np.asarray(body.links) == "shoulder_link"
        T = frames["shoulder_link"].numpy()
        lowest = float((body.offsets[m] @ T[:3, :3].T + T[:3, 3] - body.radii[m][:, None])[:, 2].min())
        assert lowest > -0.01
