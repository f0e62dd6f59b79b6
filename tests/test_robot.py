"""Kinematics of tgo.Robot: Jacobians against float64 finite differences, float32 against float64,
vector-Jacobian products against Jᵀg, and against pytorch-kinematics' own Jacobian."""

from pathlib import Path

import numpy as np
import pytest
import torch

import pytorch_kinematics as pk
import tgo
from common import BATCH_SIZES, MIXED_URDF, generator

FD_STEP = 1e-6
PLANAR3_URDF = Path(tgo.__file__).parent / "robots" / "planar3.urdf"


def random_q(robot, shape, gen, dtype=torch.float64):
    lo, hi = robot.lower.clamp(-3, 3), robot.upper.clamp(-3, 3)
    u = torch.rand(*shape, robot.dof, generator=gen, dtype=torch.float64)
    return (lo + u * (hi - lo)).to(dtype)


def fd_jacobian(fn, q):
    cols = []
    for j in range(q.shape[-1]):
        e = torch.zeros_like(q)
        e[..., j] = FD_STEP
        cols.append((fn(q + e) - fn(q - e)) / (2 * FD_STEP))
    return torch.stack(cols, -1)


@pytest.fixture(scope="module")
def robot():
    return tgo.Robot.builtin("planar3")


def test_builtin_planar3_description(robot):
    assert robot.dof == 3 and robot.task_dim == 2
    assert robot.joint_names == ["joint1", "joint2", "joint3"]
    assert robot.num_body_spheres == 28
    assert robot.end_effector_link == "ee_link"
    # the arm is 1.4 m long: fully stretched along x at q = 0
    x, _ = robot.end_effector(torch.zeros(3, dtype=torch.float64))
    assert torch.allclose(x, torch.tensor([1.4, 0.0], dtype=torch.float64), atol=1e-7)


@pytest.mark.parametrize("B", BATCH_SIZES)
def test_jacobians_match_finite_differences(robot, B):
    q = random_q(robot, (B, 5), generator())
    x, J = robot.end_effector(q)
    assert x.shape == (B, 5, 2) and J.shape == (B, 5, 2, 3)
    J_fd = fd_jacobian(lambda v: robot.end_effector(v)[0], q)
    assert (J - J_fd).abs().max() <= 1e-6
    xb, Jb = robot.sphere_centers(q)
    assert xb.shape == (B, 5, 28, 2) and Jb.shape == (B, 5, 28, 2, 3)
    Jb_fd = fd_jacobian(lambda v: robot.sphere_centers(v)[0], q)
    assert (Jb - Jb_fd).abs().max() <= 1e-6


def test_float32_matches_float64(robot):
    q = random_q(robot, (4, 9), generator(2))
    x64, J64 = robot.sphere_centers(q)
    x32, J32 = robot.sphere_centers(q.float())
    assert x32.dtype == torch.float32 and J32.dtype == torch.float32
    assert (x32.double() - x64).abs().max() <= 1e-5
    assert (J32.double() - J64).abs().max() <= 1e-5


def test_any_leading_batch_shape(robot):
    q = random_q(robot, (2, 3, 4), generator(3))
    x, J = robot.end_effector(q)
    assert x.shape == (2, 3, 4, 2) and J.shape == (2, 3, 4, 2, 3)
    x1, J1 = robot.end_effector(q.reshape(-1, 3))
    assert torch.equal(x.reshape(-1, 2), x1) and torch.equal(J.reshape(-1, 2, 3), J1)


def test_vjp_equals_transposed_jacobian(robot):
    gen = generator(4)
    q = random_q(robot, (3, 6), gen)
    st = robot.kinematic_state(q)
    g = torch.randn(3, 6, robot.num_body_spheres + 1, 2, generator=gen, dtype=torch.float64)
    expected = torch.einsum("bnkpd,bnkp->bnd", st.jacobians(), g)
    assert torch.allclose(st.vjp(g), expected, atol=1e-12, rtol=0)


def test_matches_pytorch_kinematics_serial_jacobian(robot):
    """tgo computes Jacobians from link frames; pytorch-kinematics' SerialChain.jacobian is an
    independent implementation."""
    urdf = PLANAR3_URDF.read_text()
    serial = pk.build_serial_chain_from_urdf(urdf, "ee_link").to(dtype=torch.float64)
    q = random_q(robot, (8,), generator(5))
    J_pk = serial.jacobian(q)[:, :2, :]  # linear rows x, y
    _, J = robot.end_effector(q)
    assert (J - J_pk).abs().max() <= 1e-6


