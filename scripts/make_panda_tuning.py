"""Generate the Panda example of `tgo tune` (tgo/data/panda_tuning/): 24 obstacle-avoiding
demonstrations of the rope-disentangling skill, each in its own one-ball scene, made by the
independent demonstrator (:mod:`tgo.experiments.demonstrator`), not by tgo's planner.

* guide: the shipped demonstrations (tgo/data/panda_demos.npz, 8 demonstrations, 3-D contexts =
  the can's position), as the example's `tgo tune` command reads them:
  ``align().smooth(3.0).resample(32)``, a :class:`tgo.TrajectoryDistribution` with bandwidth 0.1
  and covariance floor 0.01;
* scene k (24 of them, train and held-out interleaved), from its own random stream
  (``SeedSequence(seed).spawn(24)[k]``): a context c_k drawn uniformly in the box of the
  demonstrations' contexts; the reference is the conditional mean at c_k (joints q_ref (32, 7),
  hand x_ref (32, 3)). One ball of radius r ~ U[0.05, 0.08] m lies beside the hand path at a
  phase drawn in stratum k of [0.25, 0.75] (24 strata; even strata train, odd held-out): its
  centre is on a random direction perpendicular to the path's tangent, at the distance
  (bisection) where the reference arm's body spheres pass ``depth`` ~ U[2, 5] cm into it. A draw
  is rejected (and counted by reason) if no distance gives that depth, if a body sphere of the
  start or goal configuration comes within 5 cm of the ball ("start_goal") or within the
  demonstrator's target clearance, 8 cm, which its fixed start and goal could then never keep
  ("start_goal_target"), if the ball reaches below z = 0.02 m, or if the demonstration does not
  converge or is not collision-free;
* demonstration: the demonstrator (clearance target 0.08 m, its default weights) from q_ref,
  150 samples over a duration of 6 s.

Files: ``avoid_XX.csv`` (time, panda_joint1..7), ``scene_XX.yaml`` (tgo's obstacle YAML),
``avoiding.yaml`` (the listing `tgo tune --avoiding` reads) and ``generator.json`` (per-scene
draws and results, the rejected draws, the demonstrator's parameters). ``--jobs`` processes
share the scenes; the files do not depend on it.

    python scripts/make_panda_tuning.py                  # writes tgo/data/panda_tuning/
    python scripts/make_panda_tuning.py --out /tmp/pt --seed 3 --jobs 1
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

import tgo
from tgo.experiments.demonstrator import Demonstrator, interpolate

SCENES = 24
PHASES = (0.25, 0.75)
RADIUS = (0.05, 0.08)  # m
DEPTH = (0.02, 0.05)  # m, how far the reference arm's body spheres pass into the ball
START_GOAL_CLEARANCE = 0.05  # m, least body-sphere clearance of the start and goal configurations
FLOOR = 0.02  # m, the ball's lowest point stays above
CLEARANCE = 0.08  # m, the demonstrator's target clearance
SAMPLES = 150
DURATION = 6.0  # s
WAYPOINTS, SMOOTH, BANDWIDTH, COV_FLOOR = 32, 3.0, 0.1, 0.01  # the guide of the example's tgo tune command
MAX_DRAWS = 50
REJECTIONS = ("depth", "start_goal", "start_goal_target", "floor", "demonstrator")

_STATE: dict = {}  # this process's robot, distribution and demonstrator (built by _setup)


def at_phase(path: torch.Tensor, phase: float) -> torch.Tensor:
    """``path`` (N, P) on t = linspace(0, 1, N), linearly interpolated at t = ``phase``."""
    s = phase * (path.shape[0] - 1)
    i = min(int(s), path.shape[0] - 2)
    return (1 - (s - i)) * path[i] + (s - i) * path[i + 1]


def place_ball(arm, q: torch.Tensor, x: torch.Tensor, phase: float, radius: float, depth: float,
               rng: np.random.Generator) -> torch.Tensor | None:
    """The ball's centre beside the hand path x (N, 3) at ``phase``, on a random direction
    perpendicular to the tangent, where the arm of q (S, 7) passes ``depth`` into it (None if no
    distance in [0, 0.5] m does)."""
    tangent = at_phase(x, min(phase + 1e-3, 1.0)) - at_phase(x, max(phase - 1e-3, 0.0))
    tangent = tangent / tangent.norm()
    u = torch.as_tensor(rng.standard_normal(3))
    u = u - (u @ tangent) * tangent
    u = u / u.norm()
    radii = torch.tensor([radius], dtype=torch.float64)
    depth_at = lambda s: -float(arm.clearance(q, (at_phase(x, phase) + s * u)[None], radii).min())
    lo, hi = 0.0, 0.5
    if depth_at(lo) < depth or depth_at(hi) > depth:
        return None
    for _ in range(60):  # bisection to well below a micrometre
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if depth_at(mid) > depth else (lo, mid)
    return at_phase(x, phase) + 0.5 * (lo + hi) * u


def _setup() -> None:
    torch.set_num_threads(1)
    robot = tgo.Robot.builtin("panda")
    demos = tgo.Demonstrations.load(tgo.data_path("panda_demos.npz"))
    aligned = demos.align().smooth(SMOOTH).resample(WAYPOINTS)
    dist = tgo.TrajectoryDistribution(robot, aligned, bandwidth=BANDWIDTH, cov_floor=COV_FLOOR)
    box = np.asarray(demos.contexts, dtype=np.float64)
    _STATE.update(robot=robot, dist=dist, demonstrator=Demonstrator(robot, clearance=CLEARANCE),
                  box=(box.min(0), box.max(0)))


def make_scene(k: int, seed: np.random.SeedSequence) -> dict:
    """Scene k: its draws, its accepted demonstration ("q", rows) and its rejected draws."""
    if not _STATE:
        _setup()
    dist, demonstrator, (lo, hi) = _STATE["dist"], _STATE["demonstrator"], _STATE["box"]
    arm = demonstrator.arm
    rng = np.random.default_rng(seed)
    edges = np.linspace(*PHASES, SCENES + 1)
    rejected, log = dict.fromkeys(REJECTIONS, 0), []
    t0 = time.perf_counter()
    for _ in range(MAX_DRAWS):
        context = rng.uniform(lo, hi)
        phase = float(rng.uniform(edges[k], edges[k + 1]))
        radius = float(rng.uniform(*RADIUS))
        depth = float(rng.uniform(*DEPTH))
        cond = dist.condition(torch.tensor(context)[None])
        q_ref, x_ref = cond.mean_q[0], cond.mean_ee[0]  # (N, 7), (N, 3)
        center = place_ball(arm, interpolate(q_ref, SAMPLES), x_ref, phase, radius, depth, rng)
        r = torch.tensor([radius], dtype=torch.float64)
        if center is None:
            rejected["depth"] += 1
        elif (ends := float(arm.clearance(q_ref[[0, -1]], center[None], r).min())) < START_GOAL_CLEARANCE:
            rejected["start_goal"] += 1
        elif ends < CLEARANCE - demonstrator.tolerance:  # the fixed start or goal cannot keep the target clearance
            rejected["start_goal_target"] += 1
        elif float(center[2]) - radius < FLOOR:
            rejected["floor"] += 1
        else:
            result = demonstrator.demonstrate(q_ref, x_ref, center[None], r, samples=SAMPLES)
            if result.converged and result.clearance >= 0.0:
                break
            rejected["demonstrator"] += 1
            log.append(f"demonstrator draw rejected: clearance {result.clearance:.4f} m, final gradient "
                       f"{result.gradients[-1]:.2e}, iterations {result.iterations}")
    else:
        raise RuntimeError(f"scene {k}: no acceptable draw in {MAX_DRAWS}")
    deviation = (arm.hand(result.q) - interpolate(x_ref, SAMPLES)).norm(dim=-1)
    return {"name": f"scene_{k:02d}", "split": "train" if k % 2 == 0 else "heldout", "context": context.tolist(),
            "phase": phase, "radius": radius, "depth": depth, "center": center.tolist(),
            "min_clearance": result.clearance, "converged": result.converged, "hinge_weights": result.stages,
            "iterations": result.iterations, "hand_deviation_max": float(deviation.max()), "rejected": rejected,
            "q": result.q.tolist(), "log": log, "time_s": time.perf_counter() - t0,
            "joint_names": list(_STATE["robot"].joint_names), "parameters": demonstrator.parameters()}


def write_csv(path: Path, q: np.ndarray, names: list[str]) -> None:
    t = np.linspace(0.0, DURATION, q.shape[0])
    rows = [",".join(["time", *names])] + [",".join(repr(float(v)) for v in (ti, *qi)) for ti, qi in zip(t, q)]
    path.write_text("\n".join(rows) + "\n")


def write_scene(path: Path, center: list[float], radius: float) -> None:
    c = ", ".join(repr(float(v)) for v in center)
    path.write_text(f"units: m\nspheres:\n  - {{name: ball, center: [{c}], radius: {float(radius)!r}}}\n")


def write_listing(path: Path, scenes: list[dict], seed: int, params: dict) -> None:
    lines = [f"# avoiding demonstrations for `tgo tune` (written by scripts/make_panda_tuning.py, seed {seed})",
             "# README: each demonstration was made by the independent demonstrator of",
             "# tgo/experiments/demonstrator.py (not tgo's planner) in its own one-ball scene, from the",
             f"# conditional mean of tgo/data/panda_demos.npz at its context (align, smooth 3, {WAYPOINTS} waypoints,",
             "# bandwidth 0.1, covariance floor 0.01). Its cost:",
             f"#   {params['cost']}",
             f"# w_acc = {params['acceleration_weight']:g}, w_track = {params['tracking_weight']:g}, w_hinge continued over "
             f"{params['hinge_weights']},",
             f"# clearance c = {params['clearance']} m, solved by LBFGS; {SAMPLES} samples over {DURATION} s. "
             "Details: generator.json.",
             "demonstrations:"]
    for s in scenes:
        lines += [f"  - name: {s['name']}", f"    demo: avoid_{s['name'][-2:]}.csv", f"    obstacles: [{s['name']}.yaml]",
                  f"    context: [{', '.join(repr(v) for v in s['context'])}]", f"    split: {s['split']}"]
    path.write_text("\n".join(lines) + "\n")


def make(out: Path, seed: int = 1, jobs: int = 2) -> dict:
    """Write the example into ``out`` (``jobs`` processes); returns generator.json's content."""
    torch.set_num_threads(1)
    seeds = np.random.SeedSequence(seed).spawn(SCENES)
    if jobs > 1:  # fork: the workers inherit the imports; this process has computed nothing yet
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as pool:
            scenes = list(pool.map(make_scene, range(SCENES), seeds))
    else:
        scenes = [make_scene(k, s) for k, s in enumerate(seeds)]
    params = scenes[0]["parameters"]
    out.mkdir(parents=True, exist_ok=True)
    for k, s in enumerate(scenes):
        del s["parameters"]
        write_csv(out / f"avoid_{k:02d}.csv", np.array(s.pop("q")), s.pop("joint_names"))
        write_scene(out / f"{s['name']}.yaml", s["center"], s["radius"])
        print(f"  {s['name']} {s['split']:7s} phase {s['phase']:.3f} r {100 * s['radius']:.1f} cm depth "
              f"{100 * s['depth']:.1f} cm: clearance {100 * s['min_clearance']:.2f} cm, iterations {s['iterations']}, "
              f"{sum(s['rejected'].values())} rejected, {s.pop('time_s'):.1f} s")
        for line in s.pop("log"):
            print(f"    {line}")
    write_listing(out / "avoiding.yaml", scenes, seed, params)
    info = {"generator": "scripts/make_panda_tuning.py", "seed": seed, "robot": "panda",
            "guide": {"source": "panda_demos.npz", "waypoints": WAYPOINTS, "smooth": SMOOTH, "bandwidth": BANDWIDTH,
                      "cov_floor": COV_FLOOR},
            "phase_range": list(PHASES), "radius_range": list(RADIUS), "depth_range": list(DEPTH),
            "start_goal_clearance": START_GOAL_CLEARANCE, "floor": FLOOR, "samples": SAMPLES, "duration": DURATION,
            "demonstrator": params,
            "rejected_draws": {key: sum(s["rejected"][key] for s in scenes) for key in REJECTIONS},
            "scenes": scenes}
    (out / "generator.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "tgo" / "data" / "panda_tuning")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2, help="processes that share the scenes (1: this one)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    info = make(args.out, args.seed, args.jobs)
    print(f"wrote {args.out}: {len(info['scenes'])} demonstrations, rejected draws {info['rejected_draws']}, "
          f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
