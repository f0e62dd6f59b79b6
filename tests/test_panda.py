"""The Franka Panda builtin: forward kinematics against pytorch-kinematics on the same URDF, body
spheres derived from URDF collision shapes (spheres, cylinders, boxes, meshes) that cover them,
static links left out, YAML overrides, and joint fixing."""

from __future__ import annotations


import numpy as np
import pytest
import torch
import trimesh

import pytorch_kinematics as pk
import tgo
from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.core.rotations import rpy_matrix
from tgo.robot.urdf import collision_shapes, fix_joints
from tgo.robot.packages import find_example_robot_data
from tgo.robot.builtin import panda_urdf_path

ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


@pytest.fixture(scope="module")
def panda():
    return tgo.Robot.builtin("panda")


def random_q(robot, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, robot.dof, generator=g, dtype=torch.float64)
    return robot.lower + u * (robot.upper - robot.lower)


def test_builtin_panda_description(panda):
    assert panda.dof == 7 and panda.task_dim == 3
    assert panda.joint_names == ARM_JOINTS  # the finger joints are fixed, not DOF
    assert panda.end_effector_link == "panda_hand_tcp"
    assert panda.static_links == ("panda_link0",)
    assert "panda_link0" not in panda.body.links  # the base cannot move: no obstacle cost
    assert {"panda_link1", "panda_hand", "panda_leftfinger", "panda_rightfinger"} <= set(panda.body.links)
    assert 40 <= panda.num_body_spheres <= 120
    assert tgo.Robot.builtin("planar3").dof == 3  # the planar builtin is unchanged


def test_fk_matches_pytorch_kinematics_on_the_original_urdf(panda):
    """tgo's 7-DOF model (fingers fixed at 1 cm) against pytorch-kinematics on the unmodified
    panda_collision.urdf with both finger joints at 1 cm: every link frame, the TCP and every
    body sphere centre."""
    chain = pk.build_chain_from_urdf(panda_urdf_path().read_text()).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    assert names[:7] == ARM_JOINTS and set(names[7:]) == {"panda_finger_joint1", "panda_finger_joint2"}
    q = random_q(panda, 16)
    q_full = torch.cat([q, torch.full((16, 2), 0.01, dtype=torch.float64)], 1)
    ref = chain.forward_kinematics(q_full)
    ours = panda.link_frames(q)
    for link in panda.link_names:
        assert torch.allclose(ours[link], ref[link].get_matrix(), atol=1e-6), link
    x, _ = panda.end_effector(q)
    assert torch.allclose(x, ref["panda_hand_tcp"].get_matrix()[:, :3, 3], atol=1e-6)
    xb, _ = panda.sphere_centers(q)
    for u, (link, off) in enumerate(zip(panda.body.links, panda.body.offsets)):
        T = ref[link].get_matrix()
        expected = (T[:, :3, :3] @ torch.as_tensor(off)[:, None]).squeeze(-1) + T[:, :3, 3]
        assert torch.allclose(xb[:, u], expected, atol=1e-6)


def test_jacobian_matches_pytorch_kinematics(panda):
    serial = pk.build_serial_chain_from_urdf(panda.urdf, "panda_hand_tcp").to(dtype=torch.float64)
    q = random_q(panda, 8, seed=1)
    _, J = panda.end_effector(q)
    assert (J - serial.jacobian(q)[:, :3]).abs().max() <= 1e-6


