"""The independent demonstrator (tgo.experiments.demonstrator) and the data sets made with it:
its pytorch-kinematics FK against tgo's, its distances against brute force, a small planar
demonstration, its imports, and the shipped planar_avoidance_independent.npz and panda_tuning/."""

from __future__ import annotations

import ast
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import tgo
from tgo.tuning.avoidance import AvoidanceSet
from tgo.experiments import demonstrator as demonstrator_module
from tgo.experiments.demonstrator import ArmModel, Demonstrator, interpolate, sphere_distance

from common import SEED, generator

ROOT = Path(__file__).resolve().parents[1]
PANDA_DIR = Path(tgo.data_path("panda_tuning"))
PLANAR_SET = Path(tgo.data_path("planar_avoidance_independent.npz"))
FORBIDDEN = ("tgo.optim.planner", "tgo.optim.costs", "tgo.optim.cost_term", "tgo.scene.scene", "tgo.scene.signed_distance", "tgo.scene.clearance",
             "tgo.robot.kinematic_tree", "tgo.robot.kinematic_state", "tgo.optim.iterations", "tgo.linalg.banded")


@pytest.fixture(scope="module")
def robots():
    return {name: tgo.Robot.builtin(name) for name in ("planar3", "panda")}


def random_q(robot, count: int, seed: int = SEED) -> torch.Tensor:
    u = torch.rand(count, robot.dof, generator=generator(seed), dtype=torch.float64)
    return robot.lower + (robot.upper - robot.lower) * u


@pytest.mark.parametrize("name", ["planar3", "panda"])
def test_fk_equals_tgo_kinematics(robots, name):
    robot = robots[name]
    arm = ArmModel(robot)
    q = random_q(robot, 24).reshape(4, 6, robot.dof)
    hand, body = arm.points(q)
    positions = robot.kinematic_state(q).positions  # (4, 6, 1 + U, P)
    assert hand.shape == positions[..., 0, :].shape and body.shape == positions[..., 1:, :].shape
    assert (hand - positions[..., 0, :]).abs().max() <= 1e-9
    assert (body - positions[..., 1:, :]).abs().max() <= 1e-9


def test_fk_follows_robot_joint_order(robots):
    """Permuting q's columns moves the hand: the pk joint order is mapped, not assumed."""
    robot = robots["panda"]
    arm = ArmModel(robot)
    q = random_q(robot, 5)
    assert arm.perm.tolist() == [robot.joint_names.index(n) for n in arm.chain.get_joint_parameter_names()]
    assert (arm.hand(q) - arm.hand(q.flip(-1))).abs().max() > 1e-3


def test_sphere_distance_against_brute_force():
    rng = np.random.default_rng(SEED)
    points = rng.normal(size=(5, 7, 3))
    centers = rng.normal(size=(4, 3))
    radii = rng.uniform(0.05, 0.5, size=4)
    got = sphere_distance(torch.as_tensor(points), torch.as_tensor(centers), torch.as_tensor(radii)).numpy()
    want = np.empty((5, 7, 4))
    for i in range(5):
        for j in range(7):
            for k in range(4):
                want[i, j, k] = math.sqrt(sum((points[i, j, a] - centers[k, a]) ** 2 for a in range(3))) - radii[k]
    assert np.abs(got - want).max() <= 1e-12
    inside = sphere_distance(torch.zeros(1, 2, dtype=torch.float64), torch.tensor([[0.3, 0.4]], dtype=torch.float64),
                             torch.tensor([1.0], dtype=torch.float64))
    assert float(inside) == pytest.approx(-0.5, abs=1e-15)


def test_interpolate_is_linear_in_time():
    x = torch.tensor([[0.0, 1.0], [2.0, 3.0], [4.0, 7.0]], dtype=torch.float64)
    y = interpolate(x, 5)
    assert torch.allclose(y, torch.tensor([[0.0, 1.0], [1.0, 2.0], [2.0, 3.0], [3.0, 5.0], [4.0, 7.0]], dtype=torch.float64))


