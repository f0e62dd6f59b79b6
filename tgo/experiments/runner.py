"""The steps every experiment run shares: set-up, planning each compared method with its timing,
and the writers of ``metrics.json``, ``summary.json``, ``trajectory.npz``, the timed plans
(``timed/<method>/``), the deviation and cost figures and the Rerun recording.

:mod:`tgo.experiments.planar`, :mod:`tgo.experiments.disentangle.experiment` and :mod:`tgo.experiments.human`
build their problems and their own metrics, and run them through these functions.

Example::

    import time
    from tgo.experiments.config import timing_config
    from tgo.experiments.runner import compared_methods, finish, plan_each, prepare_run, write_timed_plans
    t_start = time.perf_counter()
    out, dtype, device = prepare_run(cfg, "out")
    timing = timing_config(cfg)                                 # checked before any planning
    main, methods = compared_methods(cfg)                       # e.g. ("tgo", ["tgo", "chomp"])
    results, metrics = plan_each(methods, plan, measure)        # plan(m) -> PlanResult
    out_metrics = {"planner": main, **metrics[main]}
    if timing.enabled:                                          # timed/<method>/trajectory.csv, ...
        out_metrics["timed"] = write_timed_plans(out, robot, results, scene, timing)
    finish(out, out_metrics, t_start)                           # metrics.json
"""

from __future__ import annotations

import enum
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import Tensor

from tgo.viz import figures
from tgo.optim.plan_result import PlanResult
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.timing.export import write_timed
from tgo.timing.limits import motion_limits
from tgo.timing.parameterize import time_parameterize
from tgo.timing.timed_check import check_timed

__all__ = [
    "OTHER",
    "enum_value",
    "prepare_run",
    "compared_methods",
    "plan_each",
    "run_header",
    "single",
    "record_summary",
    "finish",
    "to_numpy",
    "ee_path",
    "write_trajectories",
    "write_timed_plans",
    "write_profile_figures",
    "write_recording",
    "hydra_run",
]

OTHER = {"tgo": "chomp", "chomp": "tgo"}  # the planner each one is compared with


def enum_value(x):
    """The value of a config Enum (a DictConfig holds Enums, a plain dataclass may hold strings)."""
    return x.value if isinstance(x, enum.Enum) else x


def prepare_run(cfg, out) -> tuple[Path, torch.dtype, torch.device]:
    """The set-up every experiment run shares: the output folder (made), the seed, the thread
    count, and the dtype and device of ``cfg``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    return out, getattr(torch, cfg.dtype), torch.device(cfg.device)


def compared_methods(cfg) -> tuple[str, list[str]]:
    """The configured planner and the planners to run: it, then (with ``compare``) the other one."""
    main = enum_value(cfg.planner.method)
    return main, [main] + ([OTHER[main]] if cfg.compare else [])


def plan_each(methods, plan: Callable[[str], PlanResult], measure: Callable[[PlanResult, float], dict],
              report: Callable[[str, dict, float], None] | None = None) -> tuple[dict, dict]:
    """Plan with every method in turn: ``plan(method)`` timed by wall clock, then
    ``measure(result, wall_time_s)`` gives its metrics and ``report(method, metrics, wall_time_s)``
    prints progress. Returns the results and the metrics, keyed by method."""
    results, metrics = {}, {}
    for m in methods:
        t0 = time.perf_counter()
        res = plan(m)
        wall = time.perf_counter() - t0
        results[m] = res
        metrics[m] = measure(res, wall)
        if report is not None:
            report(m, metrics[m], wall)
    return results, metrics


def run_header(cfg, main: str, kind: str) -> dict:
    """The first keys of every experiment's ``metrics.json``: the planner, the scene and the weights."""
    w = cfg.weights
    return {
        "planner": main,
        "scene": kind,
        "weights": {"smooth": w.smooth, "obs": w.obs, "demo": w.demo, "man": w.man},
    }


def single(m: dict) -> dict:
    """Metrics of a one-problem batch as scalars."""
    return {k: (v[0] if isinstance(v, list) else v) for k, v in m.items()}


def record_summary(out: Path, out_metrics: dict, summary: dict, metrics: dict, main: str) -> None:
    """A batch run's summary: into ``out_metrics["summary"]`` and ``summary.json``, and the other
    planner's per-problem metrics as ``out_metrics["comparison"]`` when it ran."""
    out_metrics["summary"] = summary
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if OTHER[main] in metrics:
        out_metrics["comparison"] = {OTHER[main]: metrics[OTHER[main]]}


def finish(out: Path, out_metrics: dict, t_start: float) -> dict:
    """Add the total wall time since ``t_start`` and write ``metrics.json``."""
    out_metrics["total_wall_time_s"] = time.perf_counter() - t_start
    (out / "metrics.json").write_text(json.dumps(out_metrics, indent=2))
    return out_metrics


