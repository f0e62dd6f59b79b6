"""The objective of the weight tuning, eq. 31: L(θ) = Σ_i ∫₀¹ ‖τ_θ^i(t) − τ_demo^i(t)‖ dt over
avoidance demonstrations and their scenes, evaluated for a batch of weight vectors θ at once.

Eq. 31 measures the end effector (or the joints) only, so a plan whose hand follows the
demonstration while a link passes through the obstacle scores well: tuned that way, the
weights give plans in collision. Every plan's deepest penetration (the dense collision check's
clearance where it is negative, in metres) is therefore added to its L, times
``collision_weight``. The default, 1, counts a penetration as much as being as far from the
demonstration over the whole motion (L is a distance integrated over the unit time); 0 is eq. 31
as written.

Example::

    import tgo
    from tgo.tuning.avoidance import AvoidanceSet
    from tgo.tuning.objective import Objective
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin(data.robot)
    train = data.subset("train")
    objective = Objective(robot, data.planner_config(), data.guide(robot), train.demos, train.scenes())
    objective.evaluate([data.theta_star]).L       # L(θ*), (1,)
    objective.evaluate([data.theta_star], settings={"min_margin": [0.07]}).L   # and a wider margin

A generation's C candidates × M demonstrations are one batched planner call, or several of at
most ``max_problems`` problems each where they do not fit in memory (by default as many as a
quarter of the free memory holds, :func:`problems_that_fit`; a call that still runs out of
memory is split in halves): the plans, and so L, are the same either way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os

import numpy as np
import torch
from torch import Tensor

from tgo.tuning.avoidance import planner_config_to_dict
from tgo.optim.multistart import demo_base
from tgo.optim.planner import PROBLEM_SETTINGS, Planner
from tgo.optim.planner_config import PlannerConfig
from tgo.optim.problem import take_guide
from tgo.scene.scene import Scene

__all__ = ["SPACES", "DEFAULT_COLLISION_WEIGHT", "trajectory_distance", "CandidateScores", "Objective", "problems_that_fit"]

SPACES = ("ee", "joint")
DEFAULT_COLLISION_WEIGHT = 1.0  # L per metre of a plan's deepest penetration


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
        a = robot.kinematic_state(traj, validate=False).positions[..., 0, :]
        b = robot.kinematic_state(demo, validate=False).positions[..., 0, :]
    else:
        a, b = traj, demo
    d = (a - b).norm(dim=-1)  # (B, N)
    dt = 1.0 / (d.shape[-1] - 1)
    return 0.5 * dt * (d[..., 1:] + d[..., :-1]).sum(-1)


@dataclasses.dataclass
class CandidateScores:
    """L for C candidates: L (C,) with penalties applied, raw (C,) as computed (may be non-finite),
    per_demo (C, M) (each plan's distance plus its penetration term), distance (C, M) (eq. 31's
    integral alone), penetration (C, M) (the deepest penetration of each plan, m, 0 where it is
    collision-free), penalized (C,) bool, trajectories (C, M, N, D) (NaN where a plan failed),
    collision_free (C, M), errors: the messages of planner calls that raised (their candidates
    are penalised)."""

    L: np.ndarray
    raw: np.ndarray
    per_demo: np.ndarray
    penalized: np.ndarray
    trajectories: Tensor
    collision_free: np.ndarray
    errors: list = dataclasses.field(default_factory=list)
    distance: np.ndarray | None = None
    penetration: np.ndarray | None = None

    @property
    def num_penalized(self) -> int:
        return int(self.penalized.sum())


class Objective:
    """Eq. 31 over M' demonstrations and their scenes, for batches of weight vectors.

    robot, planner config (its ``weights`` are ignored: each candidate brings its own), guide
    (a conditional distribution over the demos' N waypoints, one shared (B = 1) or one per
    demonstration (B = M), conditioned on its context), demos (M, N, D) joint trajectories,
    scenes (a :class:`Scene` with a batch of M). The initial trajectory of every plan is
    ``init`` (M, N, D) or, by default, the guide's mean joint trajectory. ``max_problems``: the
    largest planner call (None: :func:`problems_that_fit`). ``collision_weight``: L added per
    metre of a plan's deepest penetration (module docstring)."""

    def __init__(self, robot, config: PlannerConfig, guide, demos, scenes: Scene, space: str = "ee",
                 penalty: float = 1.0e3, init: Tensor | None = None, max_problems: int | None = None,
                 collision_weight: float = DEFAULT_COLLISION_WEIGHT):
        if space not in SPACES:
            raise ValueError(f"distance space: expected one of {list(SPACES)}, got '{space}'")
        if not (math.isfinite(penalty) and penalty > 0):
            raise ValueError(f"penalty: expected a finite value > 0, got {penalty}")
        if isinstance(collision_weight, bool) or not (math.isfinite(collision_weight) and collision_weight >= 0):
            raise ValueError(f"collision weight: expected a finite value >= 0, got {collision_weight}")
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
        if guide.mean_ee.shape[0] not in (1, M):
            raise ValueError(f"guide: expected one (B = 1) distribution shared by all scenes or one per demonstration "
                             f"({M}), got {guide.mean_ee.shape[0]}")
        if max_problems is not None and (isinstance(max_problems, bool) or int(max_problems) != max_problems
                                         or max_problems < 1):
            raise ValueError(f"max_problems: expected an integer >= 1 or None, got {max_problems!r}")
        if guide.mean_ee.shape[1] != N:
            raise ValueError(f"guide: expected a distribution over the demos' {N} waypoints, got {guide.mean_ee.shape[1]}")
        self.robot = robot
        self.config = config
        self.planner = Planner(robot, config)
        self.guide = guide
        self.demos = demos.to(guide.mean_q)
        self.scenes = scenes.to(dtype=guide.mean_q.dtype, device=guide.mean_q.device)
        mean_q = guide.mean_q.expand(M, -1, -1)
        self.init = (mean_q if init is None else torch.as_tensor(init).to(guide.mean_q)).contiguous()
        if self.init.shape != self.demos.shape:
            raise ValueError(f"initial trajectories: expected {tuple(self.demos.shape)}, got {tuple(self.init.shape)}")
        self.space = space
        self.penalty = float(penalty)
        self.max_problems = None if max_problems is None else int(max_problems)
        self.collision_weight = float(collision_weight)

    @classmethod
    def from_demonstrations(cls, robot, config: PlannerConfig, distribution, demos, scenes, contexts=None,
                            space: str = "ee", penalty: float = 1.0e3, max_problems: int | None = None,
                            device=None, collision_weight: float = DEFAULT_COLLISION_WEIGHT) -> "Objective":
        """Eq. 31 over avoiding demonstrations as they were recorded: ``demos``, M joint
        trajectories (T_i, D) of any lengths over normalized time [0, 1], each resampled to the
        N waypoints of ``distribution`` (a :class:`tgo.TrajectoryDistribution` of the guide
        demonstrations); ``scenes``, M :class:`Scene` s (or one batched Scene of M); ``contexts``
        (M, S) where the guide is contextual: every plan uses the guide conditioned on its
        demonstration's context. Each plan starts from that conditional mean moved onto its
        demonstration's start and goal (linearly over time, as ``tgo plan --start --goal``), so
        it joins the same two configurations as the demonstration. ``device``: where to plan
        (default: the distribution's)."""
        mean_q = distribution.q
        N = mean_q.shape[1]
        like = mean_q
        trajs = [np.asarray(q, dtype=np.float64) for q in demos]
        if not trajs:
            raise ValueError("demonstrations: expected at least one avoiding demonstration, got none")
        for i, q in enumerate(trajs):
            if q.ndim != 2 or q.shape[1] != robot.dof or len(q) < 2:
                raise ValueError(f"demonstration {i}: expected (T, {robot.dof}) with T >= 2, got {q.shape}")
        t = np.linspace(0.0, 1.0, N)
        resampled = np.stack([np.stack([np.interp(t, np.linspace(0.0, 1.0, len(q)), q[:, j]) for j in range(q.shape[1])], 1)
                              for q in trajs])  # (M, N, D)
        demo_t = torch.as_tensor(resampled, dtype=like.dtype, device=like.device)
        if contexts is None:
            guide = distribution.condition()
        else:
            guide = distribution.condition(torch.as_tensor(np.asarray(contexts, dtype=np.float64), dtype=like.dtype,
                                                           device=like.device).reshape(len(trajs), -1))
        ends = guide.mean_q.expand(len(trajs), -1, -1).clone()
        ends[:, 0], ends[:, -1] = demo_t[:, 0], demo_t[:, -1]
        init = demo_base(ends, guide.mean_q)
        if not isinstance(scenes, Scene):
            scenes = Scene.stack(list(scenes))
        if device is not None:
            guide, demo_t, init = guide.to(device=device), demo_t.to(device), init.to(device)
        return cls(robot, config, guide, demo_t, scenes, space=space, penalty=penalty, init=init,
                   max_problems=max_problems, collision_weight=collision_weight)

    def with_config(self, config: PlannerConfig) -> "Objective":
        """The same demonstrations, scenes and guide, planned with another planner config."""
        return Objective(self.robot, config, self.guide, self.demos, self.scenes, self.space, self.penalty, self.init,
                         self.max_problems, self.collision_weight)

    def subset(self, rows) -> "Objective":
        """The objective over the demonstrations ``rows`` only (e.g. a fold of a cross-validation)."""
        idx = torch.as_tensor(list(rows), dtype=torch.long, device=self.demos.device)
        guide = self.guide if self.guide.mean_ee.shape[0] == 1 else take_guide(self.guide, idx, self.num_demos)
        return Objective(self.robot, self.config, guide, self.demos[idx], self.scenes.take(idx), self.space,
                         self.penalty, self.init[idx], self.max_problems, self.collision_weight)

    @property
    def num_demos(self) -> int:
        return self.demos.shape[0]

    def fingerprint(self) -> str:
        """SHA-256 of everything L depends on (demos, scenes, guide, initial trajectories, planner
        settings, space, penalty); a checkpoint resumes only on the same objective."""
        h = hashlib.sha256()
        arrays = [self.demos, self.init, self.guide.mean_ee, self.guide.prec_ee, self.guide.var_max_ee,
                  self.guide.var_max_body, self.guide.mean_q]
        arrays += [t for kind in sorted(self.scenes.primitives) for _, t in sorted(self.scenes.primitives[kind].items())]
        for a in arrays:
            h.update(np.ascontiguousarray(a.detach().cpu().numpy()).tobytes())
        cfg = planner_config_to_dict(self.config)
        cfg.pop("weights", None)
        h.update(json.dumps([cfg, self.space, self.penalty, self.collision_weight], sort_keys=True).encode())
        return h.hexdigest()

    def _thetas(self, thetas) -> Tensor:
        w = torch.as_tensor(np.asarray(thetas, dtype=np.float64), dtype=self.demos.dtype, device=self.demos.device)
        if w.ndim == 1:
            w = w[None]
        if w.ndim != 2 or w.shape[1] != 4:
            raise ValueError(f"weights: expected (C, 4) [smooth, obs, demo, man], got {tuple(w.shape)}")
        return w

    def _settings(self, settings, C: int) -> dict:
        """The candidates' settings as (C,) tensors, name -> values (checked names)."""
        out = {}
        for name, v in (settings or {}).items():
            t = torch.as_tensor(np.asarray(v, dtype=np.float64), dtype=self.demos.dtype, device=self.demos.device).reshape(-1)
            if t.numel() != C:
                raise ValueError(f"settings: expected {C} values of {name} (one per candidate), got {t.numel()}")
            if name not in PlannerConfig.__dataclass_fields__ or name == "weights":
                raise ValueError(f"settings: '{name}' is not a planner setting")
            for x in sorted({float(x) for x in t.tolist()}):  # the config's own check, before any plan
                dataclasses.replace(self.config, **{name: x})
            out[name] = t
        return out

    def _chunk(self) -> int:
        if self.max_problems is not None:
            return self.max_problems
        return problems_that_fit(self.robot, self.demos.shape[1], self.config.subsamples, self.scenes, self.demos.device)

    def _plan(self, w: Tensor, settings: dict) -> tuple[Tensor, Tensor, Tensor]:
        """The C × M problems (candidate-major) in planner calls of at most :meth:`_chunk` problems,
        one planner per candidate where a setting of the optimizer's loop is searched;
        trajectories (C, M, N, D), collision-free flags (C, M) and least clearances (C, M)."""
        C, M = w.shape[0], self.num_demos
        loop = {k: v for k, v in settings.items() if k not in PROBLEM_SETTINGS}
        per_problem = {k: v for k, v in settings.items() if k in PROBLEM_SETTINGS}
        if loop:  # one planner per candidate: its loop runs with its own settings
            out = [self._plan_rows(Planner(self.robot, dataclasses.replace(self.config, **{k: float(v[c]) for k, v in loop.items()})),
                                   w[c : c + 1], {k: v[c : c + 1] for k, v in per_problem.items()}) for c in range(C)]
            return tuple(torch.cat(parts) for parts in zip(*out))
        return self._plan_rows(self.planner, w, per_problem)

    def _plan_rows(self, planner: Planner, w: Tensor, settings: dict) -> tuple[Tensor, Tensor, Tensor]:
        C, M = w.shape[0], self.num_demos
        N, D = self.demos.shape[1:]
        rows = torch.arange(C * M, device=w.device)
        traj = self.demos.new_empty(C * M, N, D)
        free = torch.zeros(C * M, dtype=torch.bool, device=w.device)
        clearance = self.demos.new_empty(C * M)
        size, start = min(self._chunk(), C * M), 0
        while start < C * M:
            r = rows[start : start + size]
            demo, cand = r % M, r // M
            try:
                res = planner.plan(self.init[demo], self.scenes.take(demo), take_guide(self.guide, demo, M),
                                   weights=w[cand], settings={k: v[cand] for k, v in settings.items()} or None)
            except (torch.OutOfMemoryError, MemoryError) as exc:
                if size == 1:
                    raise RuntimeError(f"out of memory planning one problem: {exc}") from None
                size = max(1, size // 2)  # the same plans in smaller calls
                continue
            traj[r], free[r], clearance[r] = res.trajectory, res.collision_free, res.min_clearance
            start += r.numel()
        return traj.reshape(C, M, N, D), free.reshape(C, M), clearance.reshape(C, M)

    def evaluate(self, thetas, batched: bool = True, settings=None) -> CandidateScores:
        """L of each of the C candidates: weights ``thetas`` (C, 4) (or (4,)) and, optionally,
        ``settings``: planner settings per candidate, name -> (C,) values (the margins and the
        metric per problem in the batched call, any other continuous setting by one planner per
        candidate); the settings not named keep the objective's config.

        ``batched``: one planner call of C × M problems (in chunks where they do not fit in
        memory; falls back to one call per candidate if it raises); otherwise one call per
        candidate. Non-finite L → ``penalty``. Each plan's L is its distance to its demonstration
        (eq. 31) plus ``collision_weight`` times its deepest penetration."""
        w = self._thetas(thetas)
        C, M = w.shape[0], self.num_demos
        N, D = self.demos.shape[1:]
        s = self._settings(settings, C)
        traj = self.demos.new_full((C, M, N, D), float("nan"))
        free = np.zeros((C, M), dtype=bool)
        clearance = np.full((C, M), np.nan)
        errors: list[str] = []
        done = False
        if batched:
            try:
                with torch.no_grad():
                    t, f, d = self._plan(w, s)
                traj, free, clearance, done = t, f.cpu().numpy(), d.cpu().numpy(), True
            except _PLAN_ERRORS as exc:
                errors.append(f"batched plan: {type(exc).__name__}: {exc}")
        if not done:
            for c in range(C):
                try:
                    with torch.no_grad():
                        t, f, d = self._plan(w[c : c + 1], {k: v[c : c + 1] for k, v in s.items()})
                    traj[c], free[c], clearance[c] = t[0], f[0].cpu().numpy(), d[0].cpu().numpy()
                except _PLAN_ERRORS as exc:  # stays NaN -> penalised
                    errors.append(f"candidate {c} {w[c].tolist()}: {type(exc).__name__}: {exc}")
        with torch.no_grad():
            demo = self.demos[None].expand(C, -1, -1, -1)
            dist = trajectory_distance(self.robot, traj.reshape(C * M, N, D), demo.reshape(C * M, N, D), self.space)
        dist = dist.reshape(C, M).cpu().numpy()
        penetration = np.where(np.isfinite(clearance), np.maximum(-clearance, 0.0), 0.0)
        per = dist + self.collision_weight * penetration
        raw = per.sum(1)
        bad = ~np.isfinite(raw)
        L = np.where(bad, self.penalty, raw)
        return CandidateScores(L=L, raw=raw, per_demo=per, penalized=bad, trajectories=traj, collision_free=free, errors=errors,
                          distance=dist, penetration=penetration)


# a quarter of the free memory for one planner call; bytes per body-sphere sample of a problem
MEMORY_FRACTION = 0.25


def _free_memory(device) -> int:
    device = torch.device(device)
    if device.type == "cuda":
        return int(torch.cuda.mem_get_info(device)[0])
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    pages = os.sysconf("SC_AVPHYS_PAGES") if hasattr(os, "sysconf") else 0
    return int(pages * os.sysconf("SC_PAGE_SIZE")) if pages else 4 << 30


def problems_that_fit(robot, num_waypoints: int, subsamples: int, scenes: Scene, device=None) -> int:
    """How many problems one planner call may hold: ``MEMORY_FRACTION`` of the free memory of
    ``device`` over an upper estimate of one problem's working set (the body-sphere samples'
    positions, Jacobians and distances to every obstacle of the largest scene, float64, with a
    factor of 8 for the temporaries of the evaluation and the trials)."""
    samples = (num_waypoints - 1) * subsamples + 1
    U, P, D = robot.num_body_spheres + 1, robot.task_dim, robot.dof
    K = max(1, int(scenes.num_obstacles.max())) if scenes.batch_size else 1
    per_problem = 8 * 8 * samples * U * (K + 3 * P * D + 16)
    return max(1, int(MEMORY_FRACTION * _free_memory(device if device is not None else "cpu") // per_problem))
