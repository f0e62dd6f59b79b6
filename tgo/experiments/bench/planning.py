"""Benchmarks of whole plans: time to convergence of the LM and the covariant step, compiled
against eager plans, PyRoki beside tgo, the README's UR5 example and the MotionBenchMaker
bookshelf problems.

Example::

    import torch
    from tgo.experiments.bench.planning import bench_convergence
    from tgo.experiments.bench.problems import convergence_cases
    cases = convergence_cases(["planar_early"], torch.float64, "cpu")
    rows = bench_convergence(cases, ["tgo"], covariant_iterations=50, repeats=1, device="cpu")
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import statistics
import time
from pathlib import Path

import torch

from tgo.scene.clearance import configuration_clearance
from tgo.optim.planner import Planner
from tgo.optim.planner_config import PlannerConfig, Weights
from tgo.robot.robot import Robot
from tgo.experiments.bench.problems import plain_config
from tgo.experiments.bench.timing import sync, timed_plan

__all__ = ["bench_convergence", "bench_compiled_plans", "bench_peer", "bench_ur5_example", "bookshelf"]


def bench_convergence(cases: dict, methods, covariant_iterations: int, repeats: int, device) -> dict:
    """Time to a converged plan: the LM step against the paper's covariant step (eq. 30) on the
    same problems, with the same cost, settings and stopping criterion. For each case and
    method: median wall time of the LM plan over ``repeats``, one covariant plan with a budget
    of ``covariant_iterations``, their statuses, iterations, evaluations and final costs, the
    speed-up (covariant time / LM time), the final-cost ratio, and the time the covariant step
    took to come within 1 % of the LM plan's final cost (None if it never did)."""
    from tgo.experiments.config import planner_config

    results: dict = {}
    for name, (cfg, robot, guide, scene, init) in cases.items():
        for method in methods:
            base = planner_config(cfg, method)
            row = {"B": int(init.shape[0]), "N": int(init.shape[1]), "dof": int(init.shape[2])}
            lm_times = []
            for _ in range(repeats):
                lm, _, wall = timed_plan(Planner(robot, dataclasses.replace(base, step="lm")), init, scene, guide, device)
                lm_times.append(wall)
            cov, stamps, cov_wall = timed_plan(Planner(robot, dataclasses.replace(base, step="covariant", iterations=covariant_iterations)),
                                                init, scene, guide, device)
            c_lm, c_cov = lm.cost[:, -1].double(), cov.cost.double()  # (B,), (B, T+1)
            within = (c_cov.sum(0) <= 1.01 * c_lm.sum()).nonzero()  # the batch's total cost, pass by pass
            reach = float(stamps[int(within[0])]) if within.numel() else None
            for step, r, t in (("lm", lm, statistics.median(lm_times)), ("covariant", cov, cov_wall)):
                names = r.status_names
                row[step] = {
                    "time_s": t, "status_counts": {s: names.count(s) for s in sorted(set(names))},
                    "iterations_median": float(r.iterations.double().median()), "iterations_max": int(r.iterations.max()),
                    "evaluations_median": float(r.evaluations.double().median()),
                    "final_cost_sum": float(r.cost[:, -1].double().sum()),
                    "collision_free_fraction": float(r.collision_free.double().mean()),
                }
            row["lm"]["repeats"] = repeats
            row["covariant"]["budget_iterations"] = covariant_iterations
            row["speedup"] = cov_wall / row["lm"]["time_s"]
            row["final_cost_ratio_covariant_over_lm"] = row["covariant"]["final_cost_sum"] / row["lm"]["final_cost_sum"]
            row["covariant_time_to_within_1pct_of_lm_s"] = reach
            row["speedup_to_within_1pct"] = None if reach is None else reach / row["lm"]["time_s"]
            results[f"{name}_{method}"] = row
    return results


def bench_compiled_plans(cases: dict, repeats: int, device) -> dict:
    """Whole LM plans, eager against ``compile: true`` (after a first, compiling plan), with
    the same statuses and iterations: waypoint-iterations/s of both, and the ratio of the
    batched compiled throughput to the eager B = 1 plan's."""
    results: dict = {}
    for name, (planner, init, scene, guide) in cases.items():
        comp = Planner(planner.robot, dataclasses.replace(planner.config, compile=True))
        t = time.perf_counter()
        comp.plan(init, scene, guide)
        first = time.perf_counter() - t
        row = {"B": int(init.shape[0]), "N": int(init.shape[1]), "first_compiled_plan_s": first}
        for label, p in (("eager", planner), ("compiled", comp)):
            times, res = [], None
            for _ in range(repeats if init.shape[0] <= 64 else 1):
                sync(device)
                t = time.perf_counter()
                res = p.plan(init, scene, guide)
                sync(device)
                times.append(time.perf_counter() - t)
            wall = statistics.median(times)
            its = float(res.iterations.double().sum())
            evals = float(res.evaluations.double().sum())
            row[label] = {"time_s": wall, "iterations_sum": its, "evaluations_sum": evals,
                          "status_counts": {s: res.status_names.count(s) for s in sorted(set(res.status_names))},
                          "waypoint_iters_per_s": its * init.shape[1] / wall}
        row["speedup"] = row["eager"]["time_s"] / row["compiled"]["time_s"]
        results[name] = row
    return results


