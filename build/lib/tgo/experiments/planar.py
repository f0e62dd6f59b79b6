"""The planar 3-link experiments of the paper (Sec. IV-A, Fig. 2 and 3).

:func:`run` plans with one planner (and, with ``compare``, the other one from the same initial
trajectory, the demo mean) on the configured scene(s) and writes into ``out``:
``metrics.json``, ``trajectory.npz``, ``run.rrd``, PNG figures and, for ``scene=random``,
``summary.json``.

Example::

    from pathlib import Path
    from tgo.experiments.config import PlanarConfig
    from tgo.experiments.planar import run
    metrics = run(PlanarConfig(), Path("out"))
"""

from __future__ import annotations

import enum
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from .. import figures
from ..demos import Demonstrations
from ..distribution import TrajectoryDistribution
from ..metrics import deviation_profile, phase_thirds, smoothness, third_ratio
from ..planner import PlanResult, Planner, collision_check
from ..robot import Robot
from ..scene import Scene
from .config import planner_config

__all__ = ["run", "make_scenes", "load_guide", "fit_guide", "build_problems", "plan_metrics", "convergence_summary", "progress_line"]

OTHER = {"tgo": "chomp", "chomp": "tgo"}
MAX_DRAWS = 200  # random obstacle draws per placed scene before make_scenes gives up


def _v(x):
    return x.value if isinstance(x, enum.Enum) else x


def load_guide(cfg, robot: Robot, dtype, device):
    """Demonstrations -> DTW alignment -> N waypoints -> unconditioned distribution."""
    from .. import data_path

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


def _endpoint_clearance(robot: Robot, scene: Scene, q: Tensor) -> float:
    x = robot.kinematics(q, validate=False).positions[..., 1:, :]
    d, _ = scene.signed_distance(x[None])
    return float((d - robot.radii(x)).min())


def make_scenes(scene_cfg, robot: Robot, guide, seed: int) -> tuple[Scene, list[dict]]:
    """The batch of scenes for ``scene_cfg`` and a description of each obstacle."""
    mean = guide.mean_ee[0]  # (N, P)
    N = mean.shape[0]
    kind = _v(scene_cfg.kind)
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
        if _endpoint_clearance(robot, scene, ends.to(dtype)) < scene_cfg.endpoint_clearance:
            continue
        scenes.append(scene)
        info.append({"phase": phase, "center": centre.tolist(), "radius": scene_cfg.radius})
    return Scene.stack(scenes), info


def plan_metrics(robot: Robot, res: PlanResult, guide, wall: float) -> dict:
    """Per-problem metrics (lists of length B) of a plan result."""
    prof = deviation_profile(robot, res.trajectory, guide.mean_ee)  # (B, N)
    thirds = phase_thirds(prof.shape[1])
    ratio, lo, hi = third_ratio(prof, guide.var_max_ee[0])
    return {
        "collision_free": res.collision_free.tolist(),
        "joint_limits_ok": res.within_limits.tolist(),
        "min_clearance_m": res.min_clearance.tolist(),
        "smoothness": smoothness(res.trajectory).tolist(),
        "deviation": prof.sum(1).tolist(),
        "deviation_profile": prof.tolist(),
        "deviation_thirds": torch.stack([prof[:, s].sum(1) for s in thirds], 1).tolist(),
        "low_high_variance_ratio": ratio.tolist(),
        "deviation_temporal_variance": prof.var(1).tolist(),
        "iterations": res.iterations.tolist(),
        "evaluations": res.evaluations.tolist(),
        "status": res.status_names,
        "converged": res.converged.tolist(),
        "final_cost": res.cost[:, -1].tolist(),
        "wall_time_s": wall,
        "low_variance_third": lo,
        "high_variance_third": hi,
    }


def _single(m: dict) -> dict:
    """Metrics of a one-problem batch as scalars."""
    return {k: (v[0] if isinstance(v, list) else v) for k, v in m.items()}


def convergence_summary(m: dict) -> dict:
    """How the plans of a batch ended: iteration and evaluation medians and maxima, the rate
    of converged plans and the count of every status (from :func:`plan_metrics`' lists)."""
    it, ev = np.asarray(m["iterations"]), np.asarray(m["evaluations"])
    return {
        "iterations_median": float(np.median(it)),
        "iterations_max": int(it.max()),
        "evaluations_median": float(np.median(ev)),
        "converged_rate": float(np.mean(m["converged"])),
        "status_counts": {s: m["status"].count(s) for s in sorted(set(m["status"]))},
    }


