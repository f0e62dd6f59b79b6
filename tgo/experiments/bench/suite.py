"""The speed benchmarks behind ``scripts/bench.py``.

Every item is measured in one process and one run, and :func:`run` returns one JSON-able dict
with a key per item (units in the key names):

* ``single_plan``: one Panda plan (N waypoints, a fixed number of iterations of the step
  ``step``, all body spheres, ``obstacles`` obstacle spheres): median wall time over ``repeats``;
* ``batched``: the same plan for B problems at once (each with its own obstacles), for every B
  in ``batch_sizes``: waypoint-iterations per second;
* ``pk_ratio``: the same batched plan (B = ``pk_batch``) on the plain pytorch-kinematics path
  (:class:`PkPathRobot`: pk's FK, and pk's ``SerialChain.jacobian`` per body link, which
  recomputes FK, with Jᵀg formed from the materialized per-point Jacobians), as a time ratio;
  also the bare kernel ratio (FK + Jᵀg);
* ``banded_solve``: the planner's banded Cholesky (factor + solve) against a dense solve of the
  same metric, at N = ``banded_n`` and B = ``banded_batch``, with the largest relative difference;
* ``block_banded_solve``: the block-banded Cholesky (block cyclic reduction, factor + solve) of
  normal equations shaped like a second-order step's (``block_banded_n`` waypoints of
  ``block_banded_dof`` joints, block tridiagonal) against dense solves, for every B in
  ``block_banded_batch_sizes``;
* ``kernel_overhead``: the bare kinematics kernel (one FK pass and one Jᵀg over the same
  fine samples) against the time of one planner iteration, for B = ``pk_batch``;
* ``memory``: peak RSS of a fresh process that plans the largest batch, and of this process;
* ``convergence``: time to a converged plan, the LM step against the covariant step on the
  experiments' own problems (:func:`bench_convergence`);
* ``bookshelf``: the MotionBenchMaker bookshelf problems (see :mod:`tgo.scene.motionbenchmaker`).

Timings use ``torch.set_num_threads(threads)``; a quick mode shrinks repeats and sizes.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from typing import Callable

import torch

from tgo.robot.robot import Robot
from tgo.experiments.bench.evaluation import bench_broad_phase, bench_evaluation
from tgo.experiments.bench.pk_path import PkPathRobot
from tgo.experiments.bench.robots import bench_urdf_info
from tgo.experiments.bench.planning import (bench_compiled_plans, bench_convergence, bench_panda_tuning, bench_peer, bench_ur5_example,
                             bookshelf)
from tgo.experiments.bench.problems import bench_planner, convergence_cases, evaluation_cases, panda_problems, plain_config
from tgo.experiments.bench.solvers import bench_banded, bench_block_banded
from tgo.experiments.bench.timing import evaluations_per_iteration, kernel_call, peak_rss_mb, plan_timing, timeit

__all__ = ["PkPathRobot", "panda_problems", "bench_banded", "timeit", "memory_subprocess", "run", "summary"]


def memory_subprocess(B: int, cfg) -> dict:
    """Peak RSS of a fresh interpreter that plans B Panda problems once."""
    code = (
        "import json,torch,sys\n"
        "from omegaconf import OmegaConf\n"
        "from tgo.experiments.bench.problems import bench_planner, panda_problems\n"
        "from tgo.experiments.bench.timing import peak_rss_mb\n"
        f"cfg=OmegaConf.create(json.loads({json.dumps(json.dumps(plain_config(cfg)))}))\n"
        f"torch.set_num_threads({int(cfg.threads)})\n"
        "import tgo\n"
        "robot=tgo.Robot.builtin('panda')\n"
        f"init,scene=panda_problems(robot,{B},cfg.waypoints,cfg.obstacles,dtype=getattr(torch,cfg.dtype),device=cfg.device)\n"
        "base=peak_rss_mb()\n"
        "bench_planner(cfg,robot,cfg.batched_iterations).plan(init,scene)\n"
        "print(json.dumps({'before_plan_mb':base,'peak_rss_mb':peak_rss_mb()}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        return {"B": B, "error": proc.stderr[-2000:]}
    return {"B": B, **json.loads(proc.stdout.strip().splitlines()[-1])}


def run(cfg, progress: Callable[[str], None] = print) -> dict:
    """All items of the benchmark for the composed config ``cfg`` (see ``conf/bench.yaml``)."""
    torch.set_num_threads(int(cfg.threads))
    dtype = getattr(torch, cfg.dtype)
    device = cfg.device
    quick = bool(cfg.quick)
    repeats = int(cfg.quick_repeats if quick else cfg.repeats)
    sizes = list(cfg.quick_batch_sizes if quick else cfg.batch_sizes)
    pk_batch = int(cfg.quick_pk_batch if quick else cfg.pk_batch)
    robot = Robot.builtin("panda")
    robot.compile_kinematics = bool(cfg.compile)
    planner = bench_planner(cfg, robot, trials=int(cfg.trials_per_round))
    out: dict = {"settings": {**plain_config(cfg), "torch": torch.__version__, "body_spheres": robot.num_body_spheres,
                              "device_name": torch.cuda.get_device_name() if torch.device(device).type == "cuda" else "cpu"}}
    t0 = time.perf_counter()
    only = list(cfg.get("only") or [])
    if only:  # the items that stand alone, by themselves (the others share problems and results)
        alone = {
            "banded_solve": lambda: bench_banded(int(cfg.banded_n), int(cfg.quick_banded_batch if quick else cfg.banded_batch),
                                                 robot.dof, repeats, dtype, device),
            "broad_phase": lambda: bench_broad_phase(cfg.broad_phase, repeats, dtype, device),
            "ur5_example": lambda: bench_ur5_example(max(1, repeats // 3)),
            "urdf_info": lambda: bench_urdf_info(max(1, repeats // 3)),
            "panda_tuning": lambda: bench_panda_tuning(quick),
            "peer": lambda: _peer_alone(cfg, dtype, device),
        }
        unknown = sorted(set(only) - set(alone))
        if unknown:
            raise ValueError(f"bench: only= takes some of {sorted(alone)}, got {unknown}")
        for item in only:
            progress(item)
            out[item] = alone[item]()
        out["total_s"] = time.perf_counter() - t0
        return out

    progress("single_plan")
    init, scene = panda_problems(robot, 1, cfg.waypoints, cfg.obstacles, dtype=dtype, device=device)
    out["single_plan"] = plan_timing(planner, init, scene, max(repeats, 3 if quick else 10), device)
    out["single_plan"]["trials_per_round"] = int(cfg.trials_per_round)
    if int(cfg.trials_per_round) != 1:  # the same plan with one line-search trial per call
        seq = plan_timing(bench_planner(cfg, robot, trials=1), init, scene, max(repeats, 3 if quick else 10), device)
        out["single_plan"]["one_trial_per_call_median_ms"] = seq["median_ms"]

    progress("batched")
    out["batched"] = {}
    batched = bench_planner(cfg, robot, cfg.batched_iterations)
    for B in sizes:
        init, scene = panda_problems(robot, B, cfg.waypoints, cfg.obstacles, seed=B, dtype=dtype, device=device)
        out["batched"][f"B{B}"] = plan_timing(batched, init, scene, repeats if B <= 64 else max(1, repeats // 3), device)

    progress("pk_ratio")
    init, scene = panda_problems(robot, pk_batch, cfg.waypoints, cfg.obstacles, seed=pk_batch, dtype=dtype, device=device)
    pk_robot = PkPathRobot(robot)
    ours = plan_timing(batched, init, scene, max(1, repeats // 2), device)
    theirs = plan_timing(bench_planner(cfg, pk_robot, cfg.batched_iterations), init, scene, max(1, repeats // 2), device)
    fine = init.repeat_interleave(cfg.subsamples, 1)[:, : (cfg.waypoints - 1) * cfg.subsamples + 1]
    k_ours = statistics.median(timeit(kernel_call(robot, fine), repeats))
    k_pk = statistics.median(timeit(kernel_call(pk_robot, fine), max(1, repeats // 2)))
    out["pk_ratio"] = {
        "B": pk_batch, "tgo_median_ms": ours["median_ms"], "pk_median_ms": theirs["median_ms"],
        "plan_speedup": theirs["median_ms"] / ours["median_ms"],
        "kernel_tgo_ms": 1e3 * k_ours, "kernel_pk_ms": 1e3 * k_pk, "kernel_speedup": k_pk / k_ours,
    }

    progress("kernel_overhead")
    evals = evaluations_per_iteration(batched, init, scene)
    out["kernel_overhead"] = {
        "B": pk_batch, "fine_samples": int(fine.shape[0] * fine.shape[1]), "kernel_ms": 1e3 * k_ours,
        "iteration_ms": ours["ms_per_iteration"], "overhead": ours["ms_per_iteration"] / (1e3 * k_ours),
        "evaluations_per_iteration": evals,
        "overhead_per_evaluation": ours["ms_per_iteration"] / (1e3 * k_ours) / max(evals, 1.0),
    }

    progress("banded_solve")
    out["banded_solve"] = bench_banded(int(cfg.banded_n), int(cfg.quick_banded_batch if quick else cfg.banded_batch),
                                       robot.dof, repeats, dtype, device)

    progress("block_banded_solve")
    block_sizes = cfg.quick_block_banded_batch_sizes if quick else cfg.block_banded_batch_sizes
    out["block_banded_solve"] = bench_block_banded(int(cfg.block_banded_n), int(cfg.block_banded_dof),
                                                   [int(B) for B in block_sizes], repeats, dtype, device)

    progress("evaluation")
    ev = cfg.evaluation
    ev_cases = evaluation_cases(list(ev.quick_cases if quick else ev.cases), dtype, device)
    out["evaluation"] = bench_evaluation(ev_cases, int(ev.order), repeats, device)
    plan_cases = {k: ev_cases[k] for k in (ev.quick_plan_cases if quick else ev.plan_cases)}
    out["compiled_plans"] = bench_compiled_plans(plan_cases, max(3, repeats // 3), device)
    single = [r for r in out["compiled_plans"].values() if r["B"] == 1]
    if single:
        base = single[0]["eager"]["waypoint_iters_per_s"]
        for r in out["compiled_plans"].values():
            r["compiled_over_eager_B1_throughput"] = r["compiled"]["waypoint_iters_per_s"] / base
            r["eager_over_eager_B1_throughput"] = r["eager"]["waypoint_iters_per_s"] / base

    progress("broad_phase")
    out["broad_phase"] = bench_broad_phase(cfg.broad_phase, repeats, dtype, device)

    progress("ur5_example")
    out["ur5_example"] = bench_ur5_example(max(1, repeats // 3))

    progress("urdf_info")
    out["urdf_info"] = bench_urdf_info(max(1, repeats // 3))

    progress("panda_tuning")
    out["panda_tuning"] = bench_panda_tuning(quick)

    progress("memory")
    big = max(sizes)
    # before the convergence item: a child's peak RSS starts from this process's (it is inherited at fork)
    out["memory"] = {"largest_batch": memory_subprocess(big, cfg), "this_process_peak_rss_mb": peak_rss_mb()}

    progress("convergence")
    conv = cfg.convergence
    cases = convergence_cases(list(conv.quick_cases if quick else conv.cases), dtype, device)
    out["convergence"] = bench_convergence(cases, list(conv.methods),
                                           int(conv.quick_covariant_iterations if quick else conv.covariant_iterations),
                                           int(conv.repeats), device)

    if cfg.peer:
        progress("peer")
        out["peer"] = bench_peer(out["convergence"], list(conv.quick_cases if quick else conv.cases))

    progress("bookshelf")
    out["bookshelf"] = bookshelf(cfg, robot, dtype, device, quick)
    out["total_s"] = time.perf_counter() - t0
    return out


def summary(result: dict) -> str:
    """A few lines with the headline numbers of a :func:`run` result."""
    lines = []
    u = result.get("ur5_example")
    if u and "plan_time_median_s" in u:
        lines.append(f"ur5 example: plan {u['plan_time_median_s']:.2f} s median of {len(u['plan_time_s'])}, {u['status']} "
                     f"in {u['iterations']} iterations, collision-free {u['collision_free']}")
    t = result.get("panda_tuning")
    if t and "tuning_time_s" in t:
        lines.append(f"panda tuning: {t['tuning_time_s']:.0f} s tuning ({t['command_wall_s']:.0f} s the command), held-out L "
                     f"{t['heldout_L']:.4g} against the default's {t['heldout_L_default']:.4g} (ratio {t['ratio_heldout']:.3f})")
    for name, r in (result.get("urdf_info") or {}).items():
        lines.append(f"tgo info {name}: {r['median_s']:.1f} s median, peak {r['peak_mb']:.0f} MB, exit {r['exit_code']}")
    lines += _row_lines(result, "broad_phase")
    if "single_plan" in result:
        sp = result["single_plan"]
        lines.append(f"single plan: {sp['median_ms']:.1f} ms median ({sp['ms_per_iteration']:.2f} ms/iteration, "
                     f"{sp.get('trials_per_round', 1)} line-search trials per call"
                     + (f"; {sp['one_trial_per_call_median_ms']:.1f} ms with 1)" if "one_trial_per_call_median_ms" in sp else ")"))
        lines += _row_lines(result, "batched")
        p = result["pk_ratio"]
        lines.append(f"vs pytorch-kinematics path at B={p['B']}: plan {p['plan_speedup']:.2f}x, kernel {p['kernel_speedup']:.2f}x")
        k = result["kernel_overhead"]
        lines.append(f"kernel overhead: {k['overhead']:.2f}x per iteration ({k['evaluations_per_iteration']:.2f} evaluations/iteration)")
    if "banded_solve" in result:
        b = result["banded_solve"]
        lines.append(f"banded solve: {b['speedup_solve_vs_linalg_solve']:.1f}x vs torch.linalg.solve "
                     f"({b['speedup_factor_and_solve_vs_linalg_solve']:.1f}x with the factorization), "
                     f"rel diff {b['max_rel_diff_vs_linalg_solve']:.1e}")
    for item in ("block_banded_solve", "convergence", "evaluation", "compiled_plans", "peer"):
        lines += _row_lines(result, item)
    if "memory" in result:
        m = result["memory"]["largest_batch"]
        lines.append(f"memory: B={m['B']} peak RSS {m.get('peak_rss_mb', float('nan')):.0f} MB")
    lines += _row_lines(result, "bookshelf")
    return "\n".join(lines)


def _broad_phase_row(k: str, v: dict) -> str:
    return (f"broad phase {k} ({v['obstacle_spheres']} spheres): plain {v['plain_ms']:.1f} ms, grid "
            f"{v['grid_ms']:.1f} ms ({v['grid_over_plain']:.2f}x, grid used: {v['grid_used']})")


def _batched_row(k: str, v: dict) -> str:
    return f"batched {k}: {v['waypoint_iters_per_s']:.0f} waypoint-iterations/s ({v['median_ms']:.0f} ms)"


def _block_banded_row(k: str, v: dict) -> str:
    return (f"block-banded solve {k}: {v['speedup_vs_dense_cholesky']:.1f}x vs dense Cholesky, "
            f"{v['speedup_vs_linalg_solve']:.1f}x vs torch.linalg.solve (factor + solve "
            f"{v['block_factor_solve_ms']:.2f} ms), rel diff {v['max_rel_diff_vs_linalg_solve']:.1e}")


def _convergence_row(k: str, v: dict) -> str:
    return (f"convergence {k}: lm {v['lm']['time_s']:.2f} s ({v['lm']['iterations_median']:.0f} it, "
            f"{v['lm']['status_counts']}), covariant {v['covariant']['time_s']:.2f} s "
            f"({v['covariant']['iterations_median']:.0f} it, {v['covariant']['status_counts']}): "
            f"{v['speedup']:.1f}x, cost ratio {v['final_cost_ratio_covariant_over_lm']:.5f}")


def _evaluation_row(k: str, v: dict) -> str:
    if "skipped" in v:
        return f"evaluation {k}: {v['skipped']}"
    return (f"evaluation {k}: eager {v['eager_ms']:.2f} ms, compiled {v['compiled_ms']:.2f} ms "
            f"({v['compiled_over_eager']:.2f}x; first call {v['first_call_s']:.1f} s), kernel {v['kernel_ms']:.2f} ms, "
            f"stream {v['stream_ms']:.3f} ms: compiled/kernel {v['compiled_over_kernel']:.1f}, "
            f"compiled/stream {v['compiled_over_stream']:.1f}")


def _compiled_plans_row(k: str, v: dict) -> str:
    return (f"compiled plan {k}: eager {v['eager']['time_s']:.3f} s, compiled {v['compiled']['time_s']:.3f} s "
            f"({v['speedup']:.2f}x; first {v['first_compiled_plan_s']:.1f} s), "
            f"{v['compiled']['waypoint_iters_per_s']:.0f} waypoint-iterations/s")


def _peer_alone(cfg, dtype, device) -> dict:
    """The peer item by itself: the convergence item's LM plans of the planar scenes, then PyRoki."""
    conv, planar = cfg.convergence, ["planar_early", "planar_late"]
    lm = bench_convergence(convergence_cases(planar, dtype, device), list(conv.methods),
                           int(conv.quick_covariant_iterations), int(conv.repeats), device)
    return {"convergence": lm, **bench_peer(lm, planar)}


