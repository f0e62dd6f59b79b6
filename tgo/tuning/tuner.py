"""Automatic tuning of the planner from obstacle-avoiding demonstrations (Sec. III-D, Algorithm 1).

CMA-ES (the ``cma`` package) minimises the objective of eq. 31,

    L(θ) = Σ_i ∫₀¹ ‖τ_θ^i(t) − τ_demo^i(t)‖ dt,

over M' avoidance demonstrations τ_demo^i, each recorded in its own obstacle scene s_obs^i; τ_θ^i
is the tgo plan in scene i with the parameters θ (:mod:`tgo.tuning.objective`). θ holds the
cost weights of eq. 10 and, besides them, any continuous planner setting: the obstacle margin
``min_margin`` and its variance scaling ``margin_scale`` above all, since the obstacle term is
zero beyond its margin whatever its weight. The search space (:mod:`tgo.tuning.space`) names
each parameter with its bounds and its scale (log or linear); one weight stays fixed
(``fixed``, default ``"smooth"``, at ``fixed_value``), as in the paper, and ``hold`` keeps
others at given values. CMA-ES works on z ∈ [0, 1]^k, with cma's own bound handling keeping z
in the box. Every generation is ONE batched planner call of popsize × M' problems (weights
(B, 4), margins and metric per problem; a setting of the optimizer's loop, such as
``damping``, takes one call per candidate), in chunks where it does not fit in memory. A
non-finite L (a diverging plan) is replaced by the finite ``penalty`` and counted in
``TuningResult.penalties``; if a planner call itself raises, the generation is re-evaluated
candidate by candidate and only the failing candidates are penalised.

No silent bound: when the best point lies on the edge of the box (within ``bound_tolerance``
of it, in normalized coordinates) the box widens past that edge (a decade on a log scale, the
box's width on a linear one, never past the setting's own limits) and CMA-ES goes on from the
best point for ``widen_generations`` more, at most ``widen`` times. What still ends on a bound
is listed in ``TuningResult.on_bound`` (with ``limit`` true where the bound is the setting's own
limit, such as ``margin_scale = 0``: the data then ask for no variance scaling at all).

Reproducibility and resume: CMA-ES draws its normal samples from a private
``numpy.random.Generator`` seeded with ``seed`` (>= 1; cma itself treats seed 0 as "random", so
0 is refused), never from numpy's global RNG, and ``verbose=-9`` keeps cma from writing
``outcmaes/``. With ``checkpoint`` set, a JSON file (no pickle) is rewritten atomically after
every generation (:mod:`tgo.tuning.checkpoint`). Resuming rebuilds the CMA-ES state exactly by
replaying the stored generations (and widenings) without planning again, so an interrupted
run ends with the same result as an uninterrupted one; a checkpoint written with other
settings or for another objective is refused with a ValueError.

Example::

    import torch, tgo
    from tgo.tuning.avoidance import AvoidanceSet
    from tgo.tuning.config import TuningConfig
    from tgo.tuning.tuner import tune
    from tgo.tuning.objective import Objective

    torch.set_num_threads(1)
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    robot = tgo.Robot.builtin(data.robot)
    train = data.subset("train")
    objective = Objective(robot, data.planner_config(), data.guide(robot), train.demos, train.scenes(), space="ee")
    result = tune(objective, TuningConfig(seed=1), checkpoint="tune.json")   # popsize 10, 20 generations
    result.theta_best, result.best_L, result.L_history, result.on_bound, result.wall_time_s
    objective.evaluate([data.theta_star]).L       # L(θ*), the expert's own weights, for comparison
    # margins too: min_margin searched linearly in [1, 15] cm, the variance scaling in [0, 4]
    cfg = TuningConfig(bounds={"obs": (30, 3000), "demo": (0.005, 0.5), "min_margin": (0.01, 0.15),
                               "margin_scale": (0.0, 4.0)}, hold={"man": 0.0})
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from tgo.optim.planner_config import TERM_NAMES, Weights
from tgo.tuning.checkpoint import CHECKPOINT_VERSION, History, check_checkpoint, replay, write_checkpoint
from tgo.tuning.objective import CandidateScores, Objective
from tgo.tuning.space import SCALES, SearchSpace
from tgo.tuning.config import TuningConfig

__all__ = ["TuningResult", "tune", "CHECKPOINT_VERSION"]

@dataclasses.dataclass
class TuningResult:
    """Outcome of :func:`tune`. ``theta_best``: the best weights (4,); ``values_best``: every
    weight and searched setting of the best point; ``L_history[g]``: the best L of generation
    g; ``best_so_far[g]``: the best L up to g; ``mean_history[g]``: the CMA-ES mean after g as
    weights (4,); ``penalties``: candidates whose L was not finite (replaced by the penalty);
    ``resumed_from``: generations replayed from a checkpoint (0 for a fresh run); ``errors``: the
    first 20 messages of planner calls that raised (their candidates penalised);
    ``widenings``: each widening of the box (after which generation, which bounds, the new
    box); ``on_bound``: the parameters whose best value still lies on a bound (name, side,
    bound, value, limit); ``space``: the final search space; ``final_std``: CMA-ES's final
    standard deviation along each axis, in units of the final box."""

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
    values_best: dict = dataclasses.field(default_factory=dict)
    widenings: list = dataclasses.field(default_factory=list)
    on_bound: list = dataclasses.field(default_factory=list)
    space: dict = dataclasses.field(default_factory=dict)
    final_std: dict = dataclasses.field(default_factory=dict)

    @property
    def weights(self) -> Weights:
        return Weights.from_sequence(self.theta_best)

    @property
    def settings_best(self) -> dict:
        """The searched planner settings of the best point (name -> value)."""
        return {k: v for k, v in self.values_best.items() if k not in TERM_NAMES}

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["theta_best"] = [float(x) for x in self.theta_best]
        d["weights"] = dict(zip(TERM_NAMES, d["theta_best"]))
        return d


class _Randn:
    """np.random.randn-compatible normal sampler over a private Generator."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape):
        return self.rng.standard_normal(shape)


