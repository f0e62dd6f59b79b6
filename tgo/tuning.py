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
    from tgo.avoidance import AvoidanceSet
    from tgo.tuning import TuningConfig, tune
    from tgo.tuning_objective import Objective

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
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .fields import check_fields, count, number
from .planner_config import TERM_NAMES, Weights
from .tuning_checkpoint import CHECKPOINT_VERSION, History, check_checkpoint, replay, write_checkpoint
from .tuning_objective import Evaluation, Objective

__all__ = ["DEFAULT_BOUNDS", "TuningConfig", "TuningResult", "tune", "CHECKPOINT_VERSION"]

DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "smooth": (0.1, 10.0),
    "obs": (30.0, 3000.0),
    "demo": (0.005, 0.5),
    "man": (0.003, 0.3),
}


@dataclasses.dataclass
class TuningConfig:
    """Settings of :func:`tune`.

    fixed: the weight kept constant (one of smooth, obs, demo, man) at ``fixed_value``; bounds:
    (lo, hi) > 0 per searched weight, searched in log10 space; init: "random" (uniform in the
    log box, from ``seed``) or 4 weights (the fixed one is ignored); sigma0: initial CMA-ES step
    in units of the normalized log box [0, 1]^k; generations: the generation budget (cma's own
    stopping rules may end earlier); seed >= 1."""

    fixed: str = "smooth"
    fixed_value: float = number(1.0, ge=0)
    bounds: Mapping[str, Sequence[float]] = dataclasses.field(default_factory=lambda: dict(DEFAULT_BOUNDS))
    popsize: int = count(10, low=2)
    generations: int = count(20, low=1)
    sigma0: float = number(0.25, gt=0, le=1)  # units of the normalized log box
    seed: int = count(1, low=1)  # cma treats seed 0 as 'random'
    init: Any = "random"

    def __post_init__(self):
        if self.fixed not in TERM_NAMES:
            raise ValueError(f"tuning: expected the fixed weight to be one of {list(TERM_NAMES)}, got '{self.fixed}'")
        check_fields(self, "tuning")
        b = {k: tuple(float(x) for x in v) for k, v in dict(self.bounds).items()}
        for name in self.searched:
            if name not in b:
                raise ValueError(f"tuning: no bounds for the searched weight '{name}'")
            lo, hi = b[name] if len(b[name]) == 2 else (float("nan"),) * 2
            if not (0 < lo < hi < math.inf):
                raise ValueError(f"tuning: expected bounds 0 < lo < hi for '{name}', got {list(b[name])}")
        self.bounds = b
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
    history = History()
    prior_wall = 0.0
    ckpt = Path(checkpoint) if checkpoint is not None else None
    if ckpt is not None and ckpt.is_file():
        state = json.loads(ckpt.read_text())
        check_checkpoint(ckpt, state, settings)
        replay(ckpt, state, es, config, history)
        prior_wall = float(state["wall_time_s"])
    resumed = len(history)

    t0 = time.perf_counter()
    bar = tqdm(total=config.generations, initial=min(resumed, config.generations), desc="CMA-ES", unit="gen",
               disable=not progress, dynamic_ncols=True)
    if resumed:
        bar.set_postfix(best_L=f"{history.best(config)[0]:.4g}", pen=sum(history.penalties))
    stop: dict = {}
    try:
        while len(history) < config.generations:
            stop = {k: v for k, v in es.stop().items()}
            if stop:
                break
            ev = _generation(es, objective, config, history)
            best, theta = history.best(config)
            if ckpt is not None:
                write_checkpoint(ckpt, settings, config, es, history, best, theta, prior_wall + time.perf_counter() - t0)
            bar.update(1)
            bar.set_postfix(best_L=f"{best:.4g}", pen=sum(history.penalties))
            if callback is not None:
                callback(len(history), {"best_L": best, "theta_best": theta, "L": history.L[-1], "penalized": ev.num_penalized})
    finally:
        bar.close()
    if not len(history):
        raise ValueError("tuning: no generation was evaluated (cma stopped at once: " + str(stop) + ")")
    if not stop and len(history) >= config.generations:
        stop = {"generations": config.generations}
    return _result(history, config, settings, stop, prior_wall + time.perf_counter() - t0, resumed)


def _generation(es, objective: Objective, config: TuningConfig, history: History) -> Evaluation:
    """One generation: ask for candidates, evaluate L for all of them in one batched call, tell
    cma, and record it in ``history`` (the first 20 planner errors are kept)."""
    X = es.ask()
    ev = objective.evaluate(config.to_theta(np.asarray(X)))
    F = [float(x) for x in ev.L]
    es.tell(X, F)
    history.penalties.append(ev.num_penalized)
    history.errors.extend(f"generation {len(history) + 1}: {e}" for e in ev.errors[: max(0, 20 - len(history.errors))])
    history.record(es, config, [[float(v) for v in x] for x in X], F)
    return ev


def _result(history: History, config: TuningConfig, settings: dict, stop: dict, wall: float, resumed: int) -> TuningResult:
    """The :class:`TuningResult` of a finished run."""
    best, theta = history.best(config)
    gen_best = [float(min(F)) for F in history.L]
    return TuningResult(
        theta_best=theta,
        best_L=best,
        L_history=gen_best,
        best_so_far=[float(x) for x in np.minimum.accumulate(gen_best)],
        mean_history=history.means,
        sigma_history=history.sigmas,
        evaluations=sum(len(F) for F in history.L),
        generations=len(history),
        penalties=int(sum(history.penalties)),
        penalties_history=[int(p) for p in history.penalties],
        wall_time_s=wall,
        resumed_from=resumed,
        errors=history.errors,
        stop={k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in stop.items()},
        config=settings,
    )
