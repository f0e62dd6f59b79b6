"""Tune θ = [λ_smooth, λ_obs, λ_demo, λ_man] by CMA-ES on obstacle-avoiding demonstrations
(paper Sec. III-D, Algorithm 1, eq. 31), as a Hydra app. Schema: tgo/experiments/tune_config.py.

    python scripts/tune.py                                  # the shipped planar avoidance set
    python scripts/tune.py seed=2 popsize=8 generations=16 space=joint
    python scripts/tune.py dataset=my_avoidance.npz fixed=obs fixed_value=500

Writes into the Hydra run dir (``outputs/tune/<time>`` unless ``hydra.run.dir=...``):

* ``tuned_weights.yaml`` (keys smooth, obs, demo, man) and the same file as
  ``weights/tuned.yaml``, so the planar experiment runs with the tuned weights by
      python scripts/planar.py --config-dir <run dir> weights=tuned
* ``metrics.json``: L_history (best L of each generation), best_so_far, theta_best, best_L,
  L_theta_star (L of the expert's own weights θ*, same planner, same scenes), heldout_L,
  heldout_L_theta_star, their ratios, evaluations, penalties, wall_time_s, ...;
* ``convergence.png``: best L per generation against L(θ*);
* ``tuning.rrd``: Rerun recording, per scene the obstacle, the demonstration and the plans with
  θ̂ and θ* (``rerun tuning.rrd``);
* ``checkpoint.json``: the CMA-ES state after every generation. Running the same command with
  the same ``hydra.run.dir`` again resumes an interrupted tuning from its last generation
  (``checkpoint=null`` turns this off).
"""

from __future__ import annotations

import enum
import json
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import tgo
from tgo.experiments.tune_config import register, tuning_config
from tgo.planner_config import TERM_NAMES
from tgo.avoidance import AvoidanceSet
from tgo.tuning import tune
from tgo.tuning_objective import Objective

