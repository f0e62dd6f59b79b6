"""Benchmarks of one cost evaluation of the optimizer's loop: eager against compiled, against
the bare kinematics kernel and a streaming floor, and the broad phase against the plain search.

Example::

    import torch
    from tgo.experiments.bench.evaluation import bench_evaluation
    from tgo.experiments.bench.problems import evaluation_cases
    cases = evaluation_cases([{"robot": "panda", "B": 1, "N": 32}], torch.float64, "cpu")
    rows = bench_evaluation(cases, order=2, repeats=3, device="cpu")
"""

from __future__ import annotations

import contextlib
import statistics
import time
import torch

from tgo.core.package_data import data_path
from tgo.optim.planner import Planner
from tgo.optim.planner_config import PlannerConfig
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.core.trajectory import upsample
from tgo.experiments.bench.problems import panda_problems
from tgo.experiments.bench.timing import kernel_call, sync, timeit

__all__ = ["bench_evaluation", "bench_broad_phase"]


def bench_evaluation(cases: dict, order: int, repeats: int, device) -> dict:
    """One cost evaluation of the optimizer's loop (cost, gradient and, for order 2, the LM
    curvature), eager and compiled (``compile: true``: one graph), against two floors on the
    same data: the bare kernel (one FK pass and one Jᵀg over the fine samples) and a bare
    streaming pass (one read and one write of a tensor as large as the fine body spheres'
    positions and gradients together). The compiled evaluation is shared by all cases, so the
    first case pays the compile, and a later one only where dynamo recompiles (a change from
    B = 1 to a batch, another robot); ``first_call_s`` is each case's first compiled call."""
    from tgo.optim.cost_term import TrajectoryKinematics
    from tgo.optim.evaluation import compiled_evaluation

    results: dict = {}
    for name, (planner, init, scene, guide) in cases.items():
        fn = compiled_evaluation(Planner.evaluate, planner.compile_key(), planner.robot, device)
        if fn is None:
            results[name] = {"skipped": "compiling failed on this device (see the warning)"}
            continue
        B = init.shape[0]
        lam = planner.term_weights(None, B, init)
        terms = planner.build_terms(scene, guide, init, lam)
        S = planner.config.subsamples

        def eager():
            out = planner.evaluate(init, terms, lam, order)
            sync(device)
            return out

        def compiled():
            out = fn(planner, init, terms, lam, order)
            sync(device)
            return out

        fine = TrajectoryKinematics.compute(planner.robot, init, S).state
        points = fine.positions
        src = torch.ones(2 * points.numel(), dtype=init.dtype, device=init.device)
        dst = torch.empty_like(src)

        def stream():
            torch.add(src, 1.0, out=dst)
            sync(device)

        q_fine = upsample(init, S)
        reps = repeats if B <= 64 else max(3, repeats // 3)
        row = {"B": int(B), "N": int(init.shape[1]), "dof": int(init.shape[2]), "subsamples": int(S),
               "fine_points": int(points.shape[1] * points.shape[2]), "order": order}
        row["eager_ms"] = 1e3 * statistics.median(timeit(eager, reps))
        t = time.perf_counter()
        got = compiled()
        row["first_call_s"] = time.perf_counter() - t
        ref = eager()
        row["max_rel_diff"] = max(float((a - b).abs().max() / b.abs().max().clamp_min(1e-300))
                                  for a, b in zip(got, ref) if b is not None)
        row["compiled_ms"] = 1e3 * statistics.median(timeit(compiled, reps))
        row["kernel_ms"] = 1e3 * statistics.median(timeit(kernel_call(planner.robot, q_fine), reps))
        row["stream_ms"] = 1e3 * statistics.median(timeit(stream, reps))
        row["stream_mb"] = 2 * src.numel() * src.element_size() / 2**20
        row["compiled_over_eager"] = row["compiled_ms"] / row["eager_ms"]
        row["eager_over_kernel"] = row["eager_ms"] / row["kernel_ms"]
        row["compiled_over_kernel"] = row["compiled_ms"] / row["kernel_ms"]
        row["eager_over_stream"] = row["eager_ms"] / row["stream_ms"]
        row["compiled_over_stream"] = row["compiled_ms"] / row["stream_ms"]
        results[name] = row
    return results


def bench_broad_phase(spec, repeats: int, dtype, device) -> dict:
    """One order-2 evaluation of a Panda CHOMP problem (B = 1) against large point clouds, with
    the scene's plain search (every body sphere against every obstacle sphere) and with the grid
    of :mod:`tgo.scene.broadphase`: a floor scan around the robot (``table`` m, voxel ``voxel``), and the CLI
    example's two clouds (can and box), where the grid declines (too compact to save work)."""
    from tgo.scene import broadphase
    from tgo.scene.pointcloud import load_point_cloud

    robot = Robot.builtin("panda")
    init, _ = panda_problems(robot, 1, int(spec.waypoints), 0, dtype=dtype, device=device)
    planner = Planner(robot, PlannerConfig(method="chomp", weights=[1.0, 1000.0, 0.0, 0.0], subsamples=int(spec.subsamples)))
    lam = planner.term_weights(None, 1, init)
    (lx, ly), v = spec.table, float(spec.voxel)
    grid = torch.stack(torch.meshgrid(torch.arange(-lx / 2, lx / 2, v), torch.arange(-ly / 2, ly / 2, v), indexing="ij"), -1).reshape(-1, 2)
    table = torch.cat([grid, torch.zeros(len(grid), 1)], 1).to(dtype)
    data = data_path("")
    clouds = [torch.as_tensor(load_point_cloud(data / f), dtype=dtype) for f in spec.clouds]
    scenes = {"table": Scene.from_points(table, v), "cli_clouds": Scene.from_points(torch.cat(clouds), 0.02)}
    out = {}
    for name, scene in scenes.items():
        scene = scene.to(device=device, dtype=dtype)
        row = {"obstacle_spheres": int(scene.primitives["sphere"]["valid"].shape[1])}
        for mode in ("plain", "grid"):
            with contextlib.nullcontext() if mode == "grid" else broadphase.plain_search():
                terms = planner.build_terms(scene, None, init, lam)
            sph = terms[1].scene.primitives["sphere"]
            if mode == "grid":
                row["grid_used"] = "cell_slots" in sph
                row["cell_capacity"] = int(sph["cell_slots"].shape[1]) if row["grid_used"] else None
            value = planner.evaluate(init, terms, lam, 2)
            row[f"{mode}_cost"] = float(value[0].sum())
            row[f"{mode}_ms"] = 1e3 * statistics.median(timeit(lambda: (planner.evaluate(init, terms, lam, 2), sync(device)), repeats))
        row["grid_over_plain"] = row["grid_ms"] / row["plain_ms"]
        out[name] = row
    return out