def _sample_shape(sh, n, rng):
    """Points on the surface and in the volume of a sphere, cylinder or box, in the link frame."""
    if sh.kind == "sphere":
        v = rng.normal(size=(n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        rad = sh.params["radius"] * np.concatenate([np.ones(n // 2), rng.random(n - n // 2) ** (1 / 3)])
        p = v * rad[:, None]
    elif sh.kind == "cylinder":
        r, L = sh.params["radius"], sh.params["length"]
        th, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-L / 2, L / 2, n)
        rr = r * np.sqrt(rng.random(n))
        rr[: n // 3] = r  # mantle
        z[n // 3 : n // 2] = np.where(rng.random(n // 2 - n // 3) < 0.5, -L / 2, L / 2)  # caps
        p = np.stack([rr * np.cos(th), rr * np.sin(th), z], 1)
    elif sh.kind == "box":
        size = np.asarray(sh.params["size"])
        p = (rng.random((n, 3)) - 0.5) * size
        k = rng.integers(0, 3, n // 2)
        p[np.arange(n // 2), k] = np.sign(p[np.arange(n // 2), k]) * size[k] / 2  # faces
    else:
        raise AssertionError(sh.kind)
    return p @ sh.transform[:3, :3].T + sh.transform[:3, 3]


def _uncovered(points, spheres: BodySpheres, link) -> float:
    m = np.asarray(spheres.links) == link
    d = np.linalg.norm(points[:, None] - spheres.offsets[m][None], axis=-1) - spheres.radii[m][None]
    return float(d.min(1).max())


def test_auto_spheres_cover_every_collision_primitive(panda):
    urdf = fix_joints(panda_urdf_path().read_text(), {"panda_finger_joint1": 0.01, "panda_finger_joint2": 0.01})
    spheres = BodySpheres.from_urdf(urdf)
    shapes = collision_shapes(urdf)
    assert {sh.kind for sh in shapes} == {"sphere", "cylinder"}
    rng = np.random.default_rng(0)
    for sh in shapes:
        pts = _sample_shape(sh, 3000, rng)
        assert _uncovered(pts, spheres, sh.link) <= 1e-9, (sh.link, sh.kind, sh.params)
        if sh.link != "panda_link0":  # the robot keeps every sphere of a moving link
            assert _uncovered(pts, panda.body, sh.link) <= 1e-9


BOX_URDF = """<robot name="b">
  <link name="base"/>
  <link name="arm">
    <collision><origin xyz="0.1 0.0 0.2" rpy="0.3 -0.2 0.9"/><geometry><box size="0.3 0.05 0.12"/></geometry></collision>
    <collision><origin xyz="0 0.1 0" rpy="1.2 0 0"/><geometry><cylinder radius="0.02" length="0.4"/></geometry></collision>
    <collision><origin xyz="0 0 0.5"/><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="ee"/>
  <joint name="f" type="fixed"><parent link="arm"/><child link="ee"/><origin xyz="0 0 0.6"/></joint>
</robot>"""


def test_boxes_cylinders_and_spheres_of_any_urdf_are_covered(tmp_path):
    spheres = BodySpheres.from_urdf(BOX_URDF)
    rng = np.random.default_rng(1)
    for sh in collision_shapes(BOX_URDF):
        assert _uncovered(_sample_shape(sh, 4000, rng), spheres, sh.link) <= 1e-9, sh.kind
    path = tmp_path / "b.urdf"
    path.write_text(BOX_URDF)
    robot = tgo.Robot.from_urdf(path, "ee", body_spheres="auto")  # the box's link gets fitted spheres
    fitted = robot.sphere_fit.body
    assert robot.num_body_spheres == len(fitted.links) < len(spheres.links) and set(robot.body.links) == {"arm"}


def test_mesh_collision_shapes_are_covered_through_trimesh():
    """The Panda's own collision mesh of a finger, referenced by package:// as in ROS."""
    root = find_example_robot_data()
    urdf = """<robot name="m"><link name="base"/><link name="finger"><collision><origin xyz="0.01 0 0" rpy="0 0.5 0"/>
      <geometry><mesh filename="package://example-robot-data/robots/panda_description/meshes/collision/finger.stl" scale="1.5 1.5 1.5"/></geometry>
      </collision></link><joint name="j" type="prismatic"><parent link="base"/><child link="finger"/><axis xyz="0 1 0"/>
      <limit lower="0" upper="0.04" effort="1" velocity="1"/></joint></robot>"""
    spheres = BodySpheres.from_urdf(urdf, mesh_pitch=0.006)
    mesh = trimesh.load(str(root / "robots/panda_description/meshes/collision/finger.stl"), force="mesh")
    mesh.apply_scale(1.5)
    pts = [trimesh.sample.sample_surface(mesh, 3000, seed=2)[0]]
    if mesh.is_watertight:
        box = np.random.default_rng(3).uniform(mesh.bounds[0], mesh.bounds[1], (4000, 3))
        pts.append(box[mesh.contains(box)])
    pts = np.concatenate(pts)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rpy_matrix((0, 0.5, 0)), (0.01, 0, 0)
    pts = pts @ T[:3, :3].T + T[:3, 3]
    assert _uncovered(pts, spheres, "finger") <= 1e-9


def test_yaml_overrides(tmp_path, panda):
    per_link = tmp_path / "per_link.yaml"
    per_link.write_text("panda_hand:\n  - {offset: [0, 0, 0.03], radius: 0.12}\n")
    r = tgo.Robot.builtin("panda", body_spheres=per_link)
    assert r.body.links.count("panda_hand") == 1 and r.body.radii[r.body.links.index("panda_hand")] == 0.12
    assert r.num_body_spheres == panda.num_body_spheres - panda.body.links.count("panda_hand") + 1
    full = tmp_path / "full.yaml"
    full.write_text("body_spheres:\n  - {link: panda_link0, offset: [0, 0, 0], radius: 0.1}\n"
                    "  - {link: panda_link4, start: [0, 0, -0.1], end: [0, 0, 0.1], count: 3, radius: 0.09}\n")
    r = tgo.Robot.builtin("panda", body_spheres=full)
    assert r.body.links == ("panda_link4",) * 3  # the base sphere is left out: panda_link0 cannot move
    assert BodySpheres.load(per_link).to_spec() == {"panda_hand": [{"offset": [0.0, 0.0, 0.03], "radius": 0.12}]}


def test_fix_joints_folds_the_joint_value_into_the_origin():
    urdf = panda_urdf_path().read_text()
    chain = pk.build_chain_from_urdf(urdf).to(dtype=torch.float64)
    q = random_q(tgo.Robot.builtin("panda"), 1, seed=4)[0]
    values = {"panda_joint7": 0.7, "panda_finger_joint1": 0.03}  # finger 2 mimics finger 1
    fixed = pk.build_chain_from_urdf(fix_joints(urdf, values)).to(dtype=torch.float64)
    assert fixed.get_joint_parameter_names() == ARM_JOINTS[:6]
    full = torch.cat([q[:6], torch.tensor([0.7, 0.03, 0.03], dtype=torch.float64)])
    a, b = chain.forward_kinematics(full[None]), fixed.forward_kinematics(q[None, :6])
    for link in ("panda_hand_tcp", "panda_leftfinger", "panda_rightfinger"):
        assert torch.allclose(a[link].get_matrix(), b[link].get_matrix(), atol=1e-6), link
    with pytest.raises(ValueError, match="unknown joint"):
        fix_joints(urdf, {"nope": 0.0})


def test_missing_example_robot_data_fails_clearly(monkeypatch, tmp_path):
    import importlib.metadata
    import site
    import sysconfig

    import tgo.robot.packages as packages_mod

    def no_dist(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setenv("TGO_EXAMPLE_ROBOT_DATA", str(tmp_path / "nowhere"))
    monkeypatch.setattr(importlib.metadata, "distribution", no_dist)
    monkeypatch.setattr(sysconfig, "get_paths", lambda: {})
    monkeypatch.setattr(site, "getsitepackages", lambda: [])
    monkeypatch.setattr(site, "getusersitepackages", lambda: str(tmp_path))
    monkeypatch.setattr(packages_mod.sys, "path", [str(tmp_path)])
    with pytest.raises(ValueError, match="pip install example-robot-data"):
        tgo.Robot.builtin("panda")
