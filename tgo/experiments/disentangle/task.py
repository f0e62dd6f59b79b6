"""The rope-disentangling task's success: winding around the can, the dense collision check, joint
limits and the end error of each plan (:func:`task_metrics`), and their summary over a batch.

Example::

    import math, torch
    from tgo.experiments.disentangle.task import winding_turns
    t = torch.linspace(0, 2 * math.pi, 200, dtype=torch.float64)
    circle = torch.stack([t.cos(), t.sin()], -1)[None]      # (1, T, 2) once around the origin
    winding_turns(circle, torch.zeros(1, 2, dtype=torch.float64))   # tensor([1.])
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from tgo.core.trajectory import upsample
from tgo.optim.plan_quality import deviation_profile
from tgo.optim.plan_result import PlanResult
from tgo.robot.robot import Robot
from tgo.scene.collision_check import collision_check
from tgo.scene.scene import Scene
from tgo.experiments.disentangle.demos import DemonstrationModel
from tgo.experiments.metrics import convergence_summary

__all__ = ["phase_masks", "winding_turns", "loop_window", "task_metrics", "task_summary"]


def phase_masks(num_waypoints: int, loop: tuple[float, float]) -> dict[str, np.ndarray]:
    """Boolean masks (N,) of the approach, loop and retreat ("end") waypoints."""
    t = np.linspace(0.0, 1.0, num_waypoints)
    in_loop = (t >= loop[0] - 1e-9) & (t <= loop[1] + 1e-9)
    return {"approach": t < loop[0] - 1e-9, "loop": in_loop, "end": t > loop[1] + 1e-9}


def winding_turns(ee_path: Tensor, axis_xy: Tensor) -> Tensor:
    """Signed angle (in turns) swept by the path's (x, y) around a vertical axis.

    ee_path (B, T, 3) or (B, T, 2); axis_xy (B, 2). Sum of the wrapped angle increments."""
    rel = ee_path[..., :2] - axis_xy[:, None, :]
    ang = torch.atan2(rel[..., 1], rel[..., 0])
    d = torch.diff(ang, dim=1)
    d = torch.remainder(d + math.pi, 2 * math.pi) - math.pi
    return d.sum(1) / (2 * math.pi)


def loop_window(traj: Tensor, loop: tuple[float, float], resolution: int) -> Tensor:
    """The trajectory (B, N, D) upsampled ``resolution`` times, restricted to the loop phase."""
    fine = upsample(traj, resolution)
    t = torch.linspace(0.0, 1.0, fine.shape[1], dtype=torch.float64)
    keep = (t >= loop[0] - 1e-9) & (t <= loop[1] + 1e-9)
    return fine[:, keep]


def task_metrics(robot: Robot, res: PlanResult, model: DemonstrationModel, contexts: Tensor, scene: Scene, winding_min: float = 0.9,
                 end_tolerance: float = 0.05, resolution: int = 10) -> dict:
    """Task success of each problem (lists of length B):

    * ``winding_turns``: angle swept by the TCP's (x, y) around the can axis during the loop
      phase (the trajectory upsampled ``resolution`` times, joint-linear), in turns (absolute);
    * ``collision_free`` / ``min_clearance_m``: the dense check of every body sphere against the
      can's and the obstacles' sphere sets (``resolution`` samples per segment);
    * ``joint_limits_ok``; ``end_error_m``: distance of the final TCP from the predicted
      (conditional mean) end;
    * ``deviation_loop`` / ``deviation_end`` / ``deviation_approach``: Σ‖x_e − E[x_e]‖² (m²) over
      the loop, the retreat after it, and the approach;
    * ``success``: winding ≥ ``winding_min``, collision-free, within limits, end error ≤
      ``end_tolerance``."""
    traj = res.trajectory
    cond = model.cond
    fine = loop_window(traj, model.loop, resolution)
    ee_fine = robot.kinematic_state(fine, validate=False).positions[..., 0, :]
    turns = winding_turns(ee_fine, contexts[:, :2].to(ee_fine)).abs()
    free, clearance = collision_check(robot, scene.to(dtype=traj.dtype), traj, resolution)
    ee = robot.kinematic_state(traj, validate=False).positions[..., 0, :]
    end_err = (ee[:, -1] - cond.mean_ee[:, -1].to(ee)).norm(dim=-1)
    prof = deviation_profile(robot, traj, cond.mean_ee)
    masks = {k: torch.as_tensor(v) for k, v in phase_masks(traj.shape[1], model.loop).items()}
    limits = robot.within_limits(traj).all(-1)
    success = (turns >= winding_min) & free & limits & (end_err <= end_tolerance)
    return {
        "winding_turns": turns.tolist(),
        "success": success.tolist(),
        "deviation_loop": prof[:, masks["loop"]].sum(1).tolist(),
        "deviation_end": prof[:, masks["end"]].sum(1).tolist(),
        "deviation_approach": prof[:, masks["approach"]].sum(1).tolist(),
        "end_error_m": end_err.tolist(),
        "collision_free_dense": free.tolist(),
        "min_clearance_dense_m": clearance.tolist(),
    }


def task_summary(m: dict, winding_min: float, layouts: list[str] | None = None) -> dict:
    """Success rates and medians over a batch of disentangling problems (from :func:`plan_metrics`
    and :func:`task_metrics`), and the success rate per obstacle layout if ``layouts`` is given."""
    med = lambda k: float(np.median(m[k]))
    out = {
        "trials": len(m["success"]),
        "success_rate": float(np.mean(m["success"])),
        "collision_free_rate": float(np.mean(m["collision_free"])),
        "winding_ok_rate": float(np.mean(np.asarray(m["winding_turns"]) >= winding_min)),
        "joint_limits_ok_rate": float(np.mean(m["joint_limits_ok"])),
        "winding_turns_median": med("winding_turns"),
        "deviation_loop_median": med("deviation_loop"),
        "deviation_end_median": med("deviation_end"),
        "end_error_m_median": med("end_error_m"),
        "smoothness_median": med("smoothness"),
        "min_clearance_m_median": med("min_clearance_m"),
        **convergence_summary(m),
        "wall_time_s": m["wall_time_s"],
    }
    if layouts is not None:
        for lay in sorted(set(layouts)):
            sel = [i for i, l in enumerate(layouts) if l == lay]
            out[f"success_rate_{lay}"] = float(np.mean([m["success"][i] for i in sel]))
            out[f"trials_{lay}"] = len(sel)
    return out
