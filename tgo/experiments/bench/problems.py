"""The problems the speed benchmarks plan: seeded random Panda problems, the experiments' own
problems for the convergence item and the evaluation item's problems, and the benchmark planner.

Example::

    import tgo
    from tgo.experiments.bench.problems import panda_problems
    init, scene = panda_problems(tgo.Robot.builtin("panda"), B=4, N=32, num_obstacles=20)   # (4, 32, 7)
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from tgo.optim.planner import Planner
from tgo.optim.planner_config import PlannerConfig, Weights
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene

__all__ = ["panda_problems", "bench_planner", "plain_config", "convergence_cases", "evaluation_cases"]


def panda_problems(robot: Robot, B: int, N: int, num_obstacles: int, seed: int = 0, dtype=torch.float64,
                   device="cpu") -> tuple[Tensor, Scene]:
    """B straight-line Panda trajectories (B, N, 7) between seeded random configurations, and per
    problem ``num_obstacles`` spheres (r = 4-8 cm) scattered within 15 cm of the arm's path."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.lower, robot.upper
    span = hi - lo
    q0 = lo + span * (0.35 + 0.3 * torch.rand(B, robot.dof, generator=g, dtype=torch.float64))
    q1 = lo + span * (0.35 + 0.3 * torch.rand(B, robot.dof, generator=g, dtype=torch.float64))
    s = torch.linspace(0, 1, N, dtype=torch.float64)[None, :, None]
    init = q0[:, None] + (q1 - q0)[:, None] * s
    pts = robot.kinematic_state(init).positions[:, :, 1:]  # (B, N, U, 3) body spheres along the path
    flat = pts.reshape(B, -1, 3)
    pick = torch.randint(0, flat.shape[1], (B, num_obstacles), generator=g)
    centers = torch.gather(flat, 1, pick[..., None].expand(-1, -1, 3))
    centers = centers + 0.15 * (2 * torch.rand(B, num_obstacles, 3, generator=g, dtype=torch.float64) - 1)
    radii = 0.04 + 0.04 * torch.rand(B, num_obstacles, generator=g, dtype=torch.float64)
    scene = Scene.spheres(centers.to(dtype=dtype, device=device), radii.to(dtype=dtype, device=device))
    return init.to(dtype=dtype, device=device), scene


def bench_planner(cfg, robot: Robot, iterations: int | None = None, trials: int | None = None) -> Planner:
    return Planner(robot, PlannerConfig(
        method=cfg.method, step=cfg.step, weights=Weights(*cfg.weights), iterations=int(iterations or cfg.iterations),
        tolerance=0.0,
        step_size=cfg.step_size, max_backtracks=cfg.max_backtracks, subsamples=cfg.subsamples,
        gradient=cfg.gradient, trials_per_round=int(trials or cfg.get("batched_trials_per_round", 1)),
    ))


def convergence_cases(names, dtype, device) -> dict:
    """The problems of the convergence item, by name: the planar experiment's ``early`` and
    ``late`` scenes (one problem each) and ``random`` (its 100 scenes in one batch), and the
    Panda experiment's ``mid`` scene, each with the experiment's own planner settings."""
    from tgo.experiments import planar
    from tgo.experiments.disentangle import experiment as disentangle
    from tgo.experiments.config import PlanarConfig, compose
    from tgo.experiments.disentangle.config import DisentangleConfig

    out = {}
    for name in names:
        if name.startswith("planar_"):
            cfg = compose(PlanarConfig, "planar", {"scene": name.split("_", 1)[1]})
            robot = Robot.builtin(cfg.robot.name)
            _, _, guide, scene, _, init = planar.build_problems(cfg, robot, dtype, device)
        elif name.startswith("panda_"):
            cfg = compose(DisentangleConfig, "disentangle", {"panda_scene": name.split("_", 1)[1]})
            robot = Robot.builtin("panda", finger_opening=cfg.finger_opening)
            g, _, scenes, init = disentangle.build_problems(cfg, robot, dtype, device)
            guide, scene = g.cond.to(device=device), scenes[0].scene.to(device=device, dtype=dtype)
        else:
            raise ValueError(f"bench: unknown convergence case '{name}', expected planar_<scene> or panda_<scene>")
        out[name] = (cfg, robot, guide, scene, init)
    return out


def evaluation_cases(specs, dtype, device) -> dict:
    """The problems of the evaluation item: ``planar_B<B>_N<N>`` (the planar experiment's demos
    resampled to N waypoints, the demo mean perturbed per problem, one 0.1 m circle per problem
    on the mean path, tgo with its 4 sub-samples) and ``panda_B<B>_N<N>`` (the throughput
    items' Panda problems: every body sphere, ``obstacles`` spheres each, CHOMP, 1 sub-sample)."""
    from tgo.experiments import planar
    from tgo.experiments.config import PlanarConfig, compose, planner_config

    out = {}
    for spec in specs:
        kind, B, N = str(spec["robot"]), int(spec["B"]), int(spec["N"])
        g = torch.Generator().manual_seed(B * 1000 + N)
        if kind == "planar":
            cfg = compose(PlanarConfig, "planar", overrides={"waypoints": N})
            robot = Robot.builtin("planar3")
            _, _, guide = planar.load_guide(cfg, robot, dtype, device)
            mean = guide.mean_ee[0]
            phase = torch.randint(N // 5, N - N // 5, (B,), generator=g)
            scene = Scene.spheres(mean[phase][:, None], torch.full((B, 1), 0.1, dtype=dtype, device=device))
            init = guide.mean_q.expand(B, -1, -1).clone()
            noise = 0.05 * torch.randn(B, N - 2, robot.dof, generator=g, dtype=dtype).to(device)
            init[:, 1:-1] += noise
            planner = Planner(robot, planner_config(cfg, "tgo"))
        elif kind == "panda":
            robot = Robot.builtin("panda")
            init, scene = panda_problems(robot, B, N, int(spec.get("obstacles", 20)), seed=B, dtype=dtype, device=device)
            guide = None
            planner = Planner(robot, PlannerConfig(method="chomp", weights=[1.0, 1000.0, 0.0, 0.0], subsamples=1))
        else:
            raise ValueError(f"bench: unknown evaluation robot '{kind}', expected planar or panda")
        out[f"{kind}_B{B}_N{N}"] = (planner, init, scene, guide)
    return out


def plain_config(cfg) -> dict:
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else dict(cfg)
