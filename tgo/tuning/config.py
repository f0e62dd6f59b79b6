"""The tuner's settings: :class:`TuningConfig` (the search space, the CMA-ES budget, the widening of
bounds, the checkpoint) and the default bounds of the weights.

Example::

    from tgo.tuning.config import TuningConfig
    cfg = TuningConfig(popsize=10, generations=20, seed=1)    # eq. 31 over the weights, smooth fixed
    cfg.space.names                                            # the searched parameters: obs, demo, man
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

import numpy as np

from tgo.core.checked_fields import check_fields, count, number
from tgo.optim.planner_config import TERM_NAMES
from tgo.tuning.space import Parameter, SearchSpace

__all__ = ["DEFAULT_BOUNDS", "TuningConfig"]


DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "smooth": (0.1, 10.0),
    "obs": (30.0, 3000.0),
    "demo": (0.005, 0.5),
    "man": (0.003, 0.3),
}


@dataclasses.dataclass
class TuningConfig:
    """Settings of :func:`tune`.

    fixed: the weight kept constant (one of smooth, obs, demo, man) at ``fixed_value``; hold:
    other weights kept at given values (``{"man": 0.0}``); bounds: (lo, hi) per searched
    parameter: every weight that is neither fixed nor held (these need bounds), and any
    continuous planner setting named here (``min_margin``, ``margin_scale``, ...); scales:
    ``log`` or ``linear`` per parameter (default: log for weights, linear for settings); init:
    "random" (uniform in the box, from ``seed``), 4 weights, or a mapping of parameter values
    (the others start at the box's centre); sigma0: initial CMA-ES step in units of the
    normalized box [0, 1]^k; generations: the generation budget (cma's own stopping rules may
    end earlier); seed >= 1. widen: how many times the box may widen past a bound that the best
    point ends on (0: never, only report it); widen_generations: the generations after each
    widening (default: ``generations``); bound_tolerance: how close to an edge, in normalized
    coordinates, counts as on it."""

    fixed: str = "smooth"
    fixed_value: float = number(1.0, ge=0)
    bounds: Mapping[str, Sequence[float]] = dataclasses.field(default_factory=lambda: dict(DEFAULT_BOUNDS))
    scales: Mapping[str, str] = dataclasses.field(default_factory=dict)
    hold: Mapping[str, float] = dataclasses.field(default_factory=dict)
    popsize: int = count(10, low=2)
    generations: int = count(20, low=1)
    sigma0: float = number(0.25, gt=0, le=1)  # units of the normalized box
    seed: int = count(1, low=1)  # cma treats seed 0 as 'random'
    init: Any = "random"
    widen: int = count(2)
    widen_generations: int | None = count(None, low=1, optional=True)
    bound_tolerance: float = number(0.01, ge=0, lt=0.5)

    def __post_init__(self):
        if self.fixed not in TERM_NAMES:
            raise ValueError(f"tuning: expected the fixed weight to be one of {list(TERM_NAMES)}, got '{self.fixed}'")
        check_fields(self, "tuning")
        self.bounds = {str(k): tuple(float(x) for x in v) for k, v in dict(self.bounds).items()}
        self.scales = {str(k): str(v) for k, v in dict(self.scales or {}).items()}
        self.hold = {str(k): float(v) for k, v in dict(self.hold or {}).items()}
        for name, pair in self.bounds.items():
            if len(pair) != 2:
                raise ValueError(f"tuning: expected bounds [lo, hi] for '{name}', got {list(pair)}")
        for name in self.hold:
            if name not in TERM_NAMES or name == self.fixed:
                raise ValueError(f"tuning: hold: expected weights other than the fixed '{self.fixed}', got '{name}'")
        for name in self.scales:
            if name not in self.searched:
                raise ValueError(f"tuning: scales: '{name}' is not searched (searched: {self.searched})")
        for name in (n for n in TERM_NAMES if n in self.searched):
            if name not in self.bounds:
                raise ValueError(f"tuning: no bounds for the searched weight '{name}'")
        self._space = SearchSpace([Parameter(n, *self.bounds[n], self.scales.get(n, "log" if n in TERM_NAMES else "linear"))
                                   for n in self.searched], {self.fixed: self.fixed_value, **self.hold})
        if not (isinstance(self.init, str) and self.init == "random"):
            init = dict(zip(TERM_NAMES, self.init)) if not isinstance(self.init, Mapping) else dict(self.init)
            if not isinstance(self.init, Mapping) and len(list(self.init)) != 4:
                raise ValueError(f"tuning: expected init 'random', 4 weights or a mapping of values, got {self.init}")
            init = {str(k): float(v) for k, v in init.items()}
            for p in self._space.parameters:
                if p.name in init and not p.low <= init[p.name] <= p.high:
                    raise ValueError(f"tuning: initial {p.name} = {init[p.name]} outside its bounds {[p.low, p.high]}")
            self.init = init if isinstance(self.init, Mapping) else [init[n] for n in TERM_NAMES]

    @property
    def searched(self) -> list[str]:
        """The searched parameters, in CMA-ES order: the weights (neither fixed nor held), then the settings."""
        weights = [n for n in TERM_NAMES if n != self.fixed and n not in self.hold]
        return weights + [n for n in self.bounds if n not in TERM_NAMES]

    @property
    def space(self) -> SearchSpace:
        return self._space

    def to_theta(self, z) -> np.ndarray:
        """Normalized CMA-ES coordinates (..., k) -> full weight vectors (..., 4)."""
        z = np.asarray(z, dtype=np.float64)
        return self._space.decode(z.reshape(-1, z.shape[-1])).weights.reshape(z.shape[:-1] + (4,))

    def to_z(self, theta) -> np.ndarray:
        """Full weight vectors (..., 4) -> normalized coordinates (..., k) (weights only)."""
        theta = np.asarray(theta, dtype=np.float64)
        return np.stack([p.encode(theta[..., TERM_NAMES.index(p.name)]) for p in self._space.parameters], -1)

    def x0(self) -> np.ndarray:
        if isinstance(self.init, str):
            return np.random.default_rng([self.seed, 7]).uniform(0.0, 1.0, len(self.searched))
        values = dict(zip(TERM_NAMES, self.init)) if isinstance(self.init, list) else self.init
        return np.array([float(p.encode(values[p.name])) if p.name in values else 0.5 for p in self._space.parameters])

    def to_dict(self) -> dict:
        d = {
            "fixed": self.fixed, "fixed_value": self.fixed_value,
            "bounds": {k: list(v) for k, v in self.bounds.items() if k in self.searched},
            "popsize": self.popsize, "generations": self.generations, "sigma0": self.sigma0,
            "seed": self.seed, "init": self.init,
        }
        if self.hold or any(n not in TERM_NAMES for n in self.searched) or self.scales:
            d.update(hold=self.hold, scales={p.name: p.scale for p in self._space.parameters})
        d.update(widen=self.widen, widen_generations=self.widen_generations, bound_tolerance=self.bound_tolerance)
        return d