def _make_es(x0, sigma0: float, popsize: int, seed):
    import cma

    opts = {
        "bounds": [0.0, 1.0],
        "popsize": popsize,
        "seed": float("nan"),  # not used: samples come from the private generator below
        "randn": _Randn(seed),
        "verbose": -9,
        "verb_disp": 0,
        "verb_log": 0,
        "maxiter": 10**9,
        "tolfun": 0.0,  # the generation budget decides; cma keeps tolx/conditioning stops
        "tolfunhist": 0.0,
        "tolflatfitness": 10**9,
    }
    return cma.CMAEvolutionStrategy(list(np.clip(x0, 0.0, 1.0)), sigma0, opts)


def _round_seed(config: TuningConfig, r: int):
    return config.seed if r == 0 else [config.seed, 1000 + r]


def _new_round(config: TuningConfig, history: History, space: SearchSpace, x0, start: int, widened=None) -> Any:
    """Start search round ``len(history.rounds)`` on ``space`` from ``x0``: a fresh CMA-ES."""
    r = len(history.rounds)
    history.rounds.append({"space": space.to_dict(), "x0": [float(x) for x in x0], "start": start,
                           **({"widened": widened} if widened is not None else {})})
    return _make_es(np.asarray(x0), config.sigma0, config.popsize, _round_seed(config, r))


def _round_budget(config: TuningConfig, r: int) -> int:
    return config.generations if r == 0 else (config.widen_generations or config.generations)


def tune(
    objective: Objective,
    config: TuningConfig | None = None,
    checkpoint: str | Path | None = None,
    progress: bool = True,
    callback: Callable[[int, dict], None] | None = None,
    label: str = "CMA-ES",
) -> TuningResult:
    """CMA-ES on ``objective`` (eq. 31) with the settings ``config``.

    checkpoint: a JSON file rewritten after every generation; if it exists (from the same
    settings), the run resumes after its last generation. progress: a tqdm bar (generation,
    best L, elapsed and remaining time). callback(generation, info) is called after every
    generation (an exception raised there, e.g. KeyboardInterrupt, interrupts the run after the
    checkpoint is written). label: the progress bar's title."""
    from tqdm.auto import tqdm

    config = config or TuningConfig()
    settings = {"tuning": config.to_dict(), "space": objective.space, "penalty": objective.penalty,
                "num_demos": objective.num_demos, "objective": objective.fingerprint()}
    history = History()
    prior_wall = 0.0
    ckpt = Path(checkpoint) if checkpoint is not None else None
    es = None
    if ckpt is not None and ckpt.is_file():
        state = json.loads(ckpt.read_text())
        check_checkpoint(ckpt, state, settings)
        es = replay(ckpt, state, config, history, _make_es_for_round(config))
        prior_wall = float(state["wall_time_s"])
    if es is None:
        es = _new_round(config, history, config.space, config.x0(), 0)
    resumed = len(history)

    t0 = time.perf_counter()
    total = sum(_round_budget(config, r) for r in range(len(history.rounds))) if history.rounds else config.generations
    bar = tqdm(total=total, initial=min(resumed, total), desc=label, unit="gen", disable=not progress, dynamic_ncols=True)
    if resumed:
        bar.set_postfix(best_L=f"{history.best()[0]:.4g}", pen=sum(history.penalties))
    stop: dict = {}
    try:
        while True:
            r = len(history.rounds) - 1
            space = SearchSpace.from_dict(history.rounds[r]["space"])
            done_in_round = len(history) - history.rounds[r]["start"]
            stop = {k: v for k, v in es.stop().items()} if done_in_round else {}
            if done_in_round >= _round_budget(config, r) or stop:
                nxt = _widening(config, history, space)
                if nxt is None:
                    break
                bar.total = len(history) + _round_budget(config, r + 1)  # the widened search's generations
                bar.refresh()
                wide, x0, info = nxt
                es = _new_round(config, history, wide, x0, len(history), info)
                continue
            ev = _generation(es, objective, space, history)
            best, values = history.best()
            if ckpt is not None:
                write_checkpoint(ckpt, settings, config, es, history, best, values,
                                 prior_wall + time.perf_counter() - t0)
            bar.update(1)
            bar.set_postfix(best_L=f"{best:.4g}", pen=sum(history.penalties), **({"round": r} if r else {}))
            if callback is not None:
                callback(len(history), {"best_L": best, "theta_best": _weights_of(values), "values_best": values,
                                        "L": history.L[-1], "penalized": ev.num_penalized})
    finally:
        bar.close()
    if not len(history):
        raise ValueError("tuning: no generation was evaluated (cma stopped at once: " + str(stop) + ")")
    if not stop:
        stop = {"generations": len(history)}
    return _result(history, config, settings, stop, prior_wall + time.perf_counter() - t0, resumed, es)


