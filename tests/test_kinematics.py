"""tgo.robot.kinematic_tree.KinematicTree: the frames of pytorch-kinematics, in float64.

Checked against pytorch-kinematics (whose float32 constants limit the agreement to ~1e-7) and
against an independent float64 reference written here (numpy, one configuration at a time).
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

import pytorch_kinematics as pk
import tgo
from tgo.robot.kinematic_tree import KinematicTree

torch.set_num_threads(1)

# A tree with branches, fixed frames in between, a constant frame off the root, non-unit axes,
# a continuous joint, and joints listed out of tree order. Branch a: revolute, prismatic, fixed
# and continuous joints; branch b (behind a fixed mount): prismatic, revolute, two revolute
# children, fixed. Levels of joint frames: [torso], [a1, b1], [a2, b2] (both mixing revolute and
# prismatic joints), [a3, b3, b4] (which indexes its parents).
BRANCHED_URDF = """<?xml version="1.0"?>
<robot name="branched">
  <link name="base"/><link name="camera"/><link name="torso"/><link name="mount"/>
  <link name="a1"/><link name="a2"/><link name="a3"/><link name="a_tip"/>
  <link name="b1"/><link name="b2"/><link name="b3"/><link name="b4"/><link name="b_tip"/>
  <joint name="jB2" type="revolute">
    <parent link="b1"/><child link="b2"/>
    <origin xyz="0.3 0.0 0.05" rpy="0.2 -0.1 0.4"/><axis xyz="1 0 0"/>
    <limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j0" type="revolute">
    <parent link="base"/><child link="torso"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 0.2 -0.5"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="1" velocity="1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="base"/><child link="camera"/>
    <origin xyz="0.5 0.5 1.0" rpy="-1.2 0.4 2.0"/>
  </joint>
  <joint name="jA1" type="revolute">
    <parent link="torso"/><child link="a1"/>
    <origin xyz="0.0 0.25 0.4" rpy="1.5707963267948966 0 0"/><axis xyz="1 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <joint name="mount_joint" type="fixed">
    <parent link="torso"/><child link="mount"/>
    <origin xyz="0.05 -0.25 0.4" rpy="-0.7 0.1 0.3"/>
  </joint>
  <joint name="jB1" type="prismatic">
    <parent link="mount"/><child link="b1"/>
    <origin xyz="0.0 -0.1 0.0" rpy="0 0 0.25"/><axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="0.2" effort="1" velocity="1"/>
  </joint>
  <joint name="jA2" type="prismatic">
    <parent link="a1"/><child link="a2"/>
    <origin xyz="0.2 0.1 0.0" rpy="0 0.5 0"/><axis xyz="0 0 2"/>
    <limit lower="0.0" upper="0.3" effort="1" velocity="1"/>
  </joint>
  <joint name="a_tip_joint" type="fixed">
    <parent link="a2"/><child link="a_tip"/>
    <origin xyz="0.0 0.0 0.15" rpy="0.1 0.2 0.3"/>
  </joint>
  <joint name="jA3" type="continuous">
    <parent link="a2"/><child link="a3"/>
    <origin xyz="0.1 0.0 0.1" rpy="0 0 -0.3"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="jB3" type="revolute">
    <parent link="b2"/><child link="b3"/>
    <origin xyz="0.2 0.05 0.0" rpy="0.4 0 0"/><axis xyz="0.3 -0.4 1.2"/>
    <limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="jB4" type="revolute">
    <parent link="b2"/><child link="b4"/>
    <origin xyz="0.2 -0.05 0.0" rpy="-0.4 0.9 0"/><axis xyz="0 0 -1"/>
    <limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="b_tip_joint" type="fixed">
    <parent link="b4"/><child link="b_tip"/>
    <origin xyz="0.12 0.0 0.0" rpy="0 0 0"/>
  </joint>