def _peer_row(k: str, v) -> str:
    if not isinstance(v, dict):
        return f"peer: {v}"
    if k == "convergence":  # only=[peer]: the LM plans it compares with
        return "peer: " + ", ".join(f"{c} {r['lm']['time_s']:.3f} s" for c, r in v.items())
    parts = [f"{name[len('pyroki_'):]} {r['iterations']} it {r['solve_s']:.3f} s (compile {r['compile_s']:.1f} s, "
             f"{'free' if r['collision_free'] else 'COLLIDES'}), tgo/PyRoki {v.get('tgo_over_' + name + '_time', float('nan')):.3f}"
             for name, r in v.items() if name.startswith("pyroki_")]
    return f"peer {k}: PyRoki " + "; ".join(parts)


def _bookshelf_row(k: str, v: dict) -> str:
    return f"bookshelf {k}: {v['solved']}/{v['of']} solved, {v['solved_under_1s']} under 1 s, median {v['median_s']:.2f} s"


# the summary line of one row (key, value) of an item that holds one row per case
_ROW_LINES: dict[str, Callable[[str, dict], str]] = {
    "broad_phase": _broad_phase_row,
    "batched": _batched_row,
    "block_banded_solve": _block_banded_row,
    "convergence": _convergence_row,
    "evaluation": _evaluation_row,
    "compiled_plans": _compiled_plans_row,
    "peer": _peer_row,
    "bookshelf": _bookshelf_row,
}
_NOT_A_ROW = ("settings",)  # bookshelf's settings


def _row_lines(result: dict, item: str) -> list[str]:
    """One summary line per row of ``result[item]`` (none if the item did not run)."""
    return [_ROW_LINES[item](k, v) for k, v in result.get(item, {}).items() if k not in _NOT_A_ROW]