def _make_es_for_round(config: TuningConfig):
    """The factory that :func:`tgo.tuning.checkpoint.replay` rebuilds each stored round's CMA-ES with."""
    return lambda r, x0: _make_es(np.asarray(x0), config.sigma0, config.popsize, _round_seed(config, r))


def _weights_of(values: Mapping[str, float]) -> np.ndarray:
    return np.array([values[n] for n in TERM_NAMES])


def _widening(config: TuningConfig, history: History, space: SearchSpace):
    """(the widened space, the best point's coordinates in it) for the next round, or None when
    the search is over: no bound reached, no widening left, or only the settings' own limits."""
    if len(history.rounds) - 1 >= config.widen:
        return None
    _, values = history.best()
    sides = space.on_bounds(space.encode(values), config.bound_tolerance)
    if not sides:
        return None
    wide, stuck = space.widened(sides)
    if len(stuck) == len(sides):
        return None
    info = {"after_generation": len(history), "sides": {k: v for k, v in sides.items() if k not in stuck},
            "space": wide.to_dict()["parameters"]}
    return wide, wide.encode(values), info


def _generation(es, objective: Objective, space: SearchSpace, history: History) -> CandidateScores:
    """One generation: ask for candidates, evaluate L for all of them in one batched call, tell
    cma, and record it in ``history`` (the first 20 planner errors are kept)."""
    X = np.asarray(es.ask())
    cands = space.decode(X)
    ev = objective.evaluate(cands.weights, settings=cands.settings or None)
    F = [float(x) for x in ev.L]
    es.tell(list(X), F)
    history.penalties.append(ev.num_penalized)
    history.errors.extend(f"generation {len(history) + 1}: {e}" for e in ev.errors[: max(0, 20 - len(history.errors))])
    history.record(es, space, [[float(v) for v in x] for x in X], F)
    return ev


def bound_report(space: SearchSpace, values: Mapping[str, float], tolerance: float) -> list[dict]:
    """The parameters whose ``values`` lie on a bound of ``space``: name, side, bound, value and
    ``limit`` (true where that bound is the setting's own limit and cannot widen)."""
    sides = space.on_bounds(space.encode(values), tolerance)
    _, stuck = space.widened(sides)
    out = []
    for p in space.parameters:
        if p.name in sides:
            side = sides[p.name]
            out.append({"name": p.name, "side": side, "bound": p.low if side == "low" else p.high,
                        "value": float(values[p.name]), "limit": p.name in stuck})
    return out


def _result(history: History, config: TuningConfig, settings: dict, stop: dict, wall: float, resumed: int, es) -> TuningResult:
    """The :class:`TuningResult` of a finished run."""
    best, values = history.best()
    space = SearchSpace.from_dict(history.rounds[-1]["space"])
    gen_best = [float(min(F)) for F in history.L]
    std = np.asarray(es.sigma * np.sqrt(np.diag(es.sm.C)), dtype=np.float64) if es is not None else np.full(len(space), math.nan)
    return TuningResult(
        theta_best=_weights_of(values),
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
        values_best=values,
        widenings=history.widenings,
        on_bound=bound_report(space, values, config.bound_tolerance),
        space=space.to_dict(),
        final_std={p.name: float(s) for p, s in zip(space.parameters, std)},
    )


__all__ += ["bound_report", "SCALES"]