def test_demonstrator_small_planar_case(robots):
    robot = robots["planar3"]
    demonstrator = Demonstrator(robot, clearance=0.07)
    t = torch.linspace(0, 1, 30, dtype=torch.float64)[:, None]
    q_ref = torch.tensor([0.0, 1.0, 0.5], dtype=torch.float64) + t * torch.tensor([1.2, -0.6, 0.3], dtype=torch.float64)
    x_ref = demonstrator.arm.hand(q_ref)
    centers, radii = x_ref[15:16] + 0.05, torch.tensor([0.1], dtype=torch.float64)
    assert float(demonstrator.arm.clearance(q_ref, centers, radii).min()) < 0  # the reference collides
    result = demonstrator.demonstrate(q_ref, x_ref, centers, radii, samples=40)
    assert result.q.shape == (40, 3)
    assert result.converged
    assert result.clearance >= demonstrator.clearance - demonstrator.tolerance
    assert float(demonstrator.arm.clearance(result.q, centers, radii).min()) == pytest.approx(result.clearance, abs=1e-15)
    assert torch.equal(result.q[0], q_ref[0]) and torch.equal(result.q[-1], q_ref[-1])
    assert result.gradients[-1] <= demonstrator.gradient_tolerance
    # far from the obstacle the demonstration returns to the reference
    hand = demonstrator.arm.hand(result.q)
    assert float((hand[-3:] - interpolate(x_ref, 40)[-3:]).norm(dim=-1).max()) < 0.01


def test_demonstrator_rejects_bad_input(robots):
    robot = robots["planar3"]
    with pytest.raises(ValueError, match="clearance"):
        Demonstrator(robot, clearance=-0.1)
    demonstrator = Demonstrator(robot)
    q = torch.zeros(10, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"x_ref \(N, 2\)"):
        demonstrator.demonstrate(q, torch.zeros(10, 3, dtype=torch.float64), torch.zeros(1, 2), torch.ones(1))
    with pytest.raises(ValueError, match="centers"):
        demonstrator.demonstrate(q, torch.zeros(10, 2, dtype=torch.float64), torch.zeros(1, 3), torch.ones(1))


