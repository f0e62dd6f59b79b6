"""Automatic tuning of the cost weights by matching obstacle-avoiding demonstrations (Sec. III-D).

θ = [λ_smooth, λ_obs, λ_demo, λ_man] is tuned by CMA-ES (the ``cma`` package) on the objective of
eq. 31 (Algorithm 1),

    L(θ) = Σ_i ∫₀¹ ‖τ_θ^i(t) − τ_demo^i(t)‖ dt,

over M' avoidance demonstrations τ_demo^i, each recorded in its own obstacle scene s_obs^i; τ_θ^i
is the tgo plan in scene i with weights θ, started (as in the paper) from the mean of the guide
demonstrations. The integral is the trapezoid rule over the N waypoints (t_n = n/(N−1)). The
distance is measured in **end-effector space** (metres, ``space="ee"``, the default) or in
**joint space** (radians, ``space="joint"``); L has units of distance × (normalized) time.

One weight stays fixed (``fixed``, default ``"smooth"``, at ``fixed_value``), as in the paper;
the others are searched in log10 space inside ``bounds``: CMA-ES works on z ∈ [0, 1]^k with
log10 θ_j = log10 lo_j + z_j·(log10 hi_j − log10 lo_j), and cma's own bound handling keeps z in
the box. Every generation is ONE batched planner call of popsize × M' problems (scenes, guide
and initial trajectories repeated per candidate, weights a (B, 4) tensor). A non-finite L (a
diverging plan) is replaced by the finite ``penalty`` and counted in ``TuningResult.penalties``;
if the batched call itself raises, the generation is re-evaluated candidate by candidate and
only the failing candidates are penalised.

Reproducibility and resume: CMA-ES draws its normal samples from a private
``numpy.random.Generator`` seeded with ``seed`` (>= 1; cma itself treats seed 0 as "random", so
0 is refused), never from numpy's global RNG, and ``verbose=-9`` keeps cma from writing
``outcmaes/``. With ``checkpoint`` set, a JSON file (no pickle) is rewritten atomically after
every generation. It holds the settings, the seed, the generation count, the best-so-far, the
current mean, σ and covariance C (for inspection), a SHA-256 fingerprint of the objective (demos,
scenes, guide, planner settings) and every evaluated candidate with its L.
Resuming rebuilds the CMA-ES state exactly by replaying the stored generations through
``ask``/``tell`` without planning again (each replayed ``ask`` is checked against the stored
candidates), so an interrupted run continues from its last finished generation and ends with the
same result as an uninterrupted run with the same seed; a checkpoint written with other
settings or for another objective is refused with a ValueError.

Example::

    import torch, tgo
    from tgo.tuning import AvoidanceSet, Objective, TuningConfig, tune

    torch.set_num_threads(1)
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin(data.robot)
    train = data.subset("train")
    objective = Objective(robot, data.planner_config(), data.guide(robot), train.demos, train.scenes(), space="ee")
    result = tune(objective, TuningConfig(seed=1), checkpoint="tune.json")   # popsize 10, 20 generations
    result.theta_best, result.best_L, result.L_history, result.penalties, result.wall_time_s
    objective.evaluate([data.theta_star]).L       # L(θ*), the expert's own weights, for comparison
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from .demos import read_npz
from .distribution import TrajectoryDistribution
from .planner import TERM_NAMES, Planner, PlannerConfig, Weights
from .scene import Scene

__all__ = [
    "SPACES",
    "DEFAULT_BOUNDS",
    "AvoidanceSet",
    "trajectory_distance",
    "Evaluation",
    "Objective",
    "TuningConfig",
    "TuningResult",
    "tune",
    "planner_config_to_dict",
    "CHECKPOINT_VERSION",
]

SPACES = ("ee", "joint")
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "smooth": (0.1, 10.0),
    "obs": (30.0, 3000.0),
    "demo": (0.005, 0.5),
    "man": (0.003, 0.3),
}
CHECKPOINT_VERSION = 1
DATASET_VERSION = 1
SPLITS = ("train", "heldout")


# ---------------------------------------------------------------------------------------------
# the avoidance data set


def planner_config_to_dict(cfg: PlannerConfig) -> dict[str, Any]:
    """A JSON-able dict of a :class:`PlannerConfig` (enums as strings, weights as a dict)."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, Weights):
            v = dataclasses.asdict(v)
        elif hasattr(v, "value"):
            v = v.value
        out[f.name] = v
    return out


