"""The 7-DOF rope-disentangling experiment of the paper (Sec. IV-B, Fig. 5-10) on a Franka Panda.

A rope is wound around a can (a vertical cylinder) standing at the context s = [x, y, z] (eq. 32,
the centre of the can's base). The demonstrated motion approaches the can from a home pose,
circles the can's axis once with the hand (the loop, done 3.5 cm above the can's top, so the
hand and fingers clear the can while they wind the rope off it), and retreats to a drop-off
pose. Between demonstrations the loop is nearly the same relative to the can (small spread)
while the retreat's end varies a lot (large spread), as in Fig. 5 and 6.

The experiment is spread over these modules:

* :mod:`~tgo.experiments.disentangle.demos`: the seeded demonstration generator behind the
  shipped ``panda_demos.npz`` and its pose-tracking IK;
* :mod:`~tgo.experiments.disentangle.clouds`: point clouds of the can and the obstacles;
* :mod:`~tgo.experiments.disentangle.scenes`: their voxel sphere sets, the shipped scenes ``mid``
  and ``end`` and seeded random ones;
* :mod:`~tgo.experiments.disentangle.task`: the task-success metric (:func:`~tgo.experiments.disentangle.task.task_metrics`);
* this module: the demonstration distribution conditioned on the can (:func:`fit_model`), the
  problems (:func:`build_problems`) and :func:`run`, the Hydra experiment behind
  ``scripts/disentangle.py`` (tgo and CHOMP from the same initial trajectory; metrics.json,
  trajectory.npz, run.rrd, a Fig. 8-like figure and, with ``timing.enabled``, the first problem's
  timed plans in ``timed/<planner>/``), on the shared steps of :mod:`~tgo.experiments.runner`.

Example::

    from pathlib import Path
    from tgo.experiments.disentangle.config import DisentangleConfig
    from tgo.experiments.disentangle.experiment import run
    metrics = run(DisentangleConfig(), Path("out"))      # scene 'mid'
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from tgo.viz import figures
from tgo.demos.demonstrations import Demonstrations
from tgo.demos.distribution import TrajectoryDistribution
from tgo.optim.plan_result import PlanResult
from tgo.optim.planner import Planner
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.experiments import runner
from tgo.experiments.config import planner_config, timing_config
from tgo.experiments.disentangle.demos import DemonstrationModel, load_demos
from tgo.experiments.disentangle.scenes import SceneData, random_scenes, shipped_scene
from tgo.experiments.disentangle.task import task_metrics, task_summary
from tgo.experiments.metrics import plan_metrics, progress_line
from tgo.experiments.runner import OTHER, ee_path, enum_value, to_numpy

__all__ = ["reference_index", "align_demos", "fit_model", "build_problems", "run"]


def reference_index(demos: Demonstrations) -> int:
    """The demonstration with the (lower) median length, as ``Demonstrations.align`` picks it."""
    order = np.argsort(np.asarray(demos.lengths), kind="stable")
    return int(order[(demos.num_demos - 1) // 2])


ALIGN_JOINT_WEIGHT = 1e-4  # weight of the joint values appended to the DTW features


def align_demos(demos: Demonstrations, robot: Robot, features: str = "relative", reference: int | None = None) -> Demonstrations:
    """DTW time alignment (``Demonstrations.align``) on chosen features.

    ``features="joints"``: the joint trajectories themselves (as in the planar experiment).
    ``"relative"`` (default): the TCP path relative to the can, x_e(t) − s, with the joint values
    appended with weight ALIGN_JOINT_WEIGHT, so the exact DTW path is set by the task-space
    motion and the aligned joint values are carried along by the same warping (the aligned
    sample is the mean of the demo samples mapped to it, which is linear, so the joints are
    recovered exactly). Aligning raw joints warps the loop badly here: loops of different can
    positions are offset from each other, and DTW matches the nearest values instead of the
    same phase of the loop."""
    ref = reference_index(demos) if reference is None else reference
    if features == "joints":
        return demos.align(reference=ref)
    if features != "relative":
        raise ValueError(f"align: expected features 'joints' or 'relative', got {features!r}")
    if demos.contexts is None or demos.context_dim != 3:
        raise ValueError("align: relative features need (M, 3) can positions as contexts")
    w = ALIGN_JOINT_WEIGHT
    feats = []
    for q, c in zip(demos.trajectories, demos.contexts):
        x = robot.end_effector(torch.as_tensor(np.array(q)))[0].numpy() - c
        feats.append(np.hstack([x, w * q]))
    aligned = Demonstrations(feats, names=demos.names).align(reference=ref)
    q = [t[:, 3:] / w for t in aligned.trajectories]
    return Demonstrations(q, demos.contexts, demos.names, demos.metadata)


def fit_model(cfg_or_demos, robot: Robot, contexts, waypoints: int = 64, align_smooth: float = 3.0, bandwidth: float = 0.1,
              cov_floor: float = 0.01, features: str = "relative", dtype=torch.float64, device="cpu") -> DemonstrationModel:
    """Demonstrations -> DTW alignment -> smoothing -> N waypoints -> distribution conditioned
    on ``contexts`` (B, 3) (eq. 9). The loop phase is the reference demonstration's (its time
    axis is the aligned one)."""
    demos = cfg_or_demos if isinstance(cfg_or_demos, Demonstrations) else load_demos(cfg_or_demos)
    demos.check_dof(robot.dof, robot.name)
    ref = reference_index(demos)
    meta = demos.metadata
    T = demos.lengths[ref]
    loop = (meta["loop_start"][ref] / (T - 1), meta["loop_end"][ref] / (T - 1)) if "loop_start" in meta else (0.0, 1.0)
    aligned = align_demos(demos, robot, features, ref).smooth(align_smooth).resample(waypoints)
    dist = TrajectoryDistribution(robot, aligned, bandwidth=bandwidth, cov_floor=cov_floor, dtype=dtype, device=device)
    ctx = torch.as_tensor(np.asarray(contexts, dtype=np.float64), dtype=dtype, device=device).reshape(-1, 3)
    return DemonstrationModel(aligned, dist, dist.condition(ctx), loop)



def _plan_batches(robot, cfg_planner, init, scene_list, cond, batch: int, record: bool):
    """Plan B problems in chunks of ``batch``; returns one PlanResult for all (histories padded)."""
    B = init.shape[0]
    parts = []
    for s in range(0, B, batch):
        e = min(B, s + batch)
        scene = scene_list[0].scene if len(scene_list) == 1 else Scene.stack([sd.scene for sd in scene_list[s:e]])
        parts.append(Planner(robot, cfg_planner).plan(init[s:e], scene, cond[s:e], record=record))
    return PlanResult.concat(parts)


def build_problems(cfg, robot: Robot, dtype, device):
    """The experiment's problems: (model, contexts (B, 3), scene descriptions, initial
    trajectories (B, N, 7): the conditional means)."""
    demos = load_demos(cfg.demos)
    sc = cfg.panda_scene
    kind = enum_value(sc.kind)
    vox = cfg.voxel
    fit = dict(waypoints=cfg.waypoints, align_smooth=cfg.align_smooth, bandwidth=cfg.bandwidth, cov_floor=cfg.cov_floor,
               features=cfg.align_features, dtype=dtype)
    if kind == "random":
        model = fit_model(demos, robot, [list(sc.can_low)], **fit)
        contexts, cond, scenes = random_scenes(sc, robot, model.dist, model.loop, vox, cfg.seed, dtype)
        model = DemonstrationModel(model.demos, model.dist, cond, model.loop)
    else:
        model = fit_model(demos, robot, [list(sc.can)], **fit)
        contexts = np.asarray([list(sc.can)], dtype=np.float64)
        scenes = [shipped_scene(sc, vox, dtype)]
    init = model.cond.mean_q.to(device=device, dtype=dtype).contiguous()
    return model, contexts, scenes, init


def run(cfg, out: Path, progress: bool = True) -> dict:
    """Run the disentangling experiment described by ``cfg`` (a :class:`DisentangleConfig` or its
    DictConfig) and write metrics.json, trajectory.npz, run.rrd and figures into ``out``."""
    t_start = time.perf_counter()
    out, dtype, device = runner.prepare_run(cfg, out)
    timing = timing_config(cfg)
    robot = Robot.builtin("panda", finger_opening=cfg.finger_opening)
    model, contexts, scenes, init = build_problems(cfg, robot, dtype, device)
    kind = enum_value(cfg.panda_scene.kind)
    main, methods = runner.compared_methods(cfg)
    results, metrics, init_met = _plan_and_measure(cfg, robot, model, contexts, scenes, init, methods, progress)

    out_metrics = {
        **runner.run_header(cfg, main, kind),
        "loop_phase": list(model.loop),
        "contexts": contexts.tolist(),
        "obstacles": [sd.info for sd in scenes] if len(scenes) > 1 else scenes[0].info,
        "spheres": {"can": [len(sd.can_spheres[1]) for sd in scenes], "obstacles": [len(sd.obstacle_spheres[1]) for sd in scenes]},
    }
    if model.cond.batch_size == 1:
        out_metrics.update(_single_problem_metrics(metrics, init_met, main))
    else:
        _batch_metrics(out, out_metrics, cfg, metrics, init_met, main, [sd.info["layout"] for sd in scenes])

    extra = {"loop_phase": np.asarray(model.loop), "contexts": np.asarray(contexts), "mean_ee": to_numpy(model.cond.mean_ee),
             "var_max_ee": to_numpy(model.cond.var_max_ee)}
    runner.write_trajectories(out / "trajectory.npz", robot, results, main, extra)
    if timing.enabled:
        out_metrics["timed"] = runner.write_timed_plans(out, robot, results, scenes[0].scene, timing)
    if cfg.figures:
        _write_figures(out, robot, model, scenes[0], results, metrics, kind, contexts[0])
    if cfg.rerun:
        _write_recording(out / "run.rrd", robot, model, scenes[0], results)
    return runner.finish(out, out_metrics, t_start)


def _plan_and_measure(cfg, robot: Robot, model: DemonstrationModel, contexts, scenes: list[SceneData], init: Tensor, methods,
                      progress: bool) -> tuple[dict, dict, dict]:
    """Plan with every method (random scenes in chunks of ``panda_scene.batch``) and measure each
    plan (:func:`plan_metrics` and :func:`task_metrics`); also the task metrics of the initial
    trajectories."""
    sc = cfg.panda_scene
    kind = enum_value(sc.kind)
    cond = model.cond
    B = cond.batch_size
    ctx_t = torch.as_tensor(contexts, dtype=init.dtype)
    record = B == 1 and cfg.rerun
    batch = sc.batch if kind == "random" else 1
    full_scene = scenes[0].scene if B == 1 else Scene.stack([sd.scene for sd in scenes])
    success = cfg.success

    def plan(m: str) -> PlanResult:
        return _plan_batches(robot, planner_config(cfg, m), init, scenes, cond, batch, record)

    def measure(res, wall: float) -> dict:
        met = plan_metrics(robot, res, cond, wall)
        met.update(task_metrics(robot, res, model, ctx_t, full_scene, success.winding_min, success.end_tolerance,
                                success.check_resolution))
        return met

    def report(m: str, met: dict, wall: float) -> None:
        print(f"[disentangle] {m:5s} scene={kind} B={B}: success {np.mean(met['success']):.0%}, "
              f"winding {np.median(met['winding_turns']):.2f} turns, collision-free {np.mean(met['collision_free']):.0%}, "
              f"{progress_line(met)}, {wall:.1f} s")

    results, metrics = runner.plan_each(methods, plan, measure, report if progress else None)
    init_met = task_metrics(robot, _as_result(init), model, ctx_t, full_scene, success.winding_min, success.end_tolerance,
                            success.check_resolution)
    return results, metrics, init_met


def _with_end_fraction(m: dict) -> dict:
    """One problem's metrics as scalars, with the share of its deviation after the loop."""
    m = runner.single(m)
    m["deviation_end_fraction"] = m["deviation_end"] / max(m["deviation"], 1e-12)
    return m