def bench_peer(convergence: dict, cases) -> dict:
    """PyRoki (Levenberg–Marquardt in JAX, :mod:`tgo.experiments.bench.peer`) on the planar Fig. 2
    scenes, in each of :data:`~tgo.experiments.bench.peer.PEER_VARIANTS` (``defaults``: as PyRoki's
    own trajectory example runs it), each in a process of its own with its JIT compile timed
    apart, beside tgo's and CHOMP's LM plans of the convergence item of the same run, all judged
    by tgo's dense check. Skipped (with the reason) where the ``peer`` extra is not installed."""
    from tgo.experiments.bench import peer

    if not peer.pyroki_available():
        return {"skipped": "PyRoki is not installed (pip install -e '.[peer]')"}
    out: dict = {}
    for case in cases:
        if case not in ("planar_early", "planar_late"):
            continue
        row = {f"pyroki_{v}": peer.plan_in_subprocess(case.split("_", 1)[1], v) for v in peer.PEER_VARIANTS}
        for method in ("tgo", "chomp"):
            lm = convergence.get(f"{case}_{method}", {}).get("lm")
            if lm:
                row[f"{method}_lm_time_s"] = lm["time_s"]
                for v in peer.PEER_VARIANTS:
                    row[f"{method}_over_pyroki_{v}_time"] = lm["time_s"] / row[f"pyroki_{v}"]["solve_s"]
        out[case] = row
    return out


def bench_ur5_example(repeats: int) -> dict:
    """The README's UR5 example through ``tgo plan`` with its defaults (the UR5 mesh URDF of
    example-robot-data, fitted spheres, five CSV demonstrations, a box point cloud, a YAML table
    and ball): ``plan_time_s`` from ``metrics.json`` per run (the optimizer alone), the median, and
    the plan's status, clearance and deviation from the demonstrations per third of the motion."""
    import io
    import tempfile

    from tgo import cli
    from tgo.core.package_data import data_path
    from tgo.robot.packages import find_example_robot_data

    data = data_path("ur5_example")
    urdf = find_example_robot_data() / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf"
    times, metrics = [], None
    for _ in range(max(1, repeats)):
        with tempfile.TemporaryDirectory(prefix="tgo-bench-ur5-") as tmp:
            argv = ["plan", "--robot", str(urdf), "--ee-link", "tool0", "--demos", *sorted(map(str, data.glob("demo_*.csv"))),
                    "--obstacles", str(data / "scene.yaml"), "--point-cloud", str(data / "box.ply"),
                    "--out", str(Path(tmp) / "run"), "--quiet"]
            with contextlib.redirect_stdout(io.StringIO()):
                code = cli.main(argv)
            if code != cli.EXIT_OK:
                return {"exit_code": code}
            metrics = json.loads((Path(tmp) / "run" / "metrics.json").read_text())
            times.append(metrics["plan_time_s"])
    return {"plan_time_s": times, "plan_time_median_s": statistics.median(times), "status": metrics["status"],
            "iterations": metrics["iterations"], "collision_free": metrics["collision_free"],
            "min_clearance_m": metrics["min_clearance_m"], "body_spheres": metrics["robot"]["body_spheres"],
            "ee_deviation_from_mean_m": metrics["ee_deviation_from_mean_m"]}


