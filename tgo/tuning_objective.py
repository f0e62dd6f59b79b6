"""The objective of the weight tuning, eq. 31: L(θ) = Σ_i ∫₀¹ ‖τ_θ^i(t) − τ_demo^i(t)‖ dt over
avoidance demonstrations and their scenes, evaluated for a batch of weight vectors θ at once.

Example::

    import tgo
    from tgo.avoidance import AvoidanceSet
    from tgo.tuning_objective import Objective
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin(data.robot)
    train = data.subset("train")
    objective = Objective(robot, data.planner_config(), data.guide(robot), train.demos, train.scenes())
    objective.evaluate([data.theta_star]).L       # L(θ*), (1,)
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import torch
from torch import Tensor

from .avoidance import planner_config_to_dict
from .planner import Planner
from .planner_config import PlannerConfig
from .scene import Scene

__all__ = ["SPACES", "trajectory_distance", "Evaluation", "Objective"]

SPACES = ("ee", "joint")


# what a failing plan may raise; these penalise the candidate instead of ending the tuning
_PLAN_ERRORS = (ValueError, RuntimeError, FloatingPointError, ArithmeticError)


def trajectory_distance(robot, traj: Tensor, demo: Tensor, space: str = "ee") -> Tensor:
    """∫₀¹ ‖τ(t) − τ_demo(t)‖ dt per problem (B,), trapezoid rule over the N waypoints.

    traj, demo (B, N, D) joint trajectories (demo may broadcast). ``space="ee"``: Euclidean
    distance of the end-effector positions (m); ``"joint"``: of the joint vectors (rad)."""
    if space not in SPACES:
        raise ValueError(f"distance space: expected one of {list(SPACES)}, got '{space}'")
    if traj.shape[-2] != demo.shape[-2]:
        raise ValueError(f"distance: expected the same number of waypoints, got {traj.shape[-2]} and {demo.shape[-2]}")
    if space == "ee":
        a = robot.kinematics(traj, validate=False).positions[..., 0, :]
        b = robot.kinematics(demo, validate=False).positions[..., 0, :]
    else:
        a, b = traj, demo
    d = (a - b).norm(dim=-1)  # (B, N)
    dt = 1.0 / (d.shape[-1] - 1)
    return 0.5 * dt * (d[..., 1:] + d[..., :-1]).sum(-1)


@dataclasses.dataclass
class Evaluation:
    """L for C candidates: L (C,) with penalties applied, raw (C,) as computed (may be non-finite),
    per_demo (C, M), penalized (C,) bool, trajectories (C, M, N, D) (NaN where a plan failed),
    collision_free (C, M), errors: the messages of planner calls that raised (their candidates
    are penalised)."""

    L: np.ndarray
    raw: np.ndarray
    per_demo: np.ndarray
    penalized: np.ndarray
    trajectories: Tensor
    collision_free: np.ndarray
    errors: list = dataclasses.field(default_factory=list)

    @property
    def num_penalized(self) -> int:
        return int(self.penalized.sum())


class Objective:
    """Eq. 31 over M' demonstrations and their scenes, for batches of weight vectors.

    robot, planner config (its ``weights`` are ignored), guide (a B = 1 conditional
    distribution over the demos' N waypoints), demos (M, N, D) joint trajectories, scenes (a
    :class:`Scene` with a batch of M). The initial trajectory of every plan is ``init`` (M, N, D)
    or, by default, the guide's mean joint trajectory."""

    def __init__(self, robot, config: PlannerConfig, guide, demos, scenes: Scene, space: str = "ee",
                 penalty: float = 1.0e3, init: Tensor | None = None):
        if space not in SPACES:
            raise ValueError(f"distance space: expected one of {list(SPACES)}, got '{space}'")
        if not (math.isfinite(penalty) and penalty > 0):
            raise ValueError(f"penalty: expected a finite value > 0, got {penalty}")
        demos = torch.as_tensor(demos, dtype=torch.float64) if not isinstance(demos, Tensor) else demos
        if demos.ndim != 3 or demos.shape[-1] != robot.dof:
            raise ValueError(f"demonstrations: expected (M, N, {robot.dof}), got {tuple(demos.shape)}")
        M, N, _ = demos.shape
        if not isinstance(scenes, Scene):
            raise ValueError(f"scenes: expected a tgo.Scene with one scene per demonstration, got {type(scenes).__name__}")
        nobs = scenes.num_obstacles
        if scenes.batch_size != M or nobs.numel() != M:
            S = scenes.batch_size
            detail = f" (demonstration {S} has no scene)" if S < M else ""
            raise ValueError(f"scenes: expected one obstacle scene per demonstration, got {S} scenes for {M} demonstrations{detail}")
        empty = (nobs == 0).nonzero().flatten().tolist()
        if empty:
            raise ValueError(f"scenes: demonstration {empty[0]} has no scene (scene {empty[0]} has no obstacle)")
        if guide.mean_ee.shape[0] != 1:
            raise ValueError(f"guide: expected one (B = 1) distribution shared by all scenes, got {guide.mean_ee.shape[0]}")
        if guide.mean_ee.shape[1] != N:
            raise ValueError(f"guide: expected a distribution over the demos' {N} waypoints, got {guide.mean_ee.shape[1]}")
        self.robot = robot
        self.config = config
        self.planner = Planner(robot, config)
        self.guide = guide
        self.demos = demos.to(guide.mean_q)
        self.scenes = scenes.to(dtype=guide.mean_q.dtype, device=guide.mean_q.device)
        self.init = (guide.mean_q.expand(M, -1, -1) if init is None else torch.as_tensor(init).to(guide.mean_q)).contiguous()
        if self.init.shape != self.demos.shape:
            raise ValueError(f"initial trajectories: expected {tuple(self.demos.shape)}, got {tuple(self.init.shape)}")
        self.space = space
        self.penalty = float(penalty)

    @property
    def num_demos(self) -> int:
        return self.demos.shape[0]

    def fingerprint(self) -> str:
        """SHA-256 of everything L depends on (demos, scenes, guide, initial trajectories, planner
        settings, space, penalty); a checkpoint resumes only on the same objective."""
        h = hashlib.sha256()
        arrays = [self.demos, self.init, self.guide.mean_ee, self.guide.prec_ee, self.guide.var_max_ee,
                  self.guide.var_max_body]
        arrays += [t for kind in sorted(self.scenes.primitives) for _, t in sorted(self.scenes.primitives[kind].items())]
        for a in arrays:
            h.update(np.ascontiguousarray(a.detach().cpu().numpy()).tobytes())
        cfg = planner_config_to_dict(self.config)
        cfg.pop("weights", None)
        h.update(json.dumps([cfg, self.space, self.penalty], sort_keys=True).encode())
        return h.hexdigest()

    def _thetas(self, thetas) -> Tensor:
        w = torch.as_tensor(np.asarray(thetas, dtype=np.float64), dtype=self.demos.dtype, device=self.demos.device)
        if w.ndim == 1:
            w = w[None]
        if w.ndim != 2 or w.shape[1] != 4:
            raise ValueError(f"weights: expected (C, 4) [smooth, obs, demo, man], got {tuple(w.shape)}")
        return w

    def _plan(self, w: Tensor) -> tuple[Tensor, Tensor]:
        """One batched plan of C × M problems (candidate-major); trajectories (C, M, N, D)."""
        C, M = w.shape[0], self.num_demos
        idx = torch.arange(M, device=w.device).repeat(C)
        init = self.init[idx]
        scenes = self.scenes.take(idx)
        weights = w.repeat_interleave(M, dim=0)  # (C*M, 4)
        res = self.planner.plan(init, scenes, self.guide, weights=weights)
        return res.trajectory.reshape(C, M, *res.trajectory.shape[1:]), res.collision_free.reshape(C, M)

    def evaluate(self, thetas, batched: bool = True) -> Evaluation:
        """L of each of the C weight vectors ``thetas`` (C, 4) (or (4,)).

        ``batched``: one planner call of C × M problems (falls back to one call per candidate if
        that call raises); otherwise one call per candidate. Non-finite L → ``penalty``."""
        w = self._thetas(thetas)
        C, M = w.shape[0], self.num_demos
        N, D = self.demos.shape[1:]
        traj = self.demos.new_full((C, M, N, D), float("nan"))
        free = np.zeros((C, M), dtype=bool)
        errors: list[str] = []
        done = False
        if batched:
            try:
                with torch.no_grad():
                    t, f = self._plan(w)
                traj, free, done = t, f.cpu().numpy(), True
            except _PLAN_ERRORS as exc:
                errors.append(f"batched plan: {type(exc).__name__}: {exc}")
        if not done:
            for c in range(C):
                try:
                    with torch.no_grad():
                        t, f = self._plan(w[c : c + 1])
                    traj[c], free[c] = t[0], f[0].cpu().numpy()
                except _PLAN_ERRORS as exc:  # stays NaN -> penalised
                    errors.append(f"candidate {c} {w[c].tolist()}: {type(exc).__name__}: {exc}")
        with torch.no_grad():
            demo = self.demos[None].expand(C, -1, -1, -1)
            per = trajectory_distance(self.robot, traj.reshape(C * M, N, D), demo.reshape(C * M, N, D), self.space)
        per = per.reshape(C, M).cpu().numpy()
        raw = per.sum(1)
        bad = ~np.isfinite(raw)
        L = np.where(bad, self.penalty, raw)
        return Evaluation(L=L, raw=raw, per_demo=per, penalized=bad, trajectories=traj, collision_free=free, errors=errors)
