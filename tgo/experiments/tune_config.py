"""Typed schema of the weight-tuning Hydra app (``conf/tune.yaml``, ``scripts/tune.py``).

:func:`register` stores it in Hydra's ConfigStore as ``tune_schema``, so a bad value or an
unknown key fails with Hydra's own message. Every ``planner`` field left ``null`` takes the
avoidance set's own setting (``settings['planner']`` of the ``.npz``), so the tuner plans
exactly as the expert did unless told otherwise.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Dict, List, Optional

from tgo.optim.planner_config import TERM_NAMES
from tgo.tuning.config import TuningConfig
from tgo.experiments.config import GradientName, StepName, name_enum

__all__ = ["SpaceName", "WeightName", "TunePlannerConfig", "TuneConfig", "register", "tuning_config"]


SpaceName = name_enum("SpaceName", ("ee", "joint"), __name__)
WeightName = name_enum("WeightName", TERM_NAMES, __name__)


def _default_bounds() -> dict:
    return {"smooth": [0.1, 10.0], "obs": [30.0, 3000.0], "demo": [0.005, 0.5], "man": [0.003, 0.3]}


@dataclasses.dataclass
class TunePlannerConfig:
    """Overrides of the avoidance set's planner settings; null = the set's own value."""

    step: Optional[StepName] = None
    iterations: Optional[int] = None
    tolerance: Optional[float] = None
    gradient_tolerance: Optional[float] = None
    subsamples: Optional[int] = None
    gradient: Optional[GradientName] = None
    max_backtracks: Optional[int] = None
    compile: Optional[bool] = None  # one compiled graph for the evaluation, reused by every generation


@dataclasses.dataclass
class TuneConfig:
    dataset: Optional[str] = None  # .npz avoidance set; None = the shipped tgo/data/planar_avoidance.npz
    space: SpaceName = SpaceName.ee  # distance of eq. 31: end effector (m) or joints (rad)
    fixed: WeightName = WeightName.smooth
    fixed_value: float = 1.0
    # (lo, hi) of every weight (the fixed and held ones' pairs are unused) and of any continuous
    # planner setting to search besides them (min_margin, margin_scale, ...)
    bounds: Dict[str, List[float]] = dataclasses.field(default_factory=_default_bounds)
    scales: Dict[str, str] = dataclasses.field(default_factory=dict)  # log | linear (default: log weights, linear settings)
    hold: Dict[str, float] = dataclasses.field(default_factory=dict)  # weights kept at a value, not searched
    widen: int = 2  # times the box may widen past a bound the best point ends on
    widen_generations: Optional[int] = None  # generations after a widening; None = generations
    default_weights: List[float] = dataclasses.field(default_factory=lambda: [1.0, 1000.0, 0.01, 0.0])  # the reference "default configuration"
    grid: int = 0  # > 1: also evaluate a grid of that many values per searched parameter on the held-out scenes
    popsize: int = 10
    generations: int = 20
    sigma0: float = 0.25  # initial CMA-ES step, in units of the normalized log box
    seed: int = 1  # >= 1 (cma treats 0 as "random")
    init: Optional[list[float]] = None  # 4 initial weights; None = random in the log box (from seed)
    penalty: float = 1000.0  # L of a candidate whose plan gives a non-finite L
    collision_weight: float = 1.0  # L added per metre of a plan's deepest penetration (0: eq. 31 as written)
    planner: TunePlannerConfig = dataclasses.field(default_factory=TunePlannerConfig)
    heldout: bool = True  # also evaluate θ̂ and θ* on the held-out scenes
    checkpoint: Optional[str] = "checkpoint.json"  # relative to the run dir; None = no checkpoint/resume
    threads: int = 1  # torch intra-op threads; 0 keeps torch's default
    progress: bool = True
    rerun: bool = True
    figures: bool = True


def register() -> None:
    """Register the schema with Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="tune_schema", node=TuneConfig)


def _value(x):
    return x.value if isinstance(x, enum.Enum) else x


def tuning_config(cfg):
    """A :class:`tgo.tuning.config.TuningConfig` from a composed ``TuneConfig`` (DictConfig or dataclass)."""
    fixed = _value(cfg.fixed)
    hold = {str(k): float(v) for k, v in cfg.hold.items()}
    weights = [n for n in TERM_NAMES if n != fixed and n not in hold]
    # the weights' pairs that are searched, and every setting's
    bounds = {str(n): [float(x) for x in v] for n, v in cfg.bounds.items() if n not in TERM_NAMES or n in weights}
    return TuningConfig(
        fixed=fixed,
        fixed_value=float(cfg.fixed_value),
        bounds=bounds,
        scales={str(k): str(v) for k, v in cfg.scales.items()},
        hold=hold,
        widen=int(cfg.widen),
        widen_generations=None if cfg.widen_generations is None else int(cfg.widen_generations),
        popsize=int(cfg.popsize),
        generations=int(cfg.generations),
        sigma0=float(cfg.sigma0),
        seed=int(cfg.seed),
        init="random" if cfg.init is None else [float(x) for x in cfg.init],
    )
