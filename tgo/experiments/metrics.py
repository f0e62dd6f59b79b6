"""The experiments' metrics: path quality and convergence of a plan (:func:`plan_metrics`, every
experiment) and the summaries of a batch. The rope-disentangling task's own success metric is
:func:`tgo.experiments.disentangle.task.task_metrics`.

Example::

    from tgo.experiments.metrics import plan_metrics, progress_line
    met = plan_metrics(robot, result, guide, wall=0.5)     # lists of length B
    print(progress_line(met))                              # "iterations median 16 (max 16), 1 converged"
"""

from __future__ import annotations


import numpy as np
import torch

from tgo.optim.plan_quality import deviation_profile, phase_thirds, smoothness, third_ratio
from tgo.optim.plan_result import PlanResult
from tgo.robot.robot import Robot

__all__ = [
    "plan_metrics",
    "convergence_summary",
    "progress_line",
    "planar_summary",
]


# ====================================================================== path quality and convergence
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


def planar_summary(m: dict) -> dict:
    """Rates and medians over a batch of planar problems (from :func:`plan_metrics`)."""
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