def _single_problem_metrics(metrics: dict, init_met: dict, main: str) -> dict:
    """``metrics.json`` of one problem: the main planner's metrics as scalars, the initial
    trajectory's task metrics and, if the other planner ran, its metrics and the tgo/CHOMP ratios."""
    out = _with_end_fraction(metrics[main])
    out["initial"] = runner.single(init_met)
    other = OTHER[main]
    if other in metrics:
        out["comparison"] = {other: _with_end_fraction(metrics[other])}
        t, c = runner.single(metrics["tgo"]), runner.single(metrics["chomp"])
        # None where CHOMP's value vanishes (its smoothness is ~0 once the loop has collapsed to a straight line)
        out["ratios_tgo_over_chomp"] = {
            k: (t[k] / c[k] if c[k] > 1e-9 else None) for k in ("deviation", "deviation_loop", "deviation_end", "smoothness")
        }
    return out


def _batch_metrics(out: Path, out_metrics: dict, cfg, metrics: dict, init_met: dict, main: str, layouts: list[str]) -> None:
    """``metrics.json`` and ``summary.json`` of a batch: per-problem lists, the layouts, and the
    success summary of every planner and of the initial trajectories."""
    out_metrics.update(metrics[main])
    out_metrics["layouts"] = layouts
    summary = {m: task_summary(metrics[m], cfg.success.winding_min, layouts) for m in metrics}
    if OTHER[main] in metrics:
        summary["success_rate_tgo_minus_chomp"] = summary["tgo"]["success_rate"] - summary["chomp"]["success_rate"]
    summary["initial"] = {
        "success_rate": float(np.mean(init_met["success"])),
        "collision_free_rate": float(np.mean(init_met["collision_free_dense"])),
    }
    runner.record_summary(out, out_metrics, summary, metrics, main)


