"""Generate the planar obstacle-avoidance set for weight tuning (paper Sec. III-D / IV-A), shipped
as tgo/data/planar_avoidance.npz.

The paper tunes θ on four demonstrations, each recorded in a scene with a different obstacle
position. No human data is at hand, so the "expert" is the tgo planner itself with hidden weights
θ* (stored in the file as ``theta_star``), plus a small smooth noise:

* guide: the shipped planar demonstrations (tgo/data/planar_demos.npz), DTW-aligned, smoothed
  (σ = 3 samples) and resampled to N = 40 waypoints; their mean is every plan's initial trajectory;
* scenes: one circle (r = 0.1 m) per scene that intrudes by ``depth`` ∈ [5, 8] cm from outside
  (radially, away from the base) into the demo mean's end-effector path at phase ``phase``. The
  phases are stratified over [0.2, 0.8]: strata 0, 2, 4, 6 give the 4 training scenes, strata
  1, 3, 5, 7 the 4 held-out scenes, each drawn uniformly in its stratum;
* expert: the tgo planner with θ* and the settings in ``settings['planner']`` (N = 40 waypoints,
  ``subsamples=2``, otherwise the defaults: the LM step with exact gradients, run to
  convergence), from the demo mean. The tuner plans with the same settings (it reads them from
  the file), so L(θ) compares converged plans, which move smoothly with the weights (a plan cut
  off at an iteration cap moves by more than the noise when a weight changes by 1 %). A drawn
  scene is kept only if (a) the expert's plan is collision-free and converged, (b) the
  obstacle matters (the plan moves by more than 1 cm in L against the plan in a free scene) and
  (c) changing any weight by ±2 % moves the expert's plan by at most ``stable_tol`` (4 mm) in L
  (eq. 31, EE space); rejected draws are counted in ``settings['rejected_draws']``;
* noise: Σ_{k=1..3} a_k sin(kπt) per joint (zero at start and goal, smooth in time), a_k ~ N(0, 1),
  scaled so that the RMS end-effector displacement is ``noise_ee_rms`` (4 mm).

    python scripts/make_planar_avoidance.py              # writes tgo/data/planar_avoidance.npz
    python scripts/make_planar_avoidance.py --out x.npz --seed 3
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch

import tgo
from tgo.tuning.avoidance import AvoidanceSet, planner_config_to_dict
from tgo.tuning.objective import trajectory_distance

THETA_STAR = [1.0, 500.0, 0.03, 0.05]  # [smooth, obs, demo, man]; the planar defaults are [1, 1000, 0.1, 0]
WAYPOINTS = 40
PLANNER = {"method": "tgo", "subsamples": 2}
ALIGN_SMOOTH = 3.0
COV_FLOOR = 0.01
RADIUS = 0.1
DEPTH = (0.05, 0.08)
PHASES = (0.2, 0.8)
NOISE_EE_RMS = 0.004
STABLE_TOL = 0.004  # L units (m·time), per scene, for a ±2 % weight change
STABLE_REL = 0.02


def build_guide(robot):
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().smooth(ALIGN_SMOOTH).resample(WAYPOINTS)
    q = demos.as_tensor(torch.float64)
    return q, tgo.TrajectoryDistribution(robot, q, cov_floor=COV_FLOOR).condition()


def at_phase(path: torch.Tensor, phase: float) -> torch.Tensor:
    s = phase * (path.shape[0] - 1)
    i = min(int(s), path.shape[0] - 2)
    a = s - i
    return (1 - a) * path[i] + a * path[i + 1]


def obstacle(mean_ee: torch.Tensor, phase: float, depth: float) -> torch.Tensor:
    """Centre of a circle of RADIUS intruding by ``depth`` into the path at ``phase``, from outside."""
    x = at_phase(mean_ee, phase)
    return x + x / x.norm() * (RADIUS - depth)


def smooth_noise(robot, traj: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """traj (N, D) plus Σ_k a_k sin(kπt) per joint, scaled to NOISE_EE_RMS in EE displacement."""
    N, D = traj.shape
    t = np.linspace(0.0, 1.0, N)
    basis = np.stack([np.sin(k * math.pi * t) for k in (1, 2, 3)], 1)  # (N, 3)
    a = rng.standard_normal((3, D))
    dq = torch.as_tensor(basis @ a, dtype=traj.dtype)
    ee = lambda q: robot.kinematic_state(q, validate=False).positions[..., 0, :]
    scale = 1e-3
    for _ in range(3):  # nearly linear at mm scale; a few fixed-point steps settle the amplitude
        rms = float((ee(traj + scale * dq) - ee(traj)).norm(dim=-1).pow(2).mean().sqrt())
        scale *= NOISE_EE_RMS / rms
    out = traj + scale * dq
    out[0], out[-1] = traj[0], traj[-1]
    return out


def make(seed: int = 4) -> AvoidanceSet:
    torch.set_num_threads(1)
    robot = tgo.Robot.builtin("planar3")
    guide_q, guide = build_guide(robot)
    cfg = tgo.PlannerConfig(**PLANNER)
    planner = tgo.Planner(robot, cfg)
    theta = torch.tensor(THETA_STAR, dtype=torch.float64)
    mean_ee = guide.mean_ee[0]
    far = tgo.Scene.spheres(torch.tensor([[10.0, 10.0]], dtype=torch.float64), torch.tensor([0.01], dtype=torch.float64))
    free = planner.plan(guide.mean_q, far, guide, weights=theta).trajectory  # (1, N, D) without obstacle
    # weight vectors: θ*, then ±STABLE_REL on each searched weight
    perturbed = [theta]
    for j in (1, 2, 3):
        for f in (1 - STABLE_REL, 1 + STABLE_REL):
            w = theta.clone()
            w[j] *= f
            perturbed.append(w)
    W = torch.stack(perturbed)  # (V, 4)
    V = W.shape[0]

    rng = np.random.default_rng(seed)
    edges = np.linspace(*PHASES, 9)
    scenes, demos, split, info = [], [], [], []
    rejected = 0
    for k in range(8):
        for attempt in range(50):
            phase = float(rng.uniform(edges[k], edges[k + 1]))
            depth = float(rng.uniform(*DEPTH))
            c = obstacle(mean_ee, phase, depth)
            scene = tgo.Scene.spheres(c[None], torch.tensor([RADIUS], dtype=torch.float64))
            res = planner.plan(guide.mean_q.expand(V, -1, -1), scene, guide, weights=W)
            ref = res.trajectory[:1]
            spread = trajectory_distance(robot, res.trajectory[1:], ref, "ee")
            moved = float(trajectory_distance(robot, ref, free, "ee"))
            ok = (bool(res.collision_free[0]) and bool(res.converged.all()) and moved > 0.01
                  and float(spread.max()) <= STABLE_TOL)
            if ok:
                break
            rejected += 1
        else:
            raise RuntimeError(f"scene {k}: no acceptable obstacle in 50 draws")
        demo = smooth_noise(robot, ref[0], rng)
        scenes.append((c.numpy(), RADIUS))
        demos.append(demo.numpy())
        split.append("train" if k % 2 == 0 else "heldout")
        info.append({"phase": phase, "depth": depth, "center": c.tolist(), "radius": RADIUS,
                     "expert_iterations": int(res.iterations[0]), "expert_status": res.status_names[0],
                     "expert_min_clearance": float(res.min_clearance[0]),
                     "moved_vs_free": moved, "stability_max_L": float(spread.max()),
                     "noise_L": float(trajectory_distance(robot, demo[None], ref, "ee"))})
    settings = {
        "generator": "scripts/make_planar_avoidance.py",
        "seed": seed,
        "robot": "planar3",
        "guide_source": "planar_demos.npz",
        "waypoints": WAYPOINTS,
        "align_smooth": ALIGN_SMOOTH,
        "cov_floor": COV_FLOOR,
        "planner": {k: v for k, v in planner_config_to_dict(cfg).items() if k != "weights"},
        "theta_star": dict(zip(tgo.optim.planner_config.TERM_NAMES, THETA_STAR)),
        "radius": RADIUS,
        "depth_range": list(DEPTH),
        "phase_range": list(PHASES),
        "noise_ee_rms": NOISE_EE_RMS,
        "noise_basis": "sin(k pi t), k = 1..3, per joint",
        "stable_tol": STABLE_TOL,
        "stable_rel": STABLE_REL,
        "rejected_draws": rejected,
        "scenes": info,
    }
    return AvoidanceSet(
        demos=np.stack(demos),
        centers=np.stack([c for c, _ in scenes])[:, None, :],
        radii=np.array([[r] for _, r in scenes]),
        split=np.array(split),
        guide_demos=guide_q.numpy(),
        theta_star=np.array(THETA_STAR),
        settings=settings,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "tgo" / "data" / "planar_avoidance.npz")
    ap.add_argument("--seed", type=int, default=4)
    args = ap.parse_args()
    t0 = time.perf_counter()
    data = make(args.seed)
    path = data.save(args.out)
    s = data.settings
    print(f"wrote {path}: {len(data)} demonstrations ({int((data.split == 'train').sum())} train), "
          f"θ* = {THETA_STAR}, {s['rejected_draws']} rejected draws, {time.perf_counter() - t0:.1f} s")
    for k, sc in enumerate(s["scenes"]):
        print(f"  {data.split[k]:7s} phase {sc['phase']:.3f} depth {100 * sc['depth']:.1f} cm  iters {sc['expert_iterations']:3d}  "
              f"moved {1000 * sc['moved_vs_free']:.1f}  stab {1000 * sc['stability_max_L']:.2f}  noise L {1000 * sc['noise_L']:.2f} (mm)")


if __name__ == "__main__":
    main()
