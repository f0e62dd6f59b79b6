"""Timing and memory measurements of the speed benchmarks (:mod:`tgo.experiments.bench.suite`).

Example::

    import statistics
    from tgo.experiments.bench.timing import timeit
    med = statistics.median(timeit(lambda: sum(range(1000)), repeats=5))   # s
"""

from __future__ import annotations

import resource
import statistics
import time
from typing import Callable

import torch
from torch import Tensor

from tgo.optim.planner import Planner
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene

__all__ = ["timeit", "sync", "peak_rss_mb", "plan_timing", "timed_plan", "kernel_call", "evaluations_per_iteration"]


def timeit(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """Wall times (s) of ``repeats`` calls of ``fn`` after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def peak_rss_mb() -> float:
    """Peak resident memory of this process [MB]: the high-water mark of its own address space
    (``VmHWM`` on Linux). ``ru_maxrss`` is not used where ``VmHWM`` exists, because it survives
    ``exec`` and so reports the parent's peak in a freshly spawned interpreter."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB, macOS: bytes


def plan_timing(planner: Planner, init: Tensor, scene: Scene, repeats: int, device) -> dict:
    res = {}

    def once():
        res["r"] = planner.plan(init, scene)
        sync(device)

    times = timeit(once, repeats)
    r = res["r"]
    B, N, _ = init.shape
    iters = float(r.cost.shape[1] - 1)  # iterations the batch ran (problems stop at the cap)
    med = statistics.median(times)
    return {
        "B": B, "N": N, "iterations": iters, "median_ms": 1e3 * med, "min_ms": 1e3 * min(times),
        "repeats": repeats, "ms_per_iteration": 1e3 * med / max(iters, 1.0),
        "waypoint_iters_per_s": B * N * iters / med,
        "collision_free_fraction": float(r.collision_free.double().mean()),
    }


def timed_plan(planner: Planner, init: Tensor, scene: Scene, guide, device) -> tuple:
    """One plan and the wall time (s) at every pass of its loop (a callback timestamps them)."""
    stamps = []
    t0 = time.perf_counter()

    def tick(i, cost, active):
        sync(device)
        stamps.append(time.perf_counter() - t0)

    r = planner.plan(init, scene, guide, callback=tick)
    sync(device)
    return r, [0.0] + stamps, time.perf_counter() - t0


def kernel_call(robot: Robot, q: Tensor) -> Callable[[], Tensor]:
    """One FK pass and one Jᵀg over the configurations q (..., D)."""
    g = None

    def run():
        nonlocal g
        st = robot.kinematic_state(q, validate=False)
        if g is None:
            g = torch.ones_like(st.positions)
        return st.vjp(g)

    return run


def evaluations_per_iteration(planner: Planner, init: Tensor, scene: Scene) -> float:
    """Cost evaluations per iteration (the line search's tries), counted on one plan."""
    count = {"n": 0}
    orig = planner.evaluate

    def counting(*a, **k):
        count["n"] += 1
        return orig(*a, **k)

    planner.evaluate = counting
    try:
        r = planner.plan(init, scene)
    finally:
        del planner.evaluate
    return (count["n"] - 1) / max(r.cost.shape[1] - 1, 1)