register()
CONF = str(Path(__file__).resolve().parents[1] / "conf")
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
    path = Path(cfg.dataset) if cfg.dataset else tgo.data_path("planar_avoidance.npz")
    data = AvoidanceSet.load(path)
    robot = tgo.Robot.builtin(data.robot)
    p = cfg.planner
    planner_cfg = data.planner_config(
        step=_v(p.step), iterations=p.iterations, tolerance=p.tolerance, gradient_tolerance=p.gradient_tolerance,
        subsamples=p.subsamples, gradient=_v(p.gradient), max_backtracks=p.max_backtracks,
    )
    guide = data.guide(robot)
    space = _v(cfg.space)
    splits = ["train"] + (["heldout"] if cfg.heldout and (data.split == "heldout").any() else [])
    objectives = {
        s: Objective(robot, planner_cfg, guide, d.demos, d.scenes(), space=space, penalty=cfg.penalty)
        for s, d in ((s, data.subset(s)) for s in splits)
    }
    tcfg = tuning_config(cfg)
    ckpt = out / cfg.checkpoint if cfg.checkpoint else None
    result = tune(objectives["train"], tcfg, checkpoint=ckpt, progress=cfg.progress)

    theta_star = data.theta_star if np.isfinite(data.theta_star).all() else None
    theta_mean = np.asarray(result.mean_history[-1])  # CMA-ES's final mean, for comparison
    # rows: θ̂, CMA-ES mean, θ* (if known); one batched call per split
    thetas = [result.theta_best, theta_mean] + ([theta_star] if theta_star is not None else [])
    evals = {s: o.evaluate(np.stack(thetas)) for s, o in objectives.items()}
    tr = evals["train"]
    ks = 2  # row of θ*
    metrics: dict = {
        "dataset": str(path),
        "space": space,
        "fixed": tcfg.fixed,
        "searched": tcfg.searched,
        "bounds": {k: list(v) for k, v in tcfg.bounds.items() if k in tcfg.searched},
        "L_history": result.L_history,
        "best_so_far": result.best_so_far,
        "mean_history": result.mean_history,
        "sigma_history": result.sigma_history,
        "theta_best": [float(x) for x in result.theta_best],
        "weights_best": dict(zip(TERM_NAMES, map(float, result.theta_best))),
        "best_L": result.best_L,
        "L_theta_best_recomputed": float(tr.L[0]),
        "L_per_demo": tr.per_demo[0].tolist(),
        "theta_star": None if theta_star is None else [float(x) for x in theta_star],
        "L_theta_star": None if theta_star is None else float(tr.L[ks]),
        "L_theta_star_per_demo": None if theta_star is None else tr.per_demo[ks].tolist(),
        "theta_mean": [float(x) for x in theta_mean],
        "L_theta_mean": float(tr.L[1]),
        "paper_theta": PAPER_THETA,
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
        metrics["collision_free_heldout"] = ho.collision_free[0].tolist()
        if theta_star is not None:
            metrics["ratio_heldout"] = float(ho.L[0]) / float(ho.L[ks])
            metrics["ratio_heldout_mean"] = float(ho.L[1]) / float(ho.L[ks])
    else:
        metrics["heldout_L"] = metrics["heldout_L_theta_star"] = None

    header = (f"θ tuned by scripts/tune.py on {path.name} (space {space}, fixed {tcfg.fixed}, seed {tcfg.seed});\n"
              f"L(θ̂) = {result.best_L:.6g} after {result.evaluations} evaluations. Use it with\n"
              f"  python scripts/planar.py --config-dir {out} weights=tuned")
    text = _weights_yaml(result.theta_best, header)
    (out / "tuned_weights.yaml").write_text(text)
    (out / "weights").mkdir(exist_ok=True)
    (out / "weights" / "tuned.yaml").write_text(text)
    if cfg.figures:
        from tgo.figures import plot_convergence

        ref = {} if metrics["L_theta_star"] is None else {"L(θ*)": metrics["L_theta_star"]}
        plot_convergence(out / "convergence.png", {"best of generation": np.array(result.L_history),
                                                   "best so far": np.array(result.best_so_far)},
                         ylabel="L(θ), eq. 31", reference=ref, xlabel="generation")
    if cfg.rerun:
        _write_recording(out / "tuning.rrd", robot, data, guide, evals, splits, theta_star is not None, result)
    metrics["total_wall_time_s"] = time.perf_counter() - t_start
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _ee(robot, q) -> np.ndarray:
    return robot.kinematics(torch.as_tensor(q), validate=False).positions[..., 0, :].detach().cpu().numpy()


def _write_recording(path: Path, robot, data: AvoidanceSet, guide, evals: dict, splits, has_star: bool, result) -> None:
    from tgo.recording import Recording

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
                if has_star:
                    rec.log_path("theta_star", _ee(robot, ev.trajectories[2, i]), entity=f"{root}/theta_star",
                                 color=(30, 80, 220, 255))
        rec.log_costs("tuning", {"best_of_generation": np.array(result.L_history), "best_so_far": np.array(result.best_so_far)},
                      plot="L(θ) per generation")


@hydra.main(version_base="1.3", config_path=CONF, config_name="tune")
def main(cfg: DictConfig) -> None:
    out = Path(HydraConfig.get().runtime.output_dir)
    m = run(cfg, out)
    star = m.get("L_theta_star")
    extra = f", L(θ*) = {star:.5g} (ratio {m['ratio_train']:.3f})" if star else ""
    if m.get("heldout_L") is not None and m.get("ratio_heldout") is not None:
        extra += f"; held-out ratio {m['ratio_heldout']:.3f}"
    print(f"[tune] θ̂ = {np.round(m['theta_best'], 4).tolist()}, L(θ̂) = {m['best_L']:.5g}{extra}; "
          f"{m['evaluations']} evaluations, {m['penalties']} penalised, {m['wall_time_s']:.1f} s; wrote {out}")


if __name__ == "__main__":
    main()