# the mixed arm with j3 following j1 and the prismatic j4 following j2: 3 DOFs (j1, j2, j5)
MIMIC_URDF = MIXED_URDF.replace(
    '<joint name="j3" type="revolute">', '<joint name="j3" type="revolute"><mimic joint="j1" multiplier="-0.7" offset="0.1"/>'
).replace('<joint name="j4" type="prismatic">', '<joint name="j4" type="prismatic"><mimic joint="j2" multiplier="1.3"/>')


def test_mimic_joints_are_one_dof_with_exact_jacobians(tmp_path):
    """A mimic joint moves with its leader: the leader is one DOF, its Jacobian column sums the
    motions (finite differences of the positions), and the vector-Jacobian products agree."""
    path = tmp_path / "mimic.urdf"
    path.write_text(MIMIC_URDF)
    spheres = [{"link": l, "offset": [0.05, 0.02, 0.0], "radius": 0.02} for l in ("l2", "l3", "l4", "tool")]
    robot = tgo.Robot.from_urdf(path, "tool", spheres)
    assert robot.joint_names == ["j1", "j2", "j5"] and robot.dof == 3
    q = random_q(robot, (2, 4), generator(7))
    st = robot.kinematic_state(q)
    J = st.jacobians()
    assert J.shape == (2, 4, 5, 3, 3)
    J_fd = fd_jacobian(lambda v: robot.kinematic_state(v).positions, q)
    assert (J - J_fd).abs().max() <= 1e-6 and J.abs().max() > 0.1
    # the mimic joints at their followed values give the same points (fixed joints folded in)
    fixed = tgo.robot.urdf.fix_joints(MIMIC_URDF, {"j1": 0.4, "j2": 0.1, "j3": -0.7 * 0.4 + 0.1, "j4": 1.3 * 0.1})
    ref = tgo.Robot(fixed, "tool", tgo.BodySpheres(("tool",), np.zeros((1, 3)), np.zeros(1)), name="fixed")
    frames = robot.link_frames(torch.tensor([0.4, 0.1, -0.3], dtype=torch.float64))
    frames_ref = ref.link_frames(torch.tensor([-0.3], dtype=torch.float64))
    assert max(float((frames[l] - frames_ref[l]).abs().max()) for l in frames) <= 1e-12
    g = torch.randn(2, 4, 5, 3, generator=generator(8), dtype=torch.float64)
    assert torch.allclose(st.vjp(g), torch.einsum("bnkpd,bnkp->bnd", J, g), atol=1e-12, rtol=0)
    rows = st.point_vjp(g[..., 1:, :], first=1)
    assert torch.allclose(rows, torch.einsum("bnkpd,bnkp->bnkd", J[..., 1:, :, :], g[..., 1:, :]), atol=1e-12, rtol=0)
    assert torch.allclose(st.jacobian_world(0), J[..., 0, :, :], atol=1e-12, rtol=0)


def test_from_urdf_with_yaml_body_spheres(robot, tmp_path):
    urdf = PLANAR3_URDF
    spec = tmp_path / "spheres.yaml"
    spec.write_text("body_spheres:\n  - {link: link2, offset: [0.25, 0, 0], radius: 0.05}\n")
    r = tgo.Robot.from_urdf(urdf, "ee_link", body_spheres=spec, task_axes=(0, 1))
    assert r.num_body_spheres == 1
    q = torch.tensor([0.0, np.pi / 2, 0.0], dtype=torch.float64)
    xb, _ = r.sphere_centers(q)
    assert torch.allclose(xb[0], torch.tensor([0.5, 0.25], dtype=torch.float64), atol=1e-7)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(end_effector="no_such_link"), "unknown link 'no_such_link'"),
        (dict(body_spheres=[{"link": "link9", "offset": [0, 0, 0], "radius": 0.1}]), "unknown link 'link9'"),
        (dict(body_spheres=[{"link": "link1", "offset": [0, 0, 0], "radius": -0.1}]), "radii >= 0"),
        (dict(task_axes=(0, 5)), "task_axes"),
    ],
)
def test_bad_robot_descriptions(kwargs, message):
    urdf = PLANAR3_URDF
    args = dict(end_effector="ee_link")
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        tgo.Robot.from_urdf(urdf, **args)


def test_bad_configurations(robot):
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 3\) joint values"):
        robot.end_effector(torch.zeros(4, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match="finite"):
        robot.end_effector(torch.tensor([0.0, float("nan"), 0.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="unknown built-in robot"):
        tgo.Robot.builtin("r2d2")
