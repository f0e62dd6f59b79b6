"""The planar 3-link experiments of the paper (Sec. IV-A, Fig. 2 and 3).

:func:`run` plans with one planner (and, with ``compare``, the other one from the same initial
trajectory, the demo mean) on the configured scene(s) and writes into ``out``:
``metrics.json``, ``trajectory.npz``, ``run.rrd``, PNG figures, for ``scene=random``
``summary.json`` and, with ``timing.enabled``, the first problem's timed plans in
``timed/<planner>/``. The steps it shares with the other experiments live in
:mod:`tgo.experiments.runner`, its metrics in :mod:`tgo.experiments.metrics`.

Example::

    from pathlib import Path
    from tgo.experiments.config import PlanarConfig
    from tgo.experiments.planar import run
    metrics = run(PlanarConfig(), Path("out"))
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from tgo.viz import figures
from tgo.scene.clearance import configuration_clearance
from tgo.demos.demonstrations import Demonstrations
from tgo.demos.distribution import TrajectoryDistribution
from tgo.optim.planner import Planner
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.experiments import runner
from tgo.experiments.config import planner_config, timing_config
from tgo.experiments.metrics import plan_metrics, planar_summary, progress_line
from tgo.experiments.runner import OTHER, ee_path, enum_value, to_numpy

__all__ = ["run", "make_scenes", "load_guide", "fit_guide", "build_problems"]

MAX_DRAWS = 200  # random obstacle draws per placed scene before make_scenes gives up


def load_guide(cfg, robot: Robot, dtype, device):
    """Demonstrations -> DTW alignment -> N waypoints -> unconditioned distribution."""
    from tgo.core.package_data import data_path

    path = cfg.demos or data_path("planar_demos.npz")
    return fit_guide(cfg, robot, Demonstrations.load(path), dtype, device)


def fit_guide(cfg, robot: Robot, demos: Demonstrations, dtype, device):
    """DTW alignment, smoothing (``cfg.align_smooth``), ``cfg.waypoints`` waypoints, and the
    unconditioned distribution of ``demos``: (aligned demos, distribution, its condition())."""
    demos.check_dof(robot.dof, robot.name)
    demos = demos.align().smooth(cfg.align_smooth).resample(cfg.waypoints)
    dist = TrajectoryDistribution(robot, demos.as_tensor(dtype, device), cov_floor=cfg.cov_floor)
    return demos, dist, dist.condition()


def build_problems(cfg, robot: Robot, dtype, device):
    """The experiment's problems: (demos, distribution, guide, scene batch, scene descriptions,
    initial trajectories (B, N, D): the demo mean for every scene)."""
    demos, dist, guide = load_guide(cfg, robot, dtype, device)
    scene, scene_info = make_scenes(cfg.scene, robot, guide, cfg.seed)
    init = guide.mean_q.expand(scene.batch_size, -1, -1).contiguous()
    return demos, dist, guide, scene, scene_info, init



def make_scenes(scene_cfg, robot: Robot, guide, seed: int) -> tuple[Scene, list[dict]]:
    """The batch of scenes for ``scene_cfg`` and a description of each obstacle."""
    mean = guide.mean_ee[0]  # (N, P)
    N = mean.shape[0]
    kind = enum_value(scene_cfg.kind)
    dtype = mean.dtype

    def at_phase(phase: float, offset) -> Tensor:
        s = phase * (N - 1)
        i = min(int(s), N - 2)
        a = s - i
        return (1 - a) * mean[i] + a * mean[i + 1] + mean.new_tensor(list(offset))

    if kind in ("early", "late"):
        centre = at_phase(scene_cfg.phase, scene_cfg.offset)
        info = [{"phase": scene_cfg.phase, "center": centre.tolist(), "radius": scene_cfg.radius}]
        return Scene.spheres(centre[None], mean.new_tensor([scene_cfg.radius])), info

    gen = torch.Generator().manual_seed(seed)
    lo, hi = scene_cfg.phase_range
    ends = torch.stack([guide.mean_q[0, 0], guide.mean_q[0, -1]])
    scenes, info, draws = [], [], 0
    while len(scenes) < scene_cfg.trials:
        draws += 1
        if draws > MAX_DRAWS * scene_cfg.trials:
            raise ValueError(f"scene: no obstacle of radius {scene_cfg.radius} m in phases {list(scene_cfg.phase_range)} "
                             f"clears the start and goal poses by {scene_cfg.endpoint_clearance} m "
                             f"({draws - 1} draws, {len(scenes)} placed)")
        u = torch.rand(3, generator=gen, dtype=torch.float64)
        phase = lo + (hi - lo) * float(u[0])
        r, ang = scene_cfg.offset_max * float(u[1]) ** 0.5, 2 * np.pi * float(u[2])  # uniform in the disc
        offset = [r * np.cos(ang), r * np.sin(ang)] + [0.0] * (mean.shape[1] - 2)
        centre = at_phase(phase, offset)
        scene = Scene.spheres(centre[None], mean.new_tensor([scene_cfg.radius]))
        if float(configuration_clearance(robot, scene, ends.to(dtype)[None]).min()) < scene_cfg.endpoint_clearance:
            continue
        scenes.append(scene)
        info.append({"phase": phase, "center": centre.tolist(), "radius": scene_cfg.radius})
    return Scene.stack(scenes), info


def run(cfg, out: Path, progress: bool = True) -> dict:
    """Run the planar experiment described by ``cfg`` and write its outputs into ``out``."""
    t_start = time.perf_counter()
    out, dtype, device = runner.prepare_run(cfg, out)
    timing = timing_config(cfg)
    robot = Robot.builtin(cfg.robot.name)
    demos, dist, guide, scene, scene_info, init = build_problems(cfg, robot, dtype, device)
    B = scene.batch_size
    kind = enum_value(cfg.scene.kind)
    main, methods = runner.compared_methods(cfg)
    record = B == 1 and cfg.rerun

    def plan(m: str):
        return Planner(robot, planner_config(cfg, m)).plan(init, scene, guide, record=record)

    def report(m: str, met: dict, wall: float) -> None:
        free = float(np.mean(met["collision_free"]))
        print(f"[planar] {m:5s} scene={kind} B={B}: collision-free {free:.0%}, {progress_line(met)}, {wall:.2f} s")

    results, metrics = runner.plan_each(methods, plan, lambda res, wall: plan_metrics(robot, res, guide, wall),
                                 report if progress else None)
    out_metrics = {**runner.run_header(cfg, main, kind), "obstacles": scene_info}
    if B == 1:
        out_metrics.update(_single_problem_metrics(metrics, main))
    else:
        out_metrics.update(metrics[main])
        runner.record_summary(out, out_metrics, _batch_summary(metrics), metrics, main)

    runner.write_trajectories(out / "trajectory.npz", robot, results, main)
    if timing.enabled:
        out_metrics["timed"] = runner.write_timed_plans(out, robot, results, scene, timing)
    if cfg.figures:
        _write_figures(out, robot, demos, guide, scene, results, metrics, kind)
    if cfg.rerun:
        _write_recording(out / "run.rrd", robot, demos, guide, scene, results)
    return runner.finish(out, out_metrics, t_start)


def _single_problem_metrics(metrics: dict, main: str) -> dict:
    """``metrics.json`` of one problem: the main planner's metrics as scalars and, if the other
    planner ran, its metrics and the tgo/CHOMP ratios."""
    out = runner.single(metrics[main])
    other = OTHER[main]
    if other in metrics:
        out["comparison"] = {other: runner.single(metrics[other])}
        t, c = runner.single(metrics["tgo"]), runner.single(metrics["chomp"])
        out["ratios_tgo_over_chomp"] = {
            "first_third_deviation": t["deviation_thirds"][0] / max(c["deviation_thirds"][0], 1e-12),
            "last_third_deviation": t["deviation_thirds"][2] / max(c["deviation_thirds"][2], 1e-12),
            "smoothness": t["smoothness"] / c["smoothness"],
            "deviation": t["deviation"] / max(c["deviation"], 1e-12),
        }
    return out


def _batch_summary(metrics: dict) -> dict:
    """``summary.json`` of a batch: every planner's rates and medians and the tgo/CHOMP ratios."""
    summary = {m: planar_summary(v) for m, v in metrics.items()}
    if "tgo" in summary and "chomp" in summary:
        summary["ratios_tgo_over_chomp"] = {
            "smoothness_median": summary["tgo"]["smoothness_median"] / summary["chomp"]["smoothness_median"],
            "deviation_variance": summary["tgo"]["deviation_variance"] / max(summary["chomp"]["deviation_variance"], 1e-300),
            "deviation_temporal_variance_median": summary["tgo"]["deviation_temporal_variance_median"]
            / max(summary["chomp"]["deviation_temporal_variance_median"], 1e-300),
        }
    return summary


