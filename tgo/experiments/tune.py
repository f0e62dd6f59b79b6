"""The weight-tuning experiment behind ``scripts/tune.py``: CMA-ES (paper Sec. III-D, Algorithm 1,
eq. 31) on an avoidance set (:class:`tgo.tuning.avoidance.AvoidanceSet`, a ``.npz``), with the report
that judges it: L of the tuned point on the training and the held-out scenes, beside L of the
set's expert weights θ* (where the set has them) and of the experiments' default configuration
(``default_weights``, the planner settings of the set), which parameters the data determine
(:func:`tgo.tuning.report.sensitivity`), what ended on a bound, and optionally a grid over the
box on the held-out scenes (:func:`tgo.tuning.report.grid_search`).

Example::

    python scripts/tune.py dataset=tgo/data/planar_avoidance_independent.npz search=margins grid=3
    # metrics.json: heldout_L, heldout_L_default, ratio_heldout_default, ratio_heldout_grid, on_bound, sensitivity
"""

from __future__ import annotations

import dataclasses
import enum
import json
import time
from pathlib import Path

import numpy as np
import torch

from tgo.tuning.avoidance import AvoidanceSet
from tgo.core.package_data import data_path
from tgo.optim.planner_config import TERM_NAMES
from tgo.robot.robot import Robot
from tgo.tuning.tuner import tune
from tgo.tuning.objective import Objective
from tgo.tuning.report import grid_search, sensitivity
from tgo.tuning.space import SearchSpace
from tgo.experiments.tune_config import tuning_config

__all__ = ["run", "PAPER_THETA"]

PAPER_THETA = [3.9, 0.15, 0.85, 0.15]  # Osa et al. 2017, Sec. IV-A


def _v(x):
    return x.value if isinstance(x, enum.Enum) else x


def _weights_yaml(theta, header: str) -> str:
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [f"{name}: {float(v)!r}" for name, v in zip(TERM_NAMES, theta)]
    return "\n".join(lines) + "\n"