</robot>
"""


# ---------------------------------------------------------------------- independent reference
def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def _numbers(text, default):
    values = default if text is None else [float(v) for v in text.split()]
    return np.array(values, dtype=np.float64)


def numpy_fk(urdf: str, values: dict[str, float]) -> dict[str, np.ndarray]:
    """World 4x4 pose of every link reachable from the root, for joint values by name."""
    root = ET.fromstring(urdf)
    joints = root.findall("joint")
    children = {}
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
    child_links = {j.find("child").get("link") for j in joints}
    (base,) = [l.get("name") for l in root.findall("link") if l.get("name") in children and l.get("name") not in child_links]
    poses = {base: np.eye(4)}
    stack = [base]
    while stack:
        link = stack.pop()
        for j in children.get(link, []):
            o = j.find("origin")
            origin = np.eye(4)
            if o is not None:
                roll, pitch, yaw = _numbers(o.get("rpy"), (0, 0, 0))
                origin[:3, :3] = _rot_z(yaw) @ _rot_y(pitch) @ _rot_x(roll)
                origin[:3, 3] = _numbers(o.get("xyz"), (0, 0, 0))
            motion = np.eye(4)
            kind = j.get("type")
            if kind != "fixed":
                axis = _numbers(j.find("axis").get("xyz") if j.find("axis") is not None else None, (1, 0, 0))
                axis = axis / np.linalg.norm(axis)
                v = values[j.get("name")]
                if kind == "prismatic":
                    motion[:3, 3] = v * axis
                else:  # Rodrigues as cos I + sin [a]x + (1 - cos) a aT
                    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
                    motion[:3, :3] = math.cos(v) * np.eye(3) + math.sin(v) * cross + (1 - math.cos(v)) * np.outer(axis, axis)
            child = j.find("child").get("link")
            poses[child] = poses[link] @ origin @ motion
            stack.append(child)
    return poses


# ---------------------------------------------------------------------- helpers
@functools.lru_cache(maxsize=None)
def _robot(name):
    return tgo.Robot.builtin(name)


def _cases():
    """(name, urdf, lower (D,), upper (D,)) for the two built-in robots and the branched tree."""
    out = []
    for name in ("planar3", "panda"):
        r = _robot(name)
        out.append((name, r.urdf, r.lower, r.upper))
    chain = pk.build_chain_from_urdf(BRANCHED_URDF)
    lo, hi = (torch.tensor(v, dtype=torch.float64) for v in chain.get_joint_limits())
    lo, hi = torch.where(torch.isfinite(lo), lo, -math.pi), torch.where(torch.isfinite(hi), hi, math.pi)
    out.append(("branched", BRANCHED_URDF, lo, hi))
    return out


CASES = _cases()
# Agreement with pytorch-kinematics is limited by its float32 constants (rpy angles, xyz, axes):
# ~9e-8 for the Panda, ~2e-7 for the branched tree's arbitrary angles. Exactness in float64 is
# checked against the numpy reference instead.
PK_TOL = {"planar3": 1e-7, "panda": 1e-7, "branched": 5e-7}
IDS = [c[0] for c in CASES]


def _random_q(lower, upper, n, seed=0, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, lower.shape[0], generator=g, dtype=torch.float64)
    return (lower + (upper - lower) * u).to(dtype)


# ---------------------------------------------------------------------- tests
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_orders_match_pytorch_kinematics(case):
    _, urdf, _, _ = case
    tree = KinematicTree.from_urdf(urdf)
    chain = pk.build_chain_from_urdf(urdf)
    assert tree.joint_names == list(chain.get_joint_parameter_names())
    assert tree.frame_names == [chain.idx_to_frame[i] for i in range(chain._num_frames)]
    assert tree.frame_to_idx == chain.frame_to_idx
    assert set(tree.frame_names) == set(chain.get_frame_names(exclude_fixed=False))
    assert torch.equal(tree.parents, chain._direct_parent_idx)
    assert torch.equal(tree.dof_frame_idx, chain._dof_frame_indices)
    assert torch.equal(tree.is_revolute, chain._dof_is_revolute)
    assert torch.equal(tree.ancestor_mask, chain._dof_ancestor_mask.bool())
    assert tree.axes.dtype == torch.float64
    torch.testing.assert_close(tree.axes, chain.axes.double(), atol=1e-7, rtol=0)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_forward_matches_pytorch_kinematics(case):
    name, urdf, lower, upper = case
    q = _random_q(lower, upper, 200)
    tree = KinematicTree.from_urdf(urdf)
    chain = pk.build_chain_from_urdf(urdf).to(dtype=torch.float64)
    if name != "branched":
        assert tree.frame_names == [_robot(name)._chain64.idx_to_frame[i] for i in range(tree.num_frames)]
    T = tree.forward(q)
    Tpk = chain.forward_kinematics_tensor(q, analytical_grad=False)
    assert T.shape == Tpk.shape == (tree.num_frames, 200, 4, 4)
    assert T.dtype == torch.float64
    assert (T - Tpk).abs().max() < PK_TOL[name]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_forward_matches_numpy_reference(case):
    _, urdf, lower, upper = case
    q = _random_q(lower, upper, 20, seed=1)
    tree = KinematicTree.from_urdf(urdf)
    T = tree.forward(q).numpy()
    for b in range(q.shape[0]):
        ref = numpy_fk(urdf, dict(zip(tree.joint_names, q[b].tolist())))
        assert set(ref) == set(tree.frame_names)
        for f, name in enumerate(tree.frame_names):
            np.testing.assert_allclose(T[f, b], ref[name], rtol=0, atol=1e-12, err_msg=f"frame {name}, configuration {b}")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_forward_rt_is_forward(case):
    _, urdf, lower, upper = case
    q = _random_q(lower, upper, 9, seed=2)
    tree = KinematicTree.from_urdf(urdf)
    T = tree.forward(q)
    R, t = tree.forward_rt(q)
    assert R.shape == (tree.num_frames, 9, 3, 3) and t.shape == (tree.num_frames, 9, 3)
    assert torch.equal(R, T[..., :3, :3]) and torch.equal(t, T[..., :3, 3])
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
    assert torch.equal(T[..., 3, :], bottom.expand(tree.num_frames, 9, 4))
    eye = torch.eye(3, dtype=torch.float64)
    assert (R @ R.transpose(-1, -2) - eye).abs().max() < 1e-14


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_jacobians(case):
    name, urdf, lower, upper = case
    tree = KinematicTree.from_urdf(urdf)
    picks = {"planar3": ["ee_link", "link2"], "panda": ["panda_hand_tcp", "panda_link4", "panda_leftfinger"]}
    frames = torch.tensor([tree.frame_to_idx[n] for n in picks.get(name, ["a_tip", "a3", "b3", "b_tip", "camera"])])
    q = _random_q(lower, upper, 3, seed=3)

    def positions(x):  # (Bf, D) -> (Bf, n, 3)
        return tree.forward_rt(x)[1][frames].transpose(0, 1)

    h = 1e-6
    D = tree.dof
    for b in range(q.shape[0]):
        qb = q[b : b + 1]
        steps = h * torch.eye(D, dtype=torch.float64)
        fd = (positions(qb + steps) - positions(qb - steps)) / (2 * h)  # (D, n, 3)
        fd = fd.permute(1, 2, 0)  # (n, 3, D)
        R, t = tree.forward_rt(qb)
        z = (R[tree.dof_frame_idx, 0] @ tree.axes[..., None])[..., 0]  # (D, 3)
        o = t[tree.dof_frame_idx, 0]  # (D, 3)
        p = t[frames, 0]  # (n, 3)
        rev = torch.linalg.cross(z[None].expand(len(frames), D, 3), p[:, None] - o[None], dim=-1)
        cols = torch.where(tree.is_revolute[None, :, None], rev, z[None].expand_as(rev))
        cols = cols * tree.ancestor_mask.T[frames][..., None]  # (n, D, 3)
        geometric = cols.transpose(1, 2)  # (n, 3, D)
        assert (fd - geometric).abs().max() < 1e-8
        auto = torch.autograd.functional.jacobian(lambda x: positions(x[None])[0], qb[0])  # (n, 3, D)
        assert (auto - geometric).abs().max() < 1e-12


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_float32(case):
    _, urdf, lower, upper = case
    tree = KinematicTree.from_urdf(urdf)
    q = _random_q(lower, upper, 50, seed=4)
    T32 = tree.forward(q.float())
    R32, t32 = tree.forward_rt(q.float())
    assert T32.dtype == R32.dtype == t32.dtype == torch.float32
    assert (T32.double() - tree.forward(q)).abs().max() < 1e-5
    assert set(tree._cache) == {(q.device, torch.float32), (q.device, torch.float64)}
    assert tree.to(torch.float32) is tree


@pytest.mark.parametrize("Bf", [1, 1000])
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_batch_sizes(case, Bf):
    name, urdf, lower, upper = case
    tree = KinematicTree.from_urdf(urdf)
    chain = pk.build_chain_from_urdf(urdf).to(dtype=torch.float64)
    q = _random_q(lower, upper, Bf, seed=5)
    T = tree.forward(q)
    assert T.shape == (tree.num_frames, Bf, 4, 4)
    assert (T - chain.forward_kinematics_tensor(q, analytical_grad=False)).abs().max() < PK_TOL[name]
    # each configuration alone gives the same frames
    for b in (0, Bf - 1):
        torch.testing.assert_close(tree.forward(q[b : b + 1])[:, 0], T[:, b], atol=1e-15, rtol=0)


def test_branched_tree_structure():
    tree = KinematicTree.from_urdf(BRANCHED_URDF)
    assert [lv[2] for lv in tree._levels] == ["root", "one", "same", "gather"]
    assert [lv[4] for lv in tree._levels] == [(0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3), (0, 1, 2)]
    chain = pk.build_chain_from_urdf(BRANCHED_URDF)
    # pytorch-kinematics numbers frames breadth first; its get_frame_names walks depth first.
    assert tree.frame_names != list(chain.get_frame_names(exclude_fixed=False))
    assert tree.dof == 8 and tree.num_frames == 13


def test_missing_axis_defaults_to_x_like_urdf():
    """A movable joint without ``<axis>`` turns about x (the URDF default)."""
    urdf = """<robot name="r"><link name="a"/><link name="b"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
      <origin xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
    tree = KinematicTree.from_urdf(urdf)
    torch.testing.assert_close(tree.axes, torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64))
    q = torch.tensor([[0.3]], dtype=torch.float64)
    np.testing.assert_allclose(tree.forward(q)[1, 0].numpy(), numpy_fk(urdf, {"j": 0.3})["b"], atol=1e-15)


