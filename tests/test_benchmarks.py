"""MotionBenchMaker loading: geometry checked against brute-force numpy distances built from the
YAML numbers, limits of the start and goal configurations, error messages."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import tgo
from tgo.scene.motionbenchmaker import (
    BenchmarkProblem,
    immobile_spheres,
    load_motionbenchmaker,
    without_immobile_spheres,
)
from tgo.scene.world import quaternion_matrix

BOOKSHELF = Path(os.environ.get("TGO_MOTIONBENCHMAKER", tgo.data_path("motionbenchmaker/bookshelf_small_panda.yaml")))
needs_bookshelf = pytest.mark.skipif(not BOOKSHELF.is_file(), reason=f"{BOOKSHELF} not found")


# ---------------------------------------------------------------------- brute-force reference
def quat_rotate(wxyz, v):
    """Rotate v (3,) by the unit quaternion (w, x, y, z) as q v q* (Hamilton products)."""
    def mul(a, b):
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return np.array([
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ])

    q = np.asarray(wxyz, dtype=float)
    q = q / np.linalg.norm(q)
    conj = q * np.array([1, -1, -1, -1])
    return mul(mul(q, np.concatenate([[0.0], v])), conj)[1:]


def to_local(x, pose):
    """World point -> obstacle frame, by rotating with the inverse quaternion."""
    p, q = np.asarray(pose[:3], float), np.asarray(pose[3:], float)
    return quat_rotate(q * np.array([1, -1, -1, -1]), x - p)


def box_distance(x, dims, pose):
    """Outside: distance to the closest point of the solid box; inside: minus the distance to
    the nearest face."""
    local = to_local(x, pose)
    h = np.asarray(dims, float) / 2
    closest = np.clip(local, -h, h)
    if np.any(np.abs(local) > h):
        return float(np.linalg.norm(local - closest))
    return -float(np.min(h - np.abs(local)))


def cylinder_distance(x, radius, height, pose):
    local = to_local(x, pose)
    a, rho, hl = local[2], np.hypot(local[0], local[1]), height / 2
    if rho > radius or abs(a) > hl:
        return float(np.hypot(max(rho - radius, 0.0), max(abs(a) - hl, 0.0)))
    return -float(min(radius - rho, hl - abs(a)))


def reference_distance(x, obstacles):
    ds = [box_distance(x, o["dims"], o["pose"]) for o in (obstacles.get("cuboid") or {}).values()]
    ds += [cylinder_distance(x, o["radius"], o["height"], o["pose"]) for o in (obstacles.get("cylinder") or {}).values()]
    return min(ds)


def sample_points(obstacles, n_per, rng):
    """Points around every obstacle (inside and outside): its centre plus offsets up to its
    size + 10 cm in every direction."""
    pts = []
    for kind, group in obstacles.items():
        for o in group.values():
            ext = np.asarray(o["dims"], float) / 2 if kind == "cuboid" else np.array([o["radius"], o["radius"], o["height"] / 2])
            c = np.asarray(o["pose"][:3], float)
            local = rng.uniform(-1, 1, size=(n_per, 3)) * (ext + 0.1)
            local[: n_per // 3] *= ext / (ext + 0.1) * 0.95  # a third surely inside the obstacle's extent
            pts += [c + quat_rotate(o["pose"][3:], v) for v in local]
    return np.array(pts)


def check_geometry(problem: BenchmarkProblem, obstacles: dict, seed=0, n_per=30):
    rng = np.random.default_rng(seed)
    pts = sample_points(obstacles, n_per, rng)
    ref = np.array([reference_distance(x, obstacles) for x in pts])
    d, _ = problem.scene.signed_distance(torch.as_tensor(pts)[None])
    assert np.abs(d[0].numpy() - ref).max() <= 1e-9
    assert (ref < 0).sum() >= len(pts) // 4 and (ref > 0).sum() >= len(pts) // 4  # both sides tested
    return ref


# ---------------------------------------------------------------------- the bookshelf file
@pytest.fixture(scope="module")
def bookshelf():
    return load_motionbenchmaker(BOOKSHELF), yaml.safe_load(BOOKSHELF.read_text())


@needs_bookshelf
def test_bookshelf_problems(bookshelf):
    problems, raw = bookshelf
    entries = raw["bookshelf_small_panda"]
    assert [p.name for p in problems] == [f"bookshelf_small_panda/{i}" for i in range(5)]
    for p, e in zip(problems, entries):
        assert p.start.dtype == torch.float64 and p.start.shape == (7,)
        assert torch.equal(p.start, torch.tensor(e["start"], dtype=torch.float64))
        assert p.goal_ik.shape == (len(e["goal_ik"]), 7)
        assert torch.equal(p.goal_ik, torch.tensor(e["goal_ik"], dtype=torch.float64))
        gp = e["goal_pose"]
        assert torch.allclose(p.goal_pose, torch.tensor(gp["position_xyz"] + gp["quaternion_wxyz"], dtype=torch.float64), atol=1e-6)
        assert p.scene.dim == 3 and p.scene.batch_size == 1
        assert p.scene.primitives["box"]["valid"].shape[1] == len(e["obstacles"]["cuboid"]) == 5
        assert p.scene.primitives["cylinder"]["valid"].shape[1] == len(e["obstacles"]["cylinder"]) == 3
        assert p.obstacle_names[:5] == tuple(e["obstacles"]["cuboid"]) and p.goal_frame == "panda_hand"


@needs_bookshelf
@pytest.mark.parametrize("index", range(5))
def test_bookshelf_geometry_matches_brute_force(bookshelf, index):
    problems, raw = bookshelf
    check_geometry(problems[index], raw["bookshelf_small_panda"][index]["obstacles"], seed=index)


@needs_bookshelf
def test_bookshelf_configurations_within_limits(bookshelf):
    """Starts lie strictly inside the Panda's limits. Some goal_ik values exceed a limit by
    float32 round-off (up to 6e-8 rad, joints 4 and 6 / indices 3-5): within 1e-6 they all fit."""
    problems, _ = bookshelf
    robot = tgo.Robot.builtin("panda")
    over = []
    for p in problems:
        assert robot.within_limits(p.start).item()
        assert robot.within_limits(p.goal_ik, tol=1e-6).all()
        over += [(p.name, i) for i in (~robot.within_limits(p.goal_ik)).nonzero().flatten().tolist()]
    lo, hi = robot.limits(problems[0].start)
    worst = max(float(torch.maximum(lo - p.goal_ik, p.goal_ik - hi).max()) for p in problems)
    assert worst < 1e-7, worst  # only round-off; `over` lists the goals a strict check rejects
    assert robot.within_limits(problems[0].goal_ik[0]).item()


@needs_bookshelf
def test_immobile_spheres_and_start_clearance(bookshelf):
    """tgo's panda_link1 spheres lie on joint 1's axis (and one panda_link2 sphere on the
    joint 1/2 axes crossing): they never move, and they sit 9 cm inside cube_robot_stand. Without
    them every start is collision free."""
    problems, _ = bookshelf
    panda = tgo.Robot.builtin("panda")
    mask = immobile_spheres(panda)
    assert {panda.body.links[i] for i in np.flatnonzero(mask)} <= {"panda_link1", "panda_link2"}
    assert all(mask[i] for i, l in enumerate(panda.body.links) if l == "panda_link1")
    robot = without_immobile_spheres(panda)
    assert robot.num_body_spheres == panda.num_body_spheres - int(mask.sum())
    q = torch.stack([p.start for p in problems])[:, None].expand(-1, 3, -1).contiguous()
    scene = tgo.Scene.stack([p.scene for p in problems])
    free_full, _ = tgo.collision_check(panda, scene, q)
    free, clearance = tgo.collision_check(robot, scene, q)
    assert not free_full.any() and free.all() and (clearance > 0.1).all()
    x0, _ = panda.end_effector(q)
    x1, _ = robot.end_effector(q)
    assert torch.equal(x0, x1)


# ---------------------------------------------------------------------- synthetic files
def synthetic(rng, n_box=3, n_cyl=3):
    def quat():
        q = rng.normal(size=4)
        return (q / np.linalg.norm(q)).tolist()

    obstacles = {
        "cuboid": {f"b{i}": {"dims": rng.uniform(0.05, 0.5, 3).tolist(), "pose": rng.uniform(-1, 1, 3).tolist() + quat()} for i in range(n_box)},
        "cylinder": {f"c{i}": {"radius": float(rng.uniform(0.02, 0.2)), "height": float(rng.uniform(0.05, 0.6)),
                               "pose": rng.uniform(-1, 1, 3).tolist() + quat()} for i in range(n_cyl)},
    }
    entry = {"start": [0.0] * 7, "goal_ik": [[0.1] * 7, [0.2] * 7],
             "goal_pose": {"frame": "panda_hand", "position_xyz": [0.5, 0.0, 0.5], "quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]},
             "obstacles": obstacles}
    return entry


def write(tmp_path, data, name="p.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_rotations_match_brute_force(tmp_path, seed):
    rng = np.random.default_rng(seed)
    entry = synthetic(rng)
    (problem,) = load_motionbenchmaker(write(tmp_path, {"synthetic": [entry]}))
    assert problem.name == "synthetic/0" and problem.goal_ik.shape == (2, 7)
    check_geometry(problem, entry["obstacles"], seed=seed)


def test_quaternion_matrix_columns_are_the_rotated_axes():
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = quaternion_matrix(q.tolist()).numpy()
        for k in range(3):
            assert np.abs(R[:, k] - quat_rotate(q, np.eye(3)[k])).max() < 1e-12
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12 and np.linalg.det(R) > 0


def test_small_quaternion_deviation_is_normalized(tmp_path):
    entry = synthetic(np.random.default_rng(4), 1, 1)
    q = np.array(entry["obstacles"]["cuboid"]["b0"]["pose"][3:]) * (1 + 5e-4)
    entry["obstacles"]["cuboid"]["b0"]["pose"][3:] = q.tolist()
    (problem,) = load_motionbenchmaker(write(tmp_path, {"s": [entry]}))
    R = problem.scene.primitives["box"]["rotations"][0, 0]
    assert (R.T @ R - torch.eye(3, dtype=torch.float64)).abs().max() < 1e-12
    check_geometry(problem, entry["obstacles"])  # the reference normalizes too


def test_errors(tmp_path):
    entry = synthetic(np.random.default_rng(5), 1, 1)
    with pytest.raises(ValueError, match="file not found"):
        load_motionbenchmaker(tmp_path / "missing.yaml")
    for key in ("start", "goal_ik", "goal_pose", "obstacles"):
        bad = {k: v for k, v in entry.items() if k != key}
        with pytest.raises(ValueError, match=f"s/0.*missing key '{key}'"):
            load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    bad = yaml.safe_load(yaml.safe_dump(entry))
    del bad["obstacles"]["cylinder"]["c0"]["height"]
    with pytest.raises(ValueError, match="cylinder 'c0'.*missing key 'height'"):
        load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    bad = yaml.safe_load(yaml.safe_dump(entry))
    bad["obstacles"]["cuboid"]["b0"]["pose"][3:] = [1.0, 0.1, 0.0, 0.0]  # norm 1.005
    with pytest.raises(ValueError, match="cuboid 'b0'.*unit quaternion.*norm 1.00499"):
        load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    bad = yaml.safe_load(yaml.safe_dump(entry))
    bad["goal_pose"]["quaternion_wxyz"] = [0.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="goal_pose.*unit quaternion"):
        load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    bad = yaml.safe_load(yaml.safe_dump(entry))
    bad["obstacles"]["mesh"] = {"m0": {"file": "x.stl"}}
    with pytest.raises(ValueError, match=r"unknown obstacle type\(s\) \['mesh'\].*cuboid.*cylinder"):
        load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    bad = yaml.safe_load(yaml.safe_dump(entry))
    bad["goal_ik"][1] = [0.0] * 6
    with pytest.raises(ValueError, match=r"goal_ik\[1\]: expected 7 numbers"):
        load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    bad = yaml.safe_load(yaml.safe_dump(entry))
    bad["obstacles"]["cuboid"]["b0"]["dims"] = [0.1, -0.1, 0.1]
    with pytest.raises(ValueError, match="dims: expected positive"):
        load_motionbenchmaker(write(tmp_path, {"s": [bad]}))
    (tmp_path / "evil.yaml").write_text("s: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ValueError, match="not valid YAML"):  # safe_load: no constructors
        load_motionbenchmaker(tmp_path / "evil.yaml")