def run(cfg, out: Path) -> dict:
    """Tune on ``cfg.dataset`` and write the outputs into ``out``; returns the metrics."""
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    path = Path(cfg.dataset) if cfg.dataset else data_path("planar_avoidance.npz")
    data = AvoidanceSet.load(path)
    robot = Robot.builtin(data.robot)
    p = cfg.planner
    planner_cfg = data.planner_config(
        step=_v(p.step), iterations=p.iterations, tolerance=p.tolerance, gradient_tolerance=p.gradient_tolerance,
        subsamples=p.subsamples, gradient=_v(p.gradient), max_backtracks=p.max_backtracks, compile=p.compile,
    )
    guide = data.guide(robot)
    space = _v(cfg.space)
    splits = ["train"] + (["heldout"] if cfg.heldout and (data.split == "heldout").any() else [])
    objectives = {
        s: Objective(robot, planner_cfg, guide, d.demos, d.scenes(), space=space, penalty=cfg.penalty,
                     collision_weight=float(cfg.collision_weight))
        for s, d in ((s, data.subset(s)) for s in splits)
    }
    tcfg = tuning_config(cfg)
    ckpt = out / cfg.checkpoint if cfg.checkpoint else None
    result = tune(objectives["train"], tcfg, checkpoint=ckpt, progress=cfg.progress)

    theta_star = data.theta_star if np.isfinite(data.theta_star).all() else None
    theta_mean = np.asarray(result.mean_history[-1])  # CMA-ES's final mean, for comparison
    default = np.asarray([float(x) for x in cfg.default_weights])
    settings = result.settings_best
    # rows: θ̂ (with its settings), CMA-ES mean, the default configuration, θ* (if known); one batched call per split
    thetas = np.stack([result.theta_best, theta_mean, default] + ([theta_star] if theta_star is not None else []))
    row_settings = {n: [v, v, getattr(planner_cfg, n)] + ([getattr(planner_cfg, n)] if theta_star is not None else [])
                    for n, v in settings.items()}
    evals = {s: o.evaluate(thetas, settings=row_settings or None) for s, o in objectives.items()}
    tr = evals["train"]
    kd, ks = 2, 3  # rows of the default configuration and of θ*
    final_space = SearchSpace.from_dict(result.space)
    report = sensitivity(objectives["train"], final_space, result.values_best)
    metrics: dict = {
        "dataset": str(path),
        "space": space,
        "fixed": tcfg.fixed,
        "searched": tcfg.searched,
        "bounds": {k: list(v) for k, v in tcfg.bounds.items() if k in tcfg.searched},
        "scales": {p.name: p.scale for p in tcfg.space.parameters},
        "final_bounds": {n: [v["low"], v["high"]] for n, v in result.space["parameters"].items()},
        "L_history": result.L_history,
        "best_so_far": result.best_so_far,
        "mean_history": result.mean_history,
        "sigma_history": result.sigma_history,
        "theta_best": [float(x) for x in result.theta_best],
        "weights_best": dict(zip(TERM_NAMES, map(float, result.theta_best))),
        "values_best": result.values_best,
        "settings_best": settings,
        "best_L": result.best_L,
        "L_theta_best_recomputed": float(tr.L[0]),
        "L_per_demo": tr.per_demo[0].tolist(),
        "theta_star": None if theta_star is None else [float(x) for x in theta_star],
        "L_theta_star": None if theta_star is None else float(tr.L[ks]),
        "L_theta_star_per_demo": None if theta_star is None else tr.per_demo[ks].tolist(),
        "theta_mean": [float(x) for x in theta_mean],
        "L_theta_mean": float(tr.L[1]),
        "default_weights": default.tolist(),
        "default_settings": {n: getattr(planner_cfg, n) for n in settings},
        "L_default": float(tr.L[kd]),
        "ratio_train_default": float(tr.L[0]) / float(tr.L[kd]),
        "paper_theta": PAPER_THETA,
        "on_bound": result.on_bound,
        "widenings": result.widenings,
        "sensitivity": report,
        "final_std": result.final_std,
        "evaluations": result.evaluations,
        "generations": result.generations,
        "popsize": tcfg.popsize,
        "penalties": result.penalties,
        "penalties_history": result.penalties_history,
        "plan_errors": result.errors,
        "resumed_from": result.resumed_from,
        "stop": result.stop,
        "wall_time_s": result.wall_time_s,
        "planner": {k: _v(v) for k, v in vars(planner_cfg).items() if k != "weights"},
        "collision_free_train": tr.collision_free[0].tolist(),
        "collision_weight": float(cfg.collision_weight),
        "distance_train": float(tr.distance[0].sum()),  # eq. 31 alone, without the penetration term
        "penetration_train_m": tr.penetration[0].tolist(),
        "collision_free_train_default": tr.collision_free[kd].tolist(),
    }
    if theta_star is not None:
        metrics["ratio_train"] = result.best_L / float(tr.L[ks])
        metrics["ratio_train_mean"] = float(tr.L[1]) / float(tr.L[ks])
    if "heldout" in evals:
        ho = evals["heldout"]
        metrics["heldout_L"] = float(ho.L[0])
        metrics["heldout_L_per_demo"] = ho.per_demo[0].tolist()
        metrics["heldout_L_theta_star"] = None if theta_star is None else float(ho.L[ks])
        metrics["heldout_L_theta_mean"] = float(ho.L[1])
        metrics["heldout_L_default"] = float(ho.L[kd])
        metrics["ratio_heldout_default"] = float(ho.L[0]) / float(ho.L[kd])
        metrics["collision_free_heldout"] = ho.collision_free[0].tolist()
        metrics["collision_free_heldout_default"] = ho.collision_free[kd].tolist()
        metrics["distance_heldout"] = float(ho.distance[0].sum())
        metrics["distance_heldout_default"] = float(ho.distance[kd].sum())
        metrics["penetration_heldout_m"] = ho.penetration[0].tolist()
        if theta_star is not None:
            metrics["ratio_heldout"] = float(ho.L[0]) / float(ho.L[ks])
            metrics["ratio_heldout_mean"] = float(ho.L[1]) / float(ho.L[ks])
        if cfg.grid > 1:
            grid = grid_search(objectives["heldout"], final_space, int(cfg.grid))
            metrics["grid"] = grid.to_dict()
            metrics["ratio_heldout_grid"] = float(ho.L[0]) / grid.best_L
    else:
        metrics["heldout_L"] = metrics["heldout_L_theta_star"] = None

    header = (f"θ tuned by scripts/tune.py on {path.name} (space {space}, fixed {tcfg.fixed}, seed {tcfg.seed});\n"
              f"L(θ̂) = {result.best_L:.6g} after {result.evaluations} evaluations. Use it with\n"
              f"  python scripts/planar.py --config-dir {out} weights=tuned"
              + "".join(f" tgo.{n}={v!r}" for n, v in settings.items()))
    text = _weights_yaml(result.theta_best, header)
    (out / "tuned_weights.yaml").write_text(text)
    (out / "weights").mkdir(exist_ok=True)
    (out / "weights" / "tuned.yaml").write_text(text)
    tuned_cfg = dataclasses.replace(planner_cfg, weights=result.weights, **settings)
    (out / "tuned.yaml").write_text(tuned_cfg.to_yaml(f"the set's planner settings with the tuned values, for tgo plan --config\n{header}",
                                                       changed_only=False))
    if cfg.figures:
        from tgo.viz.figures import plot_convergence

        ref = {"default": metrics["L_default"]}
        if metrics["L_theta_star"] is not None:
            ref["L(θ*)"] = metrics["L_theta_star"]
        plot_convergence(out / "convergence.png", {"best of generation": np.array(result.L_history),
                                                   "best so far": np.array(result.best_so_far)},
                         ylabel="L(θ), eq. 31", reference=ref, xlabel="generation")
    if cfg.rerun:
        _write_recording(out / "tuning.rrd", robot, data, guide, evals, splits, theta_star is not None, result)
    metrics["total_wall_time_s"] = time.perf_counter() - t_start
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _ee(robot, q) -> np.ndarray:
    return robot.kinematic_state(torch.as_tensor(q), validate=False).positions[..., 0, :].detach().cpu().numpy()