def _write_figures(out: Path, robot, demos, guide, scene: Scene, results: dict, metrics: dict, kind: str) -> None:
    demo_ee = ee_path(robot, demos.as_tensor(guide.mean_q.dtype, guide.mean_q.device))
    sigma = to_numpy(guide.var_max_ee[0].sqrt())
    sph = scene.primitives["sphere"]
    b = 0  # the figure shows the first problem of a batch
    paths = {m: ee_path(robot, r.trajectory[b : b + 1])[0] for m, r in results.items()}
    arms = {m: to_numpy(robot.skeleton(r.trajectory[b])) for m, r in results.items() if m == "tgo"}
    figures.plot_planar_scene(
        out / f"fig2_{kind}.png", demo_ee, to_numpy(guide.mean_ee[0]), to_numpy(guide.cov_ee[0]),
        to_numpy(sph["centers"][b]), to_numpy(sph["radii"][b]), paths, arms,
        title=f"scene '{kind}'" + (" (trial 0)" if kind == "random" else ""),
    )
    if kind == "random":
        figures.plot_fig3(
            out / "fig3.png",
            {m: np.asarray(v["smoothness"]) for m, v in metrics.items()},
            {m: np.asarray(v["deviation"]) for m, v in metrics.items()},
        )
    runner.write_profile_figures(out, kind, results, metrics, sigma,
                                 f"per-waypoint EE deviation from the demo mean, scene '{kind}'", b)


def _write_recording(path: Path, robot, demos, guide, scene: Scene, results: dict) -> None:
    demo_ee = ee_path(robot, demos.as_tensor(guide.mean_q.dtype, guide.mean_q.device))
    sph = scene.primitives["sphere"]

    def log_scene(rec) -> None:
        valid = sph["valid"][0]
        rec.log_spheres(sph["centers"][0][valid], sph["radii"][0][valid])

    initial = ee_path(robot, results[next(iter(results))].initial[:1])[0]
    # the planar arm is drawn by its skeleton
    runner.write_recording(path, "tgo_planar", robot, results, demo_ee, guide.mean_ee[0], guide.cov_ee[0], initial, log_scene,
                           body=False)
