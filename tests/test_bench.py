"""scripts/bench.py on tiny sizes: every item is present, with finite numbers and units in the
keys; the banded solve equals the dense solves; the pk baseline plans the same trajectories."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import tgo
from tgo.experiments.bench import PkPathRobot, bench_banded, panda_problems

ROOT = Path(__file__).resolve().parents[1]
ITEMS = ("single_plan", "batched", "pk_ratio", "banded_solve", "block_banded_solve", "kernel_overhead", "convergence",
         "memory", "bookshelf", "evaluation", "compiled_plans", "broad_phase",
         "ur5_example")


def test_pk_path_robot_matches_tgo_kinematics():
    """The baseline is the same function computed the pk way: positions and Jᵀg agree to pk's
    float32-constant accuracy."""
    robot = tgo.Robot.builtin("panda")
    pk_robot = PkPathRobot(robot)
    q = robot.lower + (robot.upper - robot.lower) * torch.rand(20, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    a, b = robot.kinematics(q), pk_robot.kinematics(q)
    assert (a.positions - b.positions).abs().max() < 1e-6
    g = torch.randn(a.positions.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    va, vb = a.vjp(g), b.vjp(g)
    assert ((va - vb).norm() / va.norm()) < 1e-6


def test_pk_path_plan_equals_tgo_plan():
    robot = tgo.Robot.builtin("panda")
    init, scene = panda_problems(robot, 2, 12, 5)
    cfg = tgo.PlannerConfig(method="chomp", iterations=5, step_size=1e-3, max_backtracks=20, subsamples=1, gradient="exact")
    a = tgo.Planner(robot, cfg).plan(init, scene)
    b = tgo.Planner(PkPathRobot(robot), cfg).plan(init, scene)
    assert (a.trajectory - b.trajectory).abs().max() < 1e-5


def test_banded_item_agrees_with_dense():
    r = bench_banded(64, 4, 7, 1, torch.float64, "cpu")
    assert r["max_rel_diff_vs_linalg_solve"] < 1e-10 and r["max_rel_diff_vs_dense_cholesky"] < 1e-10
    assert r["banded_rel_residual"] < 1e-10
    assert all(v > 0 for k, v in r.items() if k.endswith("_ms"))


@pytest.mark.slow
def test_bench_script_writes_every_item(tmp_path):
    out = tmp_path / "bench.json"
    args = [sys.executable, str(ROOT / "scripts" / "bench.py"), "quick=true", "threads=1", f"out={out}",
            f"hydra.run.dir={tmp_path / 'run'}", "quick_batch_sizes=[1,2]", "quick_pk_batch=2", "iterations=3",
            "quick_repeats=1", "batched_iterations=3", "quick_banded_batch=4", "banded_n=32", "quick_bookshelf_iterations=3",
            "bookshelf_planner.seeds=2", "convergence.quick_covariant_iterations=30", "convergence.repeats=1",
            "peer=false", "broad_phase.waypoints=16"]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    for item in ITEMS:
        assert item in data, item
    assert data["single_plan"]["median_ms"] > 0 and data["single_plan"]["iterations"] == 3
    assert set(data["batched"]) == {"B1", "B2"}
    assert all(v["waypoint_iters_per_s"] > 0 for v in data["batched"].values())
    assert data["pk_ratio"]["plan_speedup"] > 0 and data["kernel_overhead"]["overhead"] > 0
    assert data["memory"]["largest_batch"]["peak_rss_mb"] > 0
    floor = data["broad_phase"]["table"]
    assert floor["grid_used"] and floor["grid_cost"] == pytest.approx(floor["plain_cost"], rel=1e-12)
    assert not data["broad_phase"]["cli_clouds"]["grid_used"]  # too compact for the grid to save work
    ur5 = data["ur5_example"]
    assert ur5["status"] == "converged" and ur5["collision_free"] and ur5["plan_time_median_s"] > 0
    conv = data["convergence"]
    assert set(conv) == {"planar_early_tgo", "planar_early_chomp", "planar_late_tgo", "planar_late_chomp"}
    for row in conv.values():
        assert row["lm"]["status_counts"] == {"converged": 1} and row["covariant"]["budget_iterations"] == 30
        assert row["speedup"] > 0 and row["final_cost_ratio_covariant_over_lm"] > 0
    ev = data["evaluation"]
    assert set(ev) == {"planar_B1_N60", "planar_B16_N60"}
    for row in ev.values():
        assert row["max_rel_diff"] < 1e-12 and row["order"] == 2  # compiled equals eager
    plans = data["compiled_plans"]["planar_B1_N60"]
    assert plans["eager"]["status_counts"] == plans["compiled"]["status_counts"]
    assert plans["eager"]["iterations_sum"] == plans["compiled"]["iterations_sum"]
    assert "peer" not in data
    shelf = {k: v for k, v in data["bookshelf"].items() if k != "settings"}
    assert shelf and all(v["of"] == 5 for v in shelf.values())


def test_bench_runs_standalone_items_by_themselves(tmp_path):
    out = tmp_path / "bench.json"
    args = [sys.executable, str(ROOT / "scripts" / "bench.py"), "only=[banded_solve]", "threads=1", f"out={out}",
            f"hydra.run.dir={tmp_path / 'run'}", "repeats=1", "banded_batch=4", "banded_n=32"]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert set(data) == {"settings", "banded_solve", "total_s"}
    assert data["banded_solve"]["max_rel_diff_vs_linalg_solve"] < 1e-10
