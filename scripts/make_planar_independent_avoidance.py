"""Generate the planar avoidance set with independent demonstrations, shipped as
tgo/data/planar_avoidance_independent.npz.

The shipped tuning set (tgo/data/planar_avoidance.npz, made by scripts/make_planar_avoidance.py)
has demonstrations from tgo's own planner with hidden weights θ*, so tuning on it only shows that
tgo recovers tgo. This set keeps its scenes (one circle each), split, guide demonstrations and
planner settings exactly, and replaces only the demonstrations by the plans of the independent
demonstrator (:mod:`tgo.experiments.demonstrator`: another cost family, LBFGS, its own
kinematics and distances):

* joint reference: the mean of the guide demonstrations (joint space), N = 40 waypoints;
* hand reference: the mean of the guide demonstrations' hand paths (the demonstrator's own FK);
* start and goal: the joint reference's; clearance target 0.07 m; output on the same N waypoints;
* theta_star: NaN (no θ* exists); settings['generator'] describes the demonstrator, its weights,
  the seed and each scene's minimum clearance and convergence.

Every demonstration is checked to be converged, collision-free (clearance >= 0 by the
demonstrator's distances) and to start and end at the reference's start and goal.

    python scripts/make_planar_independent_avoidance.py     # writes tgo/data/planar_avoidance_independent.npz
    python scripts/make_planar_independent_avoidance.py --out x.npz --seed 2
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

import tgo
from tgo.tuning.avoidance import AvoidanceSet
from tgo.experiments.demonstrator import Demonstrator

CLEARANCE = 0.07  # m, the demonstrator's target clearance
SOURCE = "planar_avoidance.npz"
# keys of the source set's settings that describe its expert (tgo's planner with θ*), not the data
EXPERT_KEYS = ("generator", "seed", "theta_star", "noise_ee_rms", "noise_basis", "stable_tol", "stable_rel",
               "rejected_draws", "scenes")


def make(seed: int = 1) -> AvoidanceSet:
    """The independent set. The demonstrator is deterministic; ``seed`` seeds torch and numpy
    (nothing is drawn) and is recorded, so a rerun with the same seed gives the same file."""
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    np.random.seed(seed)
    source = AvoidanceSet.load(tgo.data_path(SOURCE))
    robot = tgo.Robot.builtin(source.robot)
    demonstrator = Demonstrator(robot, clearance=CLEARANCE)
    guide = torch.as_tensor(source.guide_demos)  # (G, N, D)
    q_ref = guide.mean(0)  # (N, D)
    x_ref = demonstrator.arm.hand(guide).mean(0)  # (N, P)
    demos, scenes = [], []
    for i in range(len(source)):
        valid = source.radii[i] >= 0
        centers, radii = torch.as_tensor(source.centers[i][valid]), torch.as_tensor(source.radii[i][valid])
        result = demonstrator.demonstrate(q_ref, x_ref, centers, radii)
        q = result.q
        if not result.converged:
            raise RuntimeError(f"scene {i}: the demonstrator did not converge (clearance {result.clearance:.4f} m, "
                               f"gradient {result.gradients[-1]:.2e}, iterations {result.iterations})")
        if float(demonstrator.arm.clearance(q, centers, radii).min()) < 0.0:
            raise RuntimeError(f"scene {i}: the demonstration collides")
        if not (torch.equal(q[0], q_ref[0]) and torch.equal(q[-1], q_ref[-1])):
            raise RuntimeError(f"scene {i}: the demonstration does not start and end at the reference's start and goal")
        demos.append(q.numpy())
        scenes.append({"split": str(source.split[i]), "min_clearance": result.clearance, "converged": result.converged,
                       "hinge_weights": result.stages, "iterations": result.iterations, "cost": result.cost,
                       "hand_deviation_max": float((demonstrator.arm.hand(q) - x_ref).norm(dim=-1).max())})
    settings = {k: v for k, v in source.settings.items() if k not in EXPERT_KEYS}
    settings["generator"] = {
        "script": "scripts/make_planar_independent_avoidance.py",
        "demonstrator": "tgo.experiments.demonstrator.Demonstrator",
        **demonstrator.parameters(),
        "seed": seed,
        "source": f"{SOURCE} (scenes, split, guide_demos and planner settings kept; seed "
                  f"{source.settings.get('seed')})",
        "joint_reference": "mean of guide_demos",
        "hand_reference": "mean of the guide demos' hand paths",
        "scenes": scenes,
    }
    return AvoidanceSet(demos=np.stack(demos), centers=source.centers, radii=source.radii, split=source.split,
                        guide_demos=source.guide_demos, theta_star=np.full(4, np.nan), settings=settings)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path,
                    default=Path(__file__).resolve().parents[1] / "tgo" / "data" / "planar_avoidance_independent.npz")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    t0 = time.perf_counter()
    data = make(args.seed)
    path = data.save(args.out)
    print(f"wrote {path}: {len(data)} demonstrations ({int((data.split == 'train').sum())} train), "
          f"{time.perf_counter() - t0:.1f} s")
    for k, s in enumerate(data.settings["generator"]["scenes"]):
        print(f"  {s['split']:7s} min clearance {100 * s['min_clearance']:.2f} cm, converged {s['converged']}, "
              f"iterations {s['iterations']}, hand off the reference by up to {100 * s['hand_deviation_max']:.1f} cm")


if __name__ == "__main__":
    main()