def _write_recording(path: Path, robot, data: AvoidanceSet, guide, evals: dict, splits, has_star: bool, result) -> None:
    from tgo.viz.recording import Recording

    with Recording(path, application_id="tgo_tune", recording_name="weight tuning") as rec:
        rec.log_demonstrations(_ee(robot, data.guide_demos), entity="world/guide_demos")
        rec.log_distribution(guide.mean_ee[0], guide.cov_ee[0])
        for s in splits:
            sub = data.subset(s)
            ev = evals[s]
            for i in range(len(sub)):
                root = f"world/{s}/{i}"
                valid = sub.radii[i] >= 0
                rec.log_spheres(sub.centers[i][valid], sub.radii[i][valid], entity=f"{root}/obstacles")
                rec.log_path("demonstration", _ee(robot, sub.demos[i]), entity=f"{root}/demonstration", color=(0, 0, 0, 255))
                rec.log_path("tgo", _ee(robot, ev.trajectories[0, i]), entity=f"{root}/tuned")
                rec.log_path("default", _ee(robot, ev.trajectories[2, i]), entity=f"{root}/default", color=(120, 120, 120, 255))
                if has_star:
                    rec.log_path("theta_star", _ee(robot, ev.trajectories[3, i]), entity=f"{root}/theta_star",
                                 color=(30, 80, 220, 255))
        rec.log_costs("tuning", {"best_of_generation": np.array(result.L_history), "best_so_far": np.array(result.best_so_far)},
                      plot="L(θ) per generation")