def bench_panda_tuning(quick: bool = False) -> dict:
    """The README's ``tgo tune`` example on the Panda (``tgo/data/panda_tuning``: avoiding
    demonstrations of an independent demonstrator, twelve training and twelve held-out scenes)
    through the command as the README gives it, once: the tuning's wall time, the whole command's, and L of
    the tuned and of ``tgo plan``'s default settings on both splits. ``quick`` runs one generation of four
    candidates without widening, which only shows that the item runs."""
    import io
    import tempfile

    from tgo import cli
    from tgo.core.package_data import data_path

    folder = data_path("panda_tuning")
    with tempfile.TemporaryDirectory(prefix="tgo-bench-tune-") as tmp:
        argv = ["tune", "--robot", "panda", "--demos", str(data_path("panda_demos.npz")), "--smooth", "3", "--waypoints", "32",
                "--config", str(folder / "planner.yaml"), "--avoiding", str(folder / "avoiding.yaml"),
                "--out", str(Path(tmp) / "run"), "--quiet"]
        argv += ["--generations", "1", "--popsize", "4", "--widen", "0"] if quick else []
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            code = cli.main(argv)
        wall = time.perf_counter() - t0
        if code != cli.EXIT_OK:
            return {"exit_code": code}
        m = json.loads((Path(tmp) / "run" / "metrics.json").read_text())
    keys = ("train_L", "train_L_default", "heldout_L", "heldout_L_default", "ratio_train", "ratio_heldout", "tuned",
            "on_bound", "evaluations", "generations", "tuning_time_s", "total_time_s")
    return {**{k: m[k] for k in keys}, "command_wall_s": wall, "torch_threads": torch.get_num_threads(),
            "verdicts": {n: v["verdict"] for n, v in m["sensitivity"].items() if isinstance(v, dict)}}


def bookshelf(cfg, robot: Robot, dtype, device, quick: bool) -> dict:
    """Success and time per MotionBenchMaker problem: CHOMP (there are no demonstrations to guide
    tgo), from a straight line, with one seed (a plain plan) and with ``seeds`` seeds planned anytime
    (feasibility checked every ``check_every`` iterations). ``goal_first`` plans to
    ``goal_ik[0]``, ``goal_clearest`` to the goal_ik with the largest body-sphere clearance."""
    from tgo.scene.motionbenchmaker import clamp_to_limits, clearest_goal, load_motionbenchmaker, without_immobile_spheres
    from tgo.core.trajectory import straight_line
    from tgo.optim.multistart import plan_multistart

    robot = without_immobile_spheres(robot)  # spheres on joint 1's axis sit inside the robot stand
    path = Path(cfg.bookshelf) if cfg.bookshelf else None
    if path is None:
        from tgo.core.package_data import data_path

        path = data_path("motionbenchmaker/bookshelf_small_panda.yaml")
    problems = load_motionbenchmaker(path)
    bs = cfg.bookshelf_planner
    results: dict = {"settings": {**plain_config(bs), "body_spheres": robot.num_body_spheres, "file": str(path)}}
    goals = {}
    for prob in problems:
        i, clearance = clearest_goal(prob, robot)
        g0 = prob.goal_ik[:1].to(robot.lower)
        first = float(configuration_clearance(robot, prob.scene.to(dtype=g0.dtype), g0[None]).min())
        goals[prob.name] = {"first": (0, first), "clearest": (i, clearance)}
    for method in ("chomp",):  # no demonstrations for these problems, so no tgo
        iterations = int(cfg.quick_bookshelf_iterations if quick else bs.iterations)
        pcfg = PlannerConfig(method=method, step=bs.step, weights=Weights(*bs.weights), iterations=iterations,
                             step_size=bs.step_size, max_backtracks=bs.max_backtracks, subsamples=bs.subsamples,
                             tolerance=bs.tolerance, gradient=bs.gradient)
        planner = Planner(robot, pcfg)
        for goal in (("clearest",) if quick else ("first", "clearest")):
            for seeds in (1, int(bs.seeds)):
                rows = []
                for prob in problems:
                    gi, clearance = goals[prob.name][goal]
                    goal_q = clamp_to_limits(prob.goal_ik[gi], robot)
                    init = straight_line(prob.start, goal_q, bs.waypoints).to(dtype=dtype, device=device)
                    scene = prob.scene.to(dtype=dtype, device=device)
                    t = time.perf_counter()
                    if seeds == 1:
                        r = planner.plan(init, scene)
                        ok, iters = bool((r.collision_free & r.within_limits).item()), int(r.iterations.item())
                    else:
                        gen = torch.Generator().manual_seed(1)
                        m = plan_multistart(planner, init, scene, seeds=seeds, scale=bs.seed_scale, generator=gen,
                                            check_every=bs.check_every)
                        ok, iters = bool(m.feasible.item()), m.iterations_run
                    sync(device)
                    rows.append({"problem": prob.name, "goal_index": gi, "goal_clearance_m": clearance, "success": ok,
                                 "time_s": time.perf_counter() - t, "iterations": iters})
                results[f"{method}_goal_{goal}_seeds{seeds}"] = {
                    "solved": sum(r["success"] for r in rows), "of": len(rows),
                    "solved_under_1s": sum(r["success"] and r["time_s"] < 1.0 for r in rows),
                    "median_s": statistics.median(r["time_s"] for r in rows), "problems": rows,
                }
    return results