def to_numpy(t: Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


def ee_path(robot: Robot, traj: Tensor) -> np.ndarray:
    """End-effector positions (..., N, P) of trajectories (..., N, D)."""
    return to_numpy(robot.kinematic_state(traj, validate=False).positions[..., 0, :])


def write_trajectories(path: Path, robot: Robot, results: dict, main: str, extra: dict | None = None) -> None:
    """``trajectory.npz``: per planner (the non-main one prefixed ``<name>_``) the trajectory, EE
    path, initial trajectory, per-iteration costs and iterations, plus ``extra`` arrays."""
    arrays = dict(extra or {})
    for m, res in results.items():
        prefix = "" if m == main else f"{m}_"
        arrays[f"{prefix}trajectory"] = to_numpy(res.trajectory)
        arrays[f"{prefix}ee_path"] = to_numpy(robot.kinematic_state(res.trajectory, validate=False).positions[..., 0, :])
        arrays[f"{prefix}initial"] = to_numpy(res.initial)
        arrays[f"{prefix}cost_total"] = to_numpy(res.cost)
        for term, h in res.term_costs.items():
            arrays[f"{prefix}cost_{term}"] = to_numpy(h)
        arrays[f"{prefix}iterations"] = to_numpy(res.iterations)
    np.savez(path, **arrays)


def write_timed_plans(out: Path, robot: Robot, results: dict, scene: Scene, timing) -> dict:
    """Every planner's plan of the first problem, timed within ``robot``'s limits as ``timing`` (a
    :class:`~tgo.experiments.config.TimingConfig`) scales them, checked against that problem's
    scene (``scene`` may be a batch) and written into ``out/timed/<planner>/`` (CSV, NPZ and,
    where rosbags is installed, the ROS bags). Returns per planner ``{"timing", "check", "files"}``
    (file paths relative to ``out``) for ``metrics.json``."""
    limits = motion_limits(robot, velocity_scale=timing.velocity_scale, acceleration_scale=timing.acceleration_scale)
    first = scene if scene.batch_size == 1 else scene.take(torch.tensor([0]))
    timed_plans = {}
    for m, res in results.items():
        timed = time_parameterize(res, robot, limits, rate=float(timing.rate), row=0)
        folder = out / "timed" / m
        folder.mkdir(parents=True, exist_ok=True)
        files = write_timed(folder, robot, timed)
        timed_plans[m] = {"timing": timed.summary(), "check": check_timed(robot, first, timed).summary(),
                          "files": [f"timed/{m}/{name}" for name in files]}
    return timed_plans


def write_profile_figures(out: Path, kind: str, results: dict, metrics: dict, sigma: np.ndarray, title: str, b: int = 0) -> None:
    """``deviation_<kind>.png`` (every planner's per-waypoint deviation of problem ``b`` against
    the demonstrations' σ ``sigma``) and ``costs.png`` (its total cost per iteration)."""
    figures.plot_deviation_profiles(
        out / f"deviation_{kind}.png", {m: np.asarray(v["deviation_profile"][b]) for m, v in metrics.items()}, sigma,
        title=title,
    )
    figures.plot_convergence(out / "costs.png", {m: to_numpy(r.cost[b]) for m, r in results.items()}, ylabel="total cost")


def write_recording(path: Path, application_id: str, robot: Robot, results: dict, demo_ee, mean_ee: Tensor, cov_ee: Tensor,
                    initial_ee, log_scene: Callable, n_sigma: float = 1.0, body: bool = True) -> None:
    """``run.rrd``: the demonstrations' EE paths, the distribution (``n_sigma`` ellipses), the
    scene (``log_scene(recording)``), the initial EE path and every planner's plan (``body``:
    its body spheres too, else the arm's skeleton only)."""
    from tgo.viz.recording import Recording

    with Recording(path, application_id=application_id) as rec:
        rec.log_demonstrations(demo_ee)
        rec.log_distribution(mean_ee, cov_ee, n_sigma=n_sigma)
        log_scene(rec)
        rec.log_path("initial", initial_ee)
        for m, res in results.items():
            rec.log_plan(m, robot, res, body=body)


def hydra_run(run: Callable[[object, Path], dict], cfg, name: str) -> dict:
    """Run an experiment's ``run(cfg, out)`` in the Hydra run directory and print where it wrote."""
    from hydra.core.hydra_config import HydraConfig

    out = Path(HydraConfig.get().runtime.output_dir)
    metrics = run(cfg, out)
    print(f"[{name}] wrote {out} (total {metrics['total_wall_time_s']:.1f} s)")
    return metrics
