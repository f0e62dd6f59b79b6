"""What ``tgo plan`` writes: ``metrics.json`` (with the per-seed report and the timing),
``trajectory.npz``, ``trajectory.csv`` and the ROS bags of the timed trajectory
(:mod:`tgo.timing.export`), and ``plan.rrd``.

Example::

    written = write_outputs(folder, robot, aligned, cond, obstacles, on_cpu(result), metrics, timed)
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

OUTPUT_FILES = ("trajectory.npz", "trajectory.csv", "metrics.json", "plan.rrd")


def plan_output_files() -> tuple[str, ...]:
    """What ``tgo plan`` writes: :data:`OUTPUT_FILES` and, where rosbags is installed, the two bags."""
    from tgo.timing.ros_trajectory import BAG_NAMES, rosbags_available

    return OUTPUT_FILES + (tuple(BAG_NAMES.values()) if rosbags_available() else ())


def seed_report(ms, best: int, result=None) -> dict:
    """Which seed was kept, why, and every seed's status, final cost and checks (for metrics.json
    and stdout). ``ms`` a MultiStartResult of one problem, or None with the single ``result``."""
    res = result if ms is None else ms.all
    rows = range(1) if ms is None else [ms.index(0, s) for s in range(ms.seeds)]
    per_seed = [{"seed": s, "status": res.status_names[r], "cost": float(res.cost[r, -1]),
                 "iterations": int(res.iterations[r]), "collision_free": bool(res.collision_free[r]),
                 "within_limits": bool(res.within_limits[r])} for s, r in enumerate(rows)]
    feasible = ms is None or bool(ms.feasible[0])
    rule = ("the lowest final cost among the collision-free seeds within the limits" if feasible
            else "no seed is collision-free within the limits: the lowest final cost")
    return {"kept": int(best), "rule": rule, "per_seed": per_seed}


def on_cpu(result):
    """A PlanResult with every tensor moved to the CPU (for the output files)."""
    moved = {}
    for f in dataclasses.fields(result):
        v = getattr(result, f.name)
        if hasattr(v, "cpu"):
            v = v.cpu()
        elif isinstance(v, dict):
            v = {k: t.cpu() for k, t in v.items()}
        moved[f.name] = v
    return type(result)(**moved)


def plan_metrics(args, robot, demos, context, obstacles, cfg, result, cond, warnings, plan_s, total_s, timed, check) -> dict:
    import torch

    from tgo.cli.timing import timing_metrics

    from tgo.optim.plan_quality import smoothness

    traj = result.trajectory
    ee, _ = robot.end_effector(traj[0])
    dev = (ee - cond.mean_ee[0]).norm(dim=-1)
    return {
        "collision_free": bool(result.collision_free[0]),
        "within_limits": bool(result.within_limits[0]),
        "min_clearance_m": None if not any(v for v in obstacles.count.values()) else float(result.min_clearance[0]),
        "backed_off": bool(result.backed_off[0]),
        "status": result.status_names[0],
        "converged": bool(result.converged[0]),
        "iterations": int(result.iterations[0]),
        "evaluations": int(result.evaluations[0]),
        "cost_initial": float(result.cost[0, 0]),
        "cost_final": float(result.cost[0, -1]),
        "costs_final": {k: float(v[0, -1]) for k, v in result.term_costs.items()},
        "smoothness": float(smoothness(traj)[0]),
        "ee_deviation_from_mean_m": {"max": float(dev.max()), "mean": float(dev.mean()),
                                     **{f"mean_{part}_third": float(d.mean()) for part, d in
                                        zip(("first", "middle", "last"), torch.tensor_split(dev, 3))}},
        "plan_time_s": plan_s,
        "total_time_s": total_s,
        "duration_s": timed.duration,
        "timing": timing_metrics(timed, check),
        "robot": {"name": robot.name, "dof": robot.dof, "joint_names": robot.joint_names,
                  "end_effector": robot.end_effector_link, "body_spheres": robot.num_body_spheres},
        "demonstrations": {"count": demos.num_demos, "lengths": list(demos.lengths), "names": list(demos.names),
                           "context_dim": demos.context_dim, "align": args.align,
                           "durations_s": demos.metadata.get("durations_s")},
        "context": None if context is None else context.tolist(),
        "obstacles": obstacles.count,
        "device": args.device,
        "seeds": {"count": args.seeds, "scale_rad": args.seed_scale, "random_seed": args.random_seed},
        "planner": {"method": cfg.method.value, "waypoints": int(traj.shape[1]), "iterations_budget": cfg.iterations,
                    "weights": dataclasses.asdict(cfg.weights), "cost_scale": cfg.cost_scale.value, "gradient": cfg.gradient.value, "step": cfg.step.value,
                    "tolerance": cfg.tolerance, "gradient_tolerance": cfg.gradient_tolerance},
        "warnings": warnings,
    }


def write_outputs(folder: Path, robot, aligned, cond, obstacles, result, metrics, timed) -> list[str]:
    """Write every output of a plan into ``folder``; returns the names written."""
    from tgo.timing.export import write_timed
    from tgo.viz.drawing import COLORS
    from tgo.viz.recording import Recording
    from tgo.viz.timed_recording import log_timed

    extra = {"mean_q": cond.mean_q[0].numpy(), "initial": result.initial[0].numpy(),
             "collision_free": np.array(bool(result.collision_free[0]) and metrics["timing"]["check"]["collision_free"])}
    written = write_timed(folder, robot, timed, extra)
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    with Recording(folder / "plan.rrd", application_id="tgo_plan", recording_name=f"tgo plan ({robot.name})") as rec:
        demo_ee = robot.end_effector(aligned.as_tensor())[0]
        rec.log_demonstrations(demo_ee)
        rec.log_distribution(cond.mean_ee[0], cond.cov_ee[0], n_sigma=2.0)
        for i, pts in enumerate(obstacles.clouds):
            rec.log_points(pts, f"world/pointcloud/{i}", color=COLORS["points"], radii=0.002)
        rec.log_scene(obstacles.scene)
        rec.log_path("initial", robot.end_effector(result.initial[0])[0])
        name = metrics["planner"]["method"]
        rec.log_plan(name, robot, result, final_entity=f"world/paths/{name}")
        log_timed(rec, name, robot, timed)
    return [*written, "metrics.json", "plan.rrd"]