def _imported_modules(path: Path, package: str) -> set[str]:
    """Every module an ``import``/``from ... import`` of ``path`` names (relative ones resolved
    against ``package``), with ``from X import y`` counted as both X and X.y."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            out.add(module)
            out.update(f"{module}.{a.name}" for a in node.names)
    return out


def test_module_imports_no_tgo_planner_code():
    modules = _imported_modules(Path(demonstrator_module.__file__), "tgo.experiments")
    assert not [m for m in modules if m.startswith("tgo") or m.startswith(".")], modules  # no tgo module at all
    assert not [m for m in modules for f in FORBIDDEN if m == f or m.startswith(f + ".")]
    assert "pytorch_kinematics" in modules and "torch" in modules


def test_import_checker_sees_relative_imports(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("from ..optim.planner import Planner\nfrom .. import scene\nimport tgo.optim.costs\n")
    modules = _imported_modules(src, "tgo.experiments")
    assert {"tgo.optim.planner", "tgo.scene", "tgo.optim.costs"} <= modules


# ---------------------------------------------------------------------------- shipped data


def _check_planar_set(path: Path, robot) -> AvoidanceSet:
    data = AvoidanceSet.load(path)
    source = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    assert np.isnan(data.theta_star).all() and data.theta_star.shape == (4,)
    assert np.array_equal(data.centers, source.centers) and np.array_equal(data.radii, source.radii)
    assert np.array_equal(data.split, source.split) and np.array_equal(data.guide_demos, source.guide_demos)
    assert data.settings["planner"] == source.settings["planner"]
    assert data.demos.shape == source.demos.shape
    gen = data.settings["generator"]
    assert gen["clearance"] == 0.07 and len(gen["scenes"]) == len(data) and all(s["converged"] for s in gen["scenes"])
    arm = ArmModel(robot)
    q_ref = torch.as_tensor(data.guide_demos).mean(0).numpy()  # the joint reference, as the script takes it
    for i in range(len(data)):
        valid = data.radii[i] >= 0
        q = torch.as_tensor(data.demos[i])
        clearance = arm.clearance(q, torch.as_tensor(data.centers[i][valid]), torch.as_tensor(data.radii[i][valid]))
        assert float(clearance.min()) >= 0.0
        assert float(clearance.min()) == pytest.approx(gen["scenes"][i]["min_clearance"], abs=1e-12)
        assert np.array_equal(data.demos[i, 0], q_ref[0]) and np.array_equal(data.demos[i, -1], q_ref[-1])
        # the obstacle matters: the demonstration leaves the demonstrations' mean
        assert np.abs(data.demos[i] - q_ref).max() > 0.05
    return data


def test_shipped_planar_independent_set(robots):
    _check_planar_set(PLANAR_SET, robots["planar3"])


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=np.float64)


def _check_panda_folder(folder: Path, robot) -> dict:
    from tgo.inputs.obstacles import load_obstacles

    listing = yaml.safe_load((folder / "avoiding.yaml").read_text())
    text = (folder / "avoiding.yaml").read_text()
    assert text.startswith("# avoiding demonstrations for `tgo tune`") and "0.08 m" in text and "seed" in text
    entries = listing["demonstrations"]
    assert len(entries) == 24 and len(list(folder.glob("avoid_*.csv"))) == 24 and len(list(folder.glob("scene_*.yaml"))) == 24
    assert [e["split"] for e in entries] == ["train", "heldout"] * 12
    info = json.loads((folder / "generator.json").read_text())
    contexts = np.asarray(tgo.Demonstrations.load(tgo.data_path("panda_demos.npz")).contexts)
    arm = ArmModel(robot)
    for k, e in enumerate(entries):
        assert set(e) == {"name", "demo", "obstacles", "context", "split"}
        header, values = _read_csv(folder / e["demo"])
        assert header == ["time", *robot.joint_names]
        assert values.shape == (150, 8) and values[0, 0] == 0.0 and values[-1, 0] == pytest.approx(6.0, abs=1e-12)
        scene = yaml.safe_load((folder / e["obstacles"][0]).read_text())
        assert scene["units"] == "m" and len(scene["spheres"]) == 1 and scene["spheres"][0]["name"] == "ball"
        ball = scene["spheres"][0]
        obstacles = load_obstacles(robot, primitives=[folder / e["obstacles"][0]])  # tgo reads the format
        assert obstacles.count == {"sphere": 1}
        assert 0.05 <= ball["radius"] <= 0.08 and ball["center"][2] - ball["radius"] >= 0.02
        assert np.all(np.asarray(e["context"]) >= contexts.min(0)) and np.all(np.asarray(e["context"]) <= contexts.max(0))
        q = torch.as_tensor(values[:, 1:])
        clearance = arm.clearance(q, torch.tensor([ball["center"]], dtype=torch.float64),
                                  torch.tensor([ball["radius"]], dtype=torch.float64))
        assert float(clearance.min()) >= 0.0
        assert float(clearance.min()) >= 0.08 - 1e-3 - 1e-12  # the demonstrator's target within its tolerance
        assert info["scenes"][k]["converged"] and info["scenes"][k]["context"] == e["context"]
        assert 0.25 + 0.5 * k / 24 <= info["scenes"][k]["phase"] <= 0.25 + 0.5 * (k + 1) / 24
        assert bool(robot.within_limits(q).all())
    assert info["demonstrator"]["clearance"] == 0.08 and set(info["rejected_draws"]) >= {"start_goal", "floor"}
    return info


def test_shipped_panda_tuning_folder(robots):
    _check_panda_folder(PANDA_DIR, robots["panda"])


@pytest.mark.slow
def test_generators_reproduce_the_shipped_files(tmp_path, robots):
    """Both scripts, rerun into a temporary folder, give the shipped files (same platform)."""
    planar = tmp_path / "planar.npz"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_planar_independent_avoidance.py"), "--out", str(planar)],
                   check=True, capture_output=True, text=True)
    subprocess.run([sys.executable, str(ROOT / "scripts" / "make_panda_tuning.py"), "--out", str(tmp_path / "panda")],
                   check=True, capture_output=True, text=True)
    new, old = _check_planar_set(planar, robots["planar3"]), AvoidanceSet.load(PLANAR_SET)
    assert np.abs(new.demos - old.demos).max() <= 1e-12
    assert json.dumps(new.settings, sort_keys=True) == json.dumps(old.settings, sort_keys=True) or \
        _close(new.settings, old.settings)
    new_info = _check_panda_folder(tmp_path / "panda", robots["panda"])
    assert _close(new_info, json.loads((PANDA_DIR / "generator.json").read_text()))
    assert _close(yaml.safe_load((tmp_path / "panda" / "avoiding.yaml").read_text()),
                  yaml.safe_load((PANDA_DIR / "avoiding.yaml").read_text()))
    for k in range(12):
        assert np.abs(_read_csv(tmp_path / "panda" / f"avoid_{k:02d}.csv")[1]
                      - _read_csv(PANDA_DIR / f"avoid_{k:02d}.csv")[1]).max() <= 1e-12
        assert _close(yaml.safe_load((tmp_path / "panda" / f"scene_{k:02d}.yaml").read_text()),
                      yaml.safe_load((PANDA_DIR / f"scene_{k:02d}.yaml").read_text()))


def _close(a, b, tol: float = 1e-12) -> bool:
    """Equal nested JSON/YAML values, numbers within ``tol``."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(a - b) <= tol
    return a == b