def _as_result(traj: Tensor):
    """A minimal stand-in with ``trajectory`` for :func:`task_metrics` on an unplanned trajectory."""
    return type("Trajectory", (), {"trajectory": traj})()


def _write_figures(out: Path, robot, model: DemonstrationModel, sd: SceneData, results: dict, metrics: dict, kind: str, context) -> None:
    b = 0
    paths = {m: ee_path(robot, r.trajectory[b : b + 1])[0] for m, r in results.items()}
    paths["initial"] = to_numpy(model.cond.mean_ee[b])
    paths = {k: paths[k] for k in ("initial", *results)}
    title = f"scene '{kind}'" + (" (trial 0)" if kind == "random" else "")
    figures.plot_fig8(out / f"fig8_{kind}.png", paths, sd.can, sd.obstacles, context, title)
    runner.write_profile_figures(
        out, kind, results, metrics, to_numpy(model.cond.var_max_ee[b].sqrt()),
        f"TCP deviation from the prediction, scene '{kind}' (loop phase {model.loop[0]:.2f}-{model.loop[1]:.2f})", b,
    )


def _write_recording(path: Path, robot: Robot, model: DemonstrationModel, sd: SceneData, results: dict) -> None:
    from tgo.viz.drawing import COLORS

    def log_scene(rec) -> None:
        rec.log_points(sd.can, "world/pointcloud/can", color=(240, 150, 20, 255), radii=0.002)
        if len(sd.obstacles):
            rec.log_points(sd.obstacles, "world/pointcloud/obstacles", color=COLORS["points"], radii=0.002)
        rec.log_spheres(*sd.can_spheres, entity="world/spheres/can", color=(245, 200, 140, 255))
        if len(sd.obstacle_spheres[1]):
            rec.log_spheres(*sd.obstacle_spheres, entity="world/spheres/obstacles", color=(150, 210, 160, 255))

    demo_ee = ee_path(robot, model.demos.as_tensor(model.cond.mean_q.dtype))
    runner.write_recording(path, "tgo_disentangle", robot, results, demo_ee, model.cond.mean_ee[0], model.cond.cov_ee[0],
                    to_numpy(model.cond.mean_ee[0]), log_scene, n_sigma=2.0)
