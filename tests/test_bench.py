"""scripts/bench.py on tiny sizes: every item is present with the sizes it was asked for, its
derived ratios and rates are the ones its listed medians give, its counts add up; the banded
solve equals the dense solves; the pk baseline plans the same trajectories."""

import json
import statistics
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import tgo
from tgo.experiments.bench.suite import PkPathRobot, bench_banded, panda_problems

ROOT = Path(__file__).resolve().parents[1]
ITEMS = ("single_plan", "batched", "pk_ratio", "banded_solve", "block_banded_solve", "kernel_overhead", "convergence",
         "memory", "bookshelf", "evaluation", "compiled_plans", "broad_phase",
         "ur5_example", "panda_tuning")


def test_pk_path_robot_matches_tgo_kinematics():
    """The baseline is the same function computed the pk way: positions and Jᵀg agree to pk's
    float32-constant accuracy."""
    robot = tgo.Robot.builtin("panda")
    pk_robot = PkPathRobot(robot)
    q = robot.lower + (robot.upper - robot.lower) * torch.rand(20, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    a, b = robot.kinematic_state(q), pk_robot.kinematic_state(q)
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


def ratio(row, numerator, denominator):
    return row[numerator] / row[denominator]


def assert_ratios(row, ratios):
    """Every derived ratio of ``row`` is the quotient of the two entries it is listed with."""
    for name, (numerator, denominator) in ratios.items():
        assert row[name] == pytest.approx(ratio(row, numerator, denominator), rel=1e-12), name


def assert_banded_row(row, n, B, columns):
    """A ``banded_solve`` row: the sizes it was asked for, speed-ups that are the ratios of the
    listed medians, and banded solves that equal the dense ones."""
    assert (row["N"], row["B"], row["columns"]) == (n, B, columns)
    assert_ratios(row, {"speedup_solve_vs_linalg_solve": ("dense_linalg_solve_ms", "banded_solve_ms"),
                        "speedup_solve_vs_dense_cholesky": ("dense_cholesky_ms", "banded_solve_ms")})
    both = row["banded_factor_ms"] + row["banded_solve_ms"]
    assert row["speedup_factor_and_solve_vs_linalg_solve"] == pytest.approx(row["dense_linalg_solve_ms"] / both, rel=1e-12)
    assert row["max_rel_diff_vs_linalg_solve"] < 1e-10 and row["max_rel_diff_vs_dense_cholesky"] < 1e-10
    assert row["banded_rel_residual"] < 1e-10


def assert_plan_timing(row, B, N):
    """A plan-timing row: its sizes, and the per-iteration time and throughput computed from
    the listed median and iterations."""
    assert (row["B"], row["N"]) == (B, N)
    iterations = row["iterations"]
    assert row["min_ms"] <= row["median_ms"]
    assert row["ms_per_iteration"] == pytest.approx(row["median_ms"] / iterations, rel=1e-12)
    assert row["waypoint_iters_per_s"] == pytest.approx(B * N * iterations / (row["median_ms"] / 1e3), rel=1e-12)
    assert 0.0 <= row["collision_free_fraction"] <= 1.0


def test_banded_item_agrees_with_dense():
    assert_banded_row(bench_banded(64, 4, 7, 1, torch.float64, "cpu"), 64, 4, 7)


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
    assert "peer" not in data
    N = data["settings"]["waypoints"]
    assert_plan_timing(data["single_plan"], 1, N)
    assert data["single_plan"]["iterations"] == 3
    assert set(data["batched"]) == {"B1", "B2"}
    for B in (1, 2):
        assert_plan_timing(data["batched"][f"B{B}"], B, N)
    pk = data["pk_ratio"]
    assert pk["B"] == 2
    assert_ratios(pk, {"plan_speedup": ("pk_median_ms", "tgo_median_ms"), "kernel_speedup": ("kernel_pk_ms", "kernel_tgo_ms")})
    ko = data["kernel_overhead"]
    assert ko["B"] == 2 and ko["kernel_ms"] == pk["kernel_tgo_ms"]
    assert ko["fine_samples"] == 2 * ((N - 1) * data["settings"]["subsamples"] + 1)
    assert_ratios(ko, {"overhead": ("iteration_ms", "kernel_ms")})
    assert ko["overhead_per_evaluation"] == pytest.approx(ko["overhead"] / max(ko["evaluations_per_iteration"], 1.0), rel=1e-12)
    assert_banded_row(data["banded_solve"], 32, 4, 7)
    for key, row in data["block_banded_solve"].items():
        assert key == f"B{row['B']}" and row["all_spd"]
        assert_ratios(row, {"speedup_vs_dense_cholesky": ("dense_cholesky_ms", "block_factor_solve_ms"),
                            "speedup_vs_linalg_solve": ("dense_linalg_solve_ms", "block_factor_solve_ms")})
    mem = data["memory"]["largest_batch"]
    assert mem["B"] == 2 and mem["before_plan_mb"] <= mem["peak_rss_mb"]
    for row in data["broad_phase"].values():
        assert_ratios(row, {"grid_over_plain": ("grid_ms", "plain_ms")})
    floor = data["broad_phase"]["table"]
    assert floor["grid_used"] and floor["grid_cost"] == pytest.approx(floor["plain_cost"], rel=1e-12)
    assert not data["broad_phase"]["cli_clouds"]["grid_used"]  # too compact for the grid to save work
    ur5 = data["ur5_example"]
    assert ur5["status"] == "converged" and ur5["collision_free"] and ur5["min_clearance_m"] > 0
    assert ur5["plan_time_median_s"] == statistics.median(ur5["plan_time_s"])
    conv = data["convergence"]
    assert set(conv) == {"planar_early_tgo", "planar_early_chomp", "planar_late_tgo", "planar_late_chomp"}
    for row in conv.values():
        assert row["lm"]["status_counts"] == {"converged": row["B"]} and row["covariant"]["budget_iterations"] == 30
        assert sum(row["covariant"]["status_counts"].values()) == row["B"]
        assert row["covariant"]["iterations_max"] <= 30
        assert row["speedup"] == pytest.approx(row["covariant"]["time_s"] / row["lm"]["time_s"], rel=1e-12)
        assert row["final_cost_ratio_covariant_over_lm"] == pytest.approx(
            row["covariant"]["final_cost_sum"] / row["lm"]["final_cost_sum"], rel=1e-12)
    ev = data["evaluation"]
    assert set(ev) == {"planar_B1_N60", "planar_B16_N60"}
    for row in ev.values():
        assert row["max_rel_diff"] < 1e-12 and row["order"] == 2  # compiled equals eager
        assert (row["N"], row["dof"]) == (60, 3)
        assert_ratios(row, {"compiled_over_eager": ("compiled_ms", "eager_ms"), "eager_over_kernel": ("eager_ms", "kernel_ms"),
                            "compiled_over_kernel": ("compiled_ms", "kernel_ms"), "eager_over_stream": ("eager_ms", "stream_ms"),
                            "compiled_over_stream": ("compiled_ms", "stream_ms")})
    plans = data["compiled_plans"]["planar_B1_N60"]
    assert plans["eager"]["status_counts"] == plans["compiled"]["status_counts"]
    assert sum(plans["eager"]["status_counts"].values()) == plans["B"] == 1
    assert plans["eager"]["iterations_sum"] == plans["compiled"]["iterations_sum"]
    assert plans["speedup"] == pytest.approx(plans["eager"]["time_s"] / plans["compiled"]["time_s"], rel=1e-12)
    for label in ("eager", "compiled"):
        run = plans[label]
        assert run["waypoint_iters_per_s"] == pytest.approx(run["iterations_sum"] * plans["N"] / run["time_s"], rel=1e-12)
    tune = data["panda_tuning"]  # one generation of four candidates: that the item runs and its ratios are its own
    assert (tune["generations"], tune["evaluations"]) == (1, 4) and isinstance(tune["on_bound"], list)
    assert_ratios(tune, {"ratio_train": ("train_L", "train_L_default"), "ratio_heldout": ("heldout_L", "heldout_L_default")})
    assert set(tune["tuned"]) == {"smooth", "obs", "demo", "man", "min_margin", "margin_scale"}
    assert tune["tuning_time_s"] < tune["total_time_s"] <= tune["command_wall_s"]
    shelf = {k: v for k, v in data["bookshelf"].items() if k != "settings"}
    assert shelf
    for row in shelf.values():
        assert row["of"] == len(row["problems"]) == 5
        assert row["solved"] == sum(p["success"] for p in row["problems"]) >= row["solved_under_1s"]
        assert row["median_s"] == statistics.median(p["time_s"] for p in row["problems"])


def test_bench_runs_standalone_items_by_themselves(tmp_path):
    out = tmp_path / "bench.json"
    args = [sys.executable, str(ROOT / "scripts" / "bench.py"), "only=[banded_solve]", "threads=1", f"out={out}",
            f"hydra.run.dir={tmp_path / 'run'}", "repeats=1", "banded_batch=4", "banded_n=32"]
    proc = subprocess.run(args, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out.read_text())
    assert set(data) == {"settings", "banded_solve", "total_s"}
    assert_banded_row(data["banded_solve"], 32, 4, 7)  # B = banded_batch, 7 columns: the Panda's joints