def progress_line(m: dict) -> str:
    """A one-line account of the iterations and statuses of a batch, for the progress prints."""
    c = convergence_summary(m)
    counts = ", ".join(f"{n} {s}" for s, n in c["status_counts"].items())
    return f"iterations median {c['iterations_median']:.0f} (max {c['iterations_max']}), {counts}"


def _summary(m: dict) -> dict:
    med = lambda k: float(np.median(m[k]))
    return {
        "trials": len(m["collision_free"]),
        "collision_free_rate": float(np.mean(m["collision_free"])),
        "joint_limits_ok_rate": float(np.mean(m["joint_limits_ok"])),
        "smoothness_median": med("smoothness"),
        "deviation_median": med("deviation"),
        "deviation_variance": float(np.var(m["deviation"])),
        "deviation_temporal_variance_median": med("deviation_temporal_variance"),
        "low_high_variance_ratio_median": med("low_high_variance_ratio"),
        "min_clearance_m_median": med("min_clearance_m"),
        **convergence_summary(m),
        "wall_time_s": m["wall_time_s"],
    }


def prepare_run(cfg, out) -> tuple[Path, torch.dtype, torch.device]:
    """The set-up every experiment run shares: the output folder (made), the seed, the thread
    count, and the dtype and device of ``cfg``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    return out, getattr(torch, cfg.dtype), torch.device(cfg.device)


def run(cfg, out: Path, progress: bool = True) -> dict:
    """Run the planar experiment described by ``cfg`` and write its outputs into ``out``."""
    t_start = time.perf_counter()
    out, dtype, device = prepare_run(cfg, out)
    robot = Robot.builtin(cfg.robot.name)
    demos, dist, guide, scene, scene_info, init = build_problems(cfg, robot, dtype, device)
    B = scene.batch_size
    main = _v(cfg.planner.method)
    methods = [main] + ([OTHER[main]] if cfg.compare else [])
    record = B == 1 and cfg.rerun

    results, metrics = {}, {}
    for m in methods:
        t0 = time.perf_counter()
        res = Planner(robot, planner_config(cfg, m)).plan(init, scene, guide, record=record)
        wall = time.perf_counter() - t0
        results[m] = res
        metrics[m] = plan_metrics(robot, res, guide, wall)
        if progress:
            free = float(np.mean(metrics[m]["collision_free"]))
            print(f"[planar] {m:5s} scene={_v(cfg.scene.kind)} B={B}: collision-free {free:.0%}, "
                  f"{progress_line(metrics[m])}, {wall:.2f} s")

    kind = _v(cfg.scene.kind)
    w = cfg.weights
    out_metrics: dict = {
        "planner": main,
        "scene": kind,
        "weights": {"smooth": w.smooth, "obs": w.obs, "demo": w.demo, "man": w.man},
        "obstacles": scene_info,
    }
    if B == 1:
        out_metrics.update(_single(metrics[main]))
        if cfg.compare:
            other = OTHER[main]
            out_metrics["comparison"] = {other: _single(metrics[other])}
            t, c = _single(metrics["tgo"]), _single(metrics["chomp"])
            out_metrics["ratios_tgo_over_chomp"] = {
                "first_third_deviation": t["deviation_thirds"][0] / max(c["deviation_thirds"][0], 1e-12),
                "last_third_deviation": t["deviation_thirds"][2] / max(c["deviation_thirds"][2], 1e-12),
                "smoothness": t["smoothness"] / c["smoothness"],
                "deviation": t["deviation"] / max(c["deviation"], 1e-12),
            }
    else:
        out_metrics.update(metrics[main])
        summary = {m: _summary(metrics[m]) for m in methods}
        if cfg.compare:
            summary["ratios_tgo_over_chomp"] = {
                "smoothness_median": summary["tgo"]["smoothness_median"] / summary["chomp"]["smoothness_median"],
                "deviation_variance": summary["tgo"]["deviation_variance"] / max(summary["chomp"]["deviation_variance"], 1e-300),
                "deviation_temporal_variance_median": summary["tgo"]["deviation_temporal_variance_median"]
                / max(summary["chomp"]["deviation_temporal_variance_median"], 1e-300),
            }
        out_metrics["summary"] = summary
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        if cfg.compare:
            out_metrics["comparison"] = {OTHER[main]: metrics[OTHER[main]]}

    write_trajectories(out / "trajectory.npz", robot, results, main)
    if cfg.figures:
        _write_figures(out, robot, demos, guide, scene, results, metrics, kind)
    if cfg.rerun:
        _write_recording(out / "run.rrd", robot, demos, guide, scene, results)
    out_metrics["total_wall_time_s"] = time.perf_counter() - t_start
    (out / "metrics.json").write_text(json.dumps(out_metrics, indent=2))
    return out_metrics


def _np(t: Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


def write_trajectories(path: Path, robot: Robot, results: dict, main: str, extra: dict | None = None) -> None:
    """``trajectory.npz``: per planner (the non-main one prefixed ``<name>_``) the trajectory, EE
    path, initial trajectory, per-iteration costs and iterations, plus ``extra`` arrays."""
    arrays = dict(extra or {})
    for m, res in results.items():
        prefix = "" if m == main else f"{m}_"
        arrays[f"{prefix}trajectory"] = _np(res.trajectory)
        arrays[f"{prefix}ee_path"] = _np(robot.kinematics(res.trajectory, validate=False).positions[..., 0, :])
        arrays[f"{prefix}initial"] = _np(res.initial)
        arrays[f"{prefix}cost_total"] = _np(res.cost)
        for term, h in res.costs.items():
            arrays[f"{prefix}cost_{term}"] = _np(h)
        arrays[f"{prefix}iterations"] = _np(res.iterations)
    np.savez(path, **arrays)


def _ee(robot: Robot, traj: Tensor) -> np.ndarray:
    return _np(robot.kinematics(traj, validate=False).positions[..., 0, :])


def _write_figures(out: Path, robot, demos, guide, scene: Scene, results: dict, metrics: dict, kind: str) -> None:
    demo_ee = _ee(robot, demos.as_tensor(guide.mean_q.dtype, guide.mean_q.device))
    sigma = _np(guide.var_max_ee[0].sqrt())
    sph = scene.primitives["sphere"]
    b = 0  # the figure shows the first problem of a batch
    paths = {m: _ee(robot, r.trajectory[b : b + 1])[0] for m, r in results.items()}
    arms = {m: _np(robot.skeleton(r.trajectory[b])) for m, r in results.items() if m == "tgo"}
    figures.plot_planar_scene(
        out / f"fig2_{kind}.png", demo_ee, _np(guide.mean_ee[0]), _np(guide.cov_ee[0]),
        _np(sph["centers"][b]), _np(sph["radii"][b]), paths, arms,
        title=f"scene '{kind}'" + (" (trial 0)" if kind == "random" else ""),
    )
    figures.plot_deviation_profiles(
        out / f"deviation_{kind}.png", {m: np.asarray(v["deviation_profile"][b]) for m, v in metrics.items()}, sigma,
        title=f"per-waypoint EE deviation from the demo mean, scene '{kind}'",
    )
    if kind == "random":
        figures.plot_fig3(
            out / "fig3.png",
            {m: np.asarray(v["smoothness"]) for m, v in metrics.items()},
            {m: np.asarray(v["deviation"]) for m, v in metrics.items()},
        )
    figures.plot_convergence(out / "costs.png", {m: _np(r.cost[b]) for m, r in results.items()}, ylabel="total cost")


def _write_recording(path: Path, robot, demos, guide, scene: Scene, results: dict) -> None:
    from ..recording import Recording

    demo_ee = _ee(robot, demos.as_tensor(guide.mean_q.dtype, guide.mean_q.device))
    sph = scene.primitives["sphere"]
    with Recording(path, application_id="tgo_planar") as rec:
        rec.log_demonstrations(demo_ee)
        rec.log_distribution(guide.mean_ee[0], guide.cov_ee[0])
        valid = sph["valid"][0]
        rec.log_spheres(sph["centers"][0][valid], sph["radii"][0][valid])
        rec.log_path("initial", _ee(robot, results[next(iter(results))].initial[:1])[0])
        for m, res in results.items():
            rec.log_plan(m, robot, res, body=False)  # the planar arm is drawn by its skeleton