def test_link_origin_is_applied_like_pytorch_kinematics():
    """A (non-standard) ``<origin>`` directly in a ``<link>`` is applied before the joint origin
    (for the root: it is the root's pose)."""
    urdf = """<robot name="r"><link name="a"><origin xyz="1 0 0" rpy="0 0 0.5"/></link>
      <link name="b"><origin xyz="0.1 0.2 0.3" rpy="0.3 0 0"/></link><link name="c"/>
      <joint name="k" type="fixed"><parent link="a"/><child link="c"/><origin xyz="0 1 0"/></joint>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
      <origin xyz="0 0 1" rpy="0 0.2 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
    q = torch.tensor([[0.4], [-0.7]], dtype=torch.float64)
    T = KinematicTree.from_urdf(urdf).forward(q)
    Tpk = pk.build_chain_from_urdf(urdf).to(dtype=torch.float64).forward_kinematics_tensor(q, analytical_grad=False)
    assert (T - Tpk).abs().max() < 1e-7


def test_errors():
    with pytest.raises(ValueError, match="could not parse URDF"):
        KinematicTree.from_urdf("<robot name='r'><link name='a'>")
    loop = BRANCHED_URDF.replace('<joint name="jB4" type="revolute">', '<joint name="jB4" type="revolute"><mimic joint="jB3"/>')
    loop = loop.replace('<joint name="jB3" type="revolute">', '<joint name="jB3" type="revolute"><mimic joint="jB4"/>')
    with pytest.raises(ValueError, match="form a cycle"):
        KinematicTree.from_urdf(loop)
    with pytest.raises(ValueError, match="mimics an unknown joint 'nope'"):
        KinematicTree.from_urdf(_with_mimic("jB4", "nope", 1.0, 0.0))
    with pytest.raises(ValueError, match="unsupported joint type 'floating'"):
        KinematicTree.from_urdf(BRANCHED_URDF.replace('name="jA3" type="continuous"', 'name="jA3" type="floating"'))
    with pytest.raises(ValueError, match="axis must not be zero"):
        KinematicTree.from_urdf(BRANCHED_URDF.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', 1))
    tree = KinematicTree.from_urdf(BRANCHED_URDF)
    bad_inputs = (torch.zeros(tree.dof, dtype=torch.float64), torch.zeros(2, tree.dof + 1), torch.zeros(2, tree.dof, dtype=torch.long))
    for bad in bad_inputs:
        with pytest.raises(ValueError, match=r"expected floating-point joint values \(Bf, 8\)"):
            tree.forward(bad)


def _with_mimic(joint: str, leader: str, multiplier: float, offset: float, urdf: str = BRANCHED_URDF) -> str:
    tag = f'<joint name="{joint}" type="'
    i = urdf.index(tag)
    j = urdf.index(">", i) + 1
    return urdf[:j] + f'<mimic joint="{leader}" multiplier="{multiplier}" offset="{offset}"/>' + urdf[j:]


def test_mimic_joints_follow_their_leader():
    # jB4 follows jB3 (a sibling), the prismatic jA2 follows jB1 (another branch), jB2 follows jA2
    urdf = _with_mimic("jB4", "jB3", -1.5, 0.2)
    urdf = _with_mimic("jA2", "jB1", 0.5, 0.05, urdf)
    urdf = _with_mimic("jB2", "jA2", 2.0, -0.1, urdf)  # a mimic of a mimic: 2·(0.5·jB1 + 0.05) − 0.1
    tree = KinematicTree.from_urdf(urdf)
    assert tree.joint_names == ["j0", "jA1", "jA3", "jB1", "jB3"] and tree.dof == 5 and tree.num_motions == 8
    q = 0.6 * torch.randn(4, tree.dof, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    T = tree.forward(q)
    for b in range(q.shape[0]):
        v = dict(zip(tree.joint_names, q[b].tolist()))
        v["jB4"] = -1.5 * v["jB3"] + 0.2
        v["jA2"] = 0.5 * v["jB1"] + 0.05
        v["jB2"] = 2.0 * v["jA2"] - 0.1
        for name, pose in numpy_fk(urdf, v).items():
            np.testing.assert_allclose(T[tree.frame_to_idx[name], b].numpy(), pose, atol=1e-12, rtol=0)
    # the multipliers map motions to joints
    M = tree.motion_map
    assert M.shape == (8, 5)
    assert float(M[tree.num_motions - 1].abs().sum()) > 0 and torch.equal(M[:5], torch.eye(5, dtype=torch.float64))
    # the raw Panda: its second finger mimics the first, so 8 DOFs
    panda = KinematicTree.from_urdf(tgo.robot.builtin.panda_urdf_path().read_text())
    assert panda.dof == 8 and "panda_finger_joint2" not in panda.joint_names


def test_zero_dof_tree():
    urdf = """<robot name="r"><link name="a"/><link name="b"/>
      <joint name="j" type="fixed"><parent link="a"/><child link="b"/><origin xyz="1 2 3" rpy="0.1 0.2 0.3"/></joint></robot>"""
    tree = KinematicTree.from_urdf(urdf)
    T = tree.forward(torch.zeros(4, 0, dtype=torch.float64))
    assert T.shape == (2, 4, 4, 4)
    np.testing.assert_allclose(T[1, 3].numpy(), numpy_fk(urdf, {})["b"], atol=1e-15)


@pytest.mark.slow
def test_compile_matches_eager():
    urdf = _robot("panda").urdf
    eager, compiled = KinematicTree.from_urdf(urdf), KinematicTree.from_urdf(urdf, compile=True)
    for Bf, dtype in ((64, torch.float64), (5, torch.float64)):
        q = _random_q(_robot("panda").lower, _robot("panda").upper, Bf, seed=6, dtype=dtype)
        torch.testing.assert_close(compiled.forward(q), eager.forward(q), atol=1e-13, rtol=0)


@pytest.mark.slow
def test_robot_compile_kinematics_switch():
    """Robot.compile_kinematics routes the FK through torch.compile; results are unchanged."""
    robot = tgo.Robot.builtin("planar3")
    q = torch.rand(64, robot.dof, dtype=torch.float64)
    eager = robot.kinematic_state(q).positions
    assert robot.compile_kinematics is False
    robot.compile_kinematics = True
    try:
        compiled = robot.kinematic_state(q).positions
    finally:
        robot.compile_kinematics = False
    assert (compiled - eager).abs().max() < 1e-12