@dataclasses.dataclass
class AvoidanceSet:
    """Obstacle-avoiding demonstrations, each with its scene (``.npz`` without pickle).

    demos (M, N, D): joint trajectories over N waypoints, t in [0, 1]; centers (M, K, P) and
    radii (M, K): the circles/spheres of scene i (rows with radius < 0 are padding); split (M,):
    "train" or "heldout"; guide_demos (G, N, D): the aligned, resampled demonstrations whose
    distribution guides the planner; theta_star (4,): the expert's hidden weights (NaN when
    unknown, e.g. human data); settings: a JSON-able dict (planner settings, robot, generator
    parameters)."""

    demos: np.ndarray
    centers: np.ndarray
    radii: np.ndarray
    split: np.ndarray
    guide_demos: np.ndarray
    theta_star: np.ndarray
    settings: dict

    def __post_init__(self):
        self.demos = np.asarray(self.demos, dtype=np.float64)
        self.centers = np.asarray(self.centers, dtype=np.float64)
        self.radii = np.asarray(self.radii, dtype=np.float64)
        self.split = np.asarray(self.split).astype(str)
        self.guide_demos = np.asarray(self.guide_demos, dtype=np.float64)
        self.theta_star = np.asarray(self.theta_star, dtype=np.float64).reshape(-1)
        if self.demos.ndim != 3:
            raise ValueError(f"avoidance set: expected demos (M, N, D), got {self.demos.shape}")
        M, N, D = self.demos.shape
        if self.centers.ndim != 3:
            raise ValueError(f"avoidance set: expected scene centers (M, K, P), got {self.centers.shape}")
        S = self.centers.shape[0]
        if S != M:
            first = min(S, M)
            raise ValueError(
                f"avoidance set: expected one obstacle scene per demonstration, got {S} scenes for {M} "
                f"demonstrations (demonstration {first} has no scene)" if S < M else
                f"avoidance set: expected one obstacle scene per demonstration, got {S} scenes for {M} demonstrations"
            )
        if self.radii.shape != self.centers.shape[:2]:
            raise ValueError(f"avoidance set: expected radii of shape {self.centers.shape[:2]}, got {self.radii.shape}")
        for i in range(M):
            valid = self.radii[i] >= 0
            if not valid.any() or not np.isfinite(self.centers[i][valid]).all() or not np.isfinite(self.radii[i][valid]).all():
                raise ValueError(f"avoidance set: demonstration {i} has no scene (no finite obstacle in scene {i})")
        if not np.isfinite(self.demos).all():
            raise ValueError("avoidance set: demonstrations must be finite")
        if self.split.shape != (M,):
            raise ValueError(f"avoidance set: expected {M} split labels, got {self.split.shape}")
        bad = sorted(set(self.split) - set(SPLITS))
        if bad:
            raise ValueError(f"avoidance set: unknown split labels {bad}, expected {list(SPLITS)}")
        if self.guide_demos.ndim != 3 or self.guide_demos.shape[1:] != (N, D):
            raise ValueError(f"avoidance set: expected guide demos (G, {N}, {D}), got {self.guide_demos.shape}")
        if self.theta_star.shape != (4,):
            raise ValueError(f"avoidance set: expected theta_star of 4 values, got {self.theta_star.shape}")

    # ------------------------------------------------------------------ properties
    @property
    def robot(self) -> str:
        return str(self.settings.get("robot", "planar3"))

    @property
    def num_waypoints(self) -> int:
        return self.demos.shape[1]

    def __len__(self) -> int:
        return self.demos.shape[0]

    def subset(self, split: str) -> "AvoidanceSet":
        """The demonstrations of one split ("train" or "heldout")."""
        if split not in SPLITS:
            raise ValueError(f"avoidance set: unknown split '{split}', expected one of {list(SPLITS)}")
        idx = np.nonzero(self.split == split)[0]
        if idx.size == 0:
            raise ValueError(f"avoidance set: no demonstrations in split '{split}'")
        return dataclasses.replace(
            self, demos=self.demos[idx], centers=self.centers[idx], radii=self.radii[idx], split=self.split[idx]
        )

    def scenes(self, dtype=torch.float64, device=None) -> Scene:
        """The M scenes as one batched :class:`Scene` (padding obstacles are dropped)."""
        out = []
        for c, r in zip(self.centers, self.radii):
            valid = r >= 0
            out.append(Scene.spheres(torch.as_tensor(c[valid], dtype=dtype, device=device),
                                     torch.as_tensor(r[valid], dtype=dtype, device=device)))
        return Scene.stack(out)

    def guide(self, robot, dtype=torch.float64, device=None):
        """The (unconditioned, B = 1) distribution of the guide demonstrations."""
        dist = TrajectoryDistribution(robot, torch.as_tensor(self.guide_demos, dtype=dtype, device=device),
                                      cov_floor=float(self.settings.get("cov_floor", 0.01)))
        return dist.condition()

    def planner_config(self, **overrides) -> PlannerConfig:
        """The planner the demonstrations were made with (``settings['planner']``), with overrides."""
        d = dict(self.settings.get("planner", {}))
        d.pop("weights", None)
        d.update({k: v for k, v in overrides.items() if v is not None})
        return PlannerConfig(**d)

    def demos_tensor(self, dtype=torch.float64, device=None) -> Tensor:
        return torch.as_tensor(self.demos, dtype=dtype, device=device)

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(
            path,
            version=np.array(DATASET_VERSION),
            demos=self.demos,
            centers=self.centers,
            radii=self.radii,
            split=self.split.astype(np.str_),
            guide_demos=self.guide_demos,
            theta_star=self.theta_star,
            settings_json=np.array(json.dumps(self.settings, sort_keys=True)),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> "AvoidanceSet":
        path = Path(path)
        data = read_npz(path, "avoidance set")
        need = ("demos", "centers", "radii", "split", "guide_demos", "theta_star", "settings_json")
        missing = [k for k in need if k not in data]
        if missing:
            raise ValueError(f"avoidance set: {path}: missing keys {missing} (file has {sorted(data)})")
        version = int(data.get("version", DATASET_VERSION))
        if version != DATASET_VERSION:
            raise ValueError(f"avoidance set: {path}: expected format version {DATASET_VERSION}, got {version}")
        try:
            settings = json.loads(str(data["settings_json"]))
        except json.JSONDecodeError as exc:
            raise ValueError(f"avoidance set: {path}: settings_json is not valid JSON: {exc}") from exc
        try:
            return cls(data["demos"], data["centers"], data["radii"], data["split"], data["guide_demos"],
                       data["theta_star"], settings)
        except ValueError as exc:
            raise ValueError(f"{exc} ({path})") from None


# ---------------------------------------------------------------------------------------------
# the objective (eq. 31)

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


# ---------------------------------------------------------------------------------------------
# CMA-ES


@dataclasses.dataclass
class TuningConfig:
    """Settings of :func:`tune`.

    fixed: the weight kept constant (one of smooth, obs, demo, man) at ``fixed_value``; bounds:
    (lo, hi) > 0 per searched weight, searched in log10 space; init: "random" (uniform in the
    log box, from ``seed``) or 4 weights (the fixed one is ignored); sigma0: initial CMA-ES step
    in units of the normalized log box [0, 1]^k; generations: the generation budget (cma's own
    stopping rules may end earlier); seed >= 1."""

    fixed: str = "smooth"
    fixed_value: float = 1.0
    bounds: Mapping[str, Sequence[float]] = dataclasses.field(default_factory=lambda: dict(DEFAULT_BOUNDS))
    popsize: int = 10
    generations: int = 20
    sigma0: float = 0.25
    seed: int = 1
    init: Any = "random"

    def __post_init__(self):
        if self.fixed not in TERM_NAMES:
            raise ValueError(f"tuning: expected the fixed weight to be one of {list(TERM_NAMES)}, got '{self.fixed}'")
        if not (math.isfinite(self.fixed_value) and self.fixed_value >= 0):
            raise ValueError(f"tuning: expected a finite fixed_value >= 0, got {self.fixed_value}")
        b = {k: tuple(float(x) for x in v) for k, v in dict(self.bounds).items()}
        for name in self.searched:
            if name not in b:
                raise ValueError(f"tuning: no bounds for the searched weight '{name}'")
            lo, hi = b[name] if len(b[name]) == 2 else (float("nan"),) * 2
            if not (0 < lo < hi < math.inf):
                raise ValueError(f"tuning: expected bounds 0 < lo < hi for '{name}', got {list(b[name])}")
        self.bounds = b
        if int(self.popsize) < 2:
            raise ValueError(f"tuning: expected popsize >= 2, got {self.popsize}")
        if int(self.generations) < 1:
            raise ValueError(f"tuning: expected generations >= 1, got {self.generations}")
        if not 0 < self.sigma0 <= 1:
            raise ValueError(f"tuning: expected 0 < sigma0 <= 1 (units of the normalized log box), got {self.sigma0}")
        if int(self.seed) != self.seed or self.seed < 1:
            raise ValueError(f"tuning: expected an integer seed >= 1 (cma treats seed 0 as 'random'), got {self.seed}")
        self.popsize, self.generations, self.seed = int(self.popsize), int(self.generations), int(self.seed)
        if not (isinstance(self.init, str) and self.init == "random"):
            init = [float(x) for x in self.init]
            if len(init) != 4:
                raise ValueError(f"tuning: expected init 'random' or 4 weights, got {self.init}")
            for name, v in zip(TERM_NAMES, init):
                if name in self.searched and not self.bounds[name][0] <= v <= self.bounds[name][1]:
                    raise ValueError(f"tuning: initial {name} = {v} outside its bounds {list(self.bounds[name])}")
            self.init = init

    @property
    def searched(self) -> list[str]:
        return [n for n in TERM_NAMES if n != self.fixed]

    def _log_box(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.log10([self.bounds[n][0] for n in self.searched])
        hi = np.log10([self.bounds[n][1] for n in self.searched])
        return lo, hi

    def to_theta(self, z) -> np.ndarray:
        """Normalized CMA-ES coordinates (..., k) -> full weight vectors (..., 4)."""
        z = np.clip(np.asarray(z, dtype=np.float64), 0.0, 1.0)
        lo, hi = self._log_box()
        vals = 10.0 ** (lo + z * (hi - lo))
        out = np.empty(z.shape[:-1] + (4,))
        j = 0
        for i, name in enumerate(TERM_NAMES):
            if name == self.fixed:
                out[..., i] = self.fixed_value
            else:
                out[..., i] = vals[..., j]
                j += 1
        return out

    def to_z(self, theta) -> np.ndarray:
        """Full weight vectors (..., 4) -> normalized coordinates (..., k)."""
        theta = np.asarray(theta, dtype=np.float64)
        lo, hi = self._log_box()
        cols = [TERM_NAMES.index(n) for n in self.searched]
        return (np.log10(theta[..., cols]) - lo) / (hi - lo)

    def x0(self) -> np.ndarray:
        if isinstance(self.init, str):
            return np.random.default_rng([self.seed, 7]).uniform(0.0, 1.0, len(self.searched))
        return self.to_z(self.init)

    def to_dict(self) -> dict:
        return {
            "fixed": self.fixed, "fixed_value": self.fixed_value,
            "bounds": {k: list(v) for k, v in self.bounds.items() if k in self.searched},
            "popsize": self.popsize, "generations": self.generations, "sigma0": self.sigma0,
            "seed": self.seed, "init": self.init,
        }


@dataclasses.dataclass
class TuningResult:
    """Outcome of :func:`tune`. ``L_history[g]``: the best L of generation g; ``best_so_far[g]``:
    the best L up to g; ``mean_history[g]``: the CMA-ES mean after g as weights (4,);
    ``penalties``: candidates whose L was not finite (replaced by the penalty);
    ``resumed_from``: generations replayed from a checkpoint (0 for a fresh run); ``errors``: the
    first 20 messages of planner calls that raised during this tuning run (their candidates penalised)."""

    theta_best: np.ndarray
    best_L: float
    L_history: list[float]
    best_so_far: list[float]
    mean_history: list[list[float]]
    sigma_history: list[float]
    evaluations: int
    generations: int
    penalties: int
    penalties_history: list[int]
    wall_time_s: float
    resumed_from: int = 0
    errors: list = dataclasses.field(default_factory=list)
    stop: dict = dataclasses.field(default_factory=dict)
    config: dict = dataclasses.field(default_factory=dict)

    @property
    def weights(self) -> Weights:
        return Weights.from_sequence(self.theta_best)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["theta_best"] = [float(x) for x in self.theta_best]
        d["weights"] = dict(zip(TERM_NAMES, d["theta_best"]))
        return d


class _Randn:
    """np.random.randn-compatible normal sampler over a private Generator."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


def _make_es(config: TuningConfig):
    import cma

    opts = {
        "bounds": [0.0, 1.0],
        "popsize": config.popsize,
        "seed": float("nan"),  # not used: samples come from the private generator below
        "randn": _Randn(config.seed),
        "verbose": -9,
        "verb_disp": 0,
        "verb_log": 0,
        "maxiter": 10**9,
        "tolfun": 0.0,  # the generation budget decides; cma keeps tolx/conditioning stops
        "tolfunhist": 0.0,
        "tolflatfitness": 10**9,
    }
    return cma.CMAEvolutionStrategy(list(config.x0()), config.sigma0, opts)


def _atomic_write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def _es_state(es, config: TuningConfig) -> dict:
    return {
        "mean_z": [float(x) for x in es.mean],
        "mean_theta": [float(x) for x in config.to_theta(es.mean)],
        "sigma": float(es.sigma),
        "C": np.asarray(es.sm.C, dtype=np.float64).tolist(),
        "countiter": int(es.countiter),
    }


def tune(
    objective: Objective,
    config: TuningConfig | None = None,
    checkpoint: str | Path | None = None,
    progress: bool = True,
    callback: Callable[[int, dict], None] | None = None,
) -> TuningResult:
    """CMA-ES on ``objective`` (eq. 31) with the settings ``config``.

    checkpoint: a JSON file rewritten after every generation; if it exists (from the same
    settings), the run resumes after its last generation. progress: a tqdm bar (generation,
    best L, elapsed time). callback(generation, info) is called after every generation (an
    exception raised there, e.g. KeyboardInterrupt, interrupts the run after the checkpoint
    is written)."""
    from tqdm.auto import tqdm

    config = config or TuningConfig()
    settings = {"tuning": config.to_dict(), "space": objective.space, "penalty": objective.penalty,
                "num_demos": objective.num_demos, "objective": objective.fingerprint()}
    es = _make_es(config)
    history_z: list[list[list[float]]] = []
    history_f: list[list[float]] = []
    history_pen: list[int] = []
    errors: list[str] = []
    means: list[list[float]] = []
    sigmas: list[float] = []
    prior_wall = 0.0
    ckpt = Path(checkpoint) if checkpoint is not None else None
    if ckpt is not None and ckpt.is_file():
        state = json.loads(ckpt.read_text())
        if state.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint {ckpt}: expected version {CHECKPOINT_VERSION}, got {state.get('version')}")
        saved = {k: state["settings"].get(k) for k in settings}
        saved_t = dict(saved["tuning"]); now_t = dict(settings["tuning"])
        saved_t.pop("generations", None); now_t.pop("generations", None)  # the budget may be extended
        if saved_t != now_t or {k: v for k, v in saved.items() if k != "tuning"} != {k: v for k, v in settings.items() if k != "tuning"}:
            raise ValueError(
                f"checkpoint {ckpt}: written with other settings ({state['settings']}), now {settings}; "
                "use another checkpoint path or delete it"
            )
        stored = list(zip(state["z"], state["L"]))[: config.generations]  # a smaller budget replays less
        for g, (Z, F) in enumerate(stored):
            X = es.ask()
            if not np.allclose(np.asarray(X), np.asarray(Z), rtol=0, atol=1e-12):
                raise ValueError(f"checkpoint {ckpt}: replaying generation {g} gave other candidates than stored "
                                 "(another cma version?); cannot resume exactly")
            es.tell(X, list(F))
            history_z.append(Z)
            history_f.append(list(F))
            means.append([float(v) for v in config.to_theta(es.mean)])
            sigmas.append(float(es.sigma))
        history_pen = list(state["penalties_history"])[: len(history_f)]
        prior_wall = float(state["wall_time_s"])
    resumed = len(history_f)

    def best_so_far() -> tuple[float, np.ndarray]:
        flat = [(f, g, i) for g, F in enumerate(history_f) for i, f in enumerate(F)]
        f, g, i = min(flat)  # ties: the earliest
        return float(f), config.to_theta(history_z[g][i])

    t0 = time.perf_counter()
    bar = tqdm(total=config.generations, initial=min(resumed, config.generations), desc="CMA-ES", unit="gen",
               disable=not progress, dynamic_ncols=True)
    if resumed:
        bar.set_postfix(best_L=f"{best_so_far()[0]:.4g}", pen=sum(history_pen))
    stop: dict = {}
    try:
        while len(history_f) < config.generations:
            stop = {k: v for k, v in es.stop().items()}
            if stop:
                break
            X = es.ask()
            ev = objective.evaluate(config.to_theta(np.asarray(X)))
            F = [float(x) for x in ev.L]
            es.tell(X, F)
            history_z.append([[float(v) for v in x] for x in X])
            history_f.append(F)
            history_pen.append(ev.num_penalized)
            errors.extend(f"generation {len(history_f)}: {e}" for e in ev.errors[: max(0, 20 - len(errors))])
            means.append([float(v) for v in config.to_theta(es.mean)])
            sigmas.append(float(es.sigma))
            best, theta = best_so_far()
            wall = prior_wall + time.perf_counter() - t0
            if ckpt is not None:
                _atomic_write_json(ckpt, {
                    "version": CHECKPOINT_VERSION,
                    "settings": settings,
                    "seed": config.seed,
                    "generation": len(history_f),
                    "best_L": best,
                    "theta_best": [float(x) for x in theta],
                    **_es_state(es, config),
                    "z": history_z,
                    "L": history_f,
                    "penalties_history": history_pen,
                    "wall_time_s": wall,
                })
            bar.update(1)
            bar.set_postfix(best_L=f"{best:.4g}", pen=sum(history_pen))
            if callback is not None:
                callback(len(history_f), {"best_L": best, "theta_best": theta, "L": F, "penalized": ev.num_penalized})
    finally:
        bar.close()
    if not history_f:
        raise ValueError("tuning: no generation was evaluated (cma stopped at once: " + str(stop) + ")")
    if not stop and len(history_f) >= config.generations:
        stop = {"generations": config.generations}
    best, theta = best_so_far()
    gen_best = [float(min(F)) for F in history_f]
    return TuningResult(
        theta_best=theta,
        best_L=best,
        L_history=gen_best,
        best_so_far=[float(x) for x in np.minimum.accumulate(gen_best)],
        mean_history=means,
        sigma_history=sigmas,
        evaluations=sum(len(F) for F in history_f),
        generations=len(history_f),
        penalties=int(sum(history_pen)),
        penalties_history=[int(p) for p in history_pen],
        wall_time_s=prior_wall + time.perf_counter() - t0,
        resumed_from=resumed,
        errors=errors,
        stop={k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in stop.items()},
        config=settings,
    )
