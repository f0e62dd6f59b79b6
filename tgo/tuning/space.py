"""The tuner's search space: the cost weights and continuous planner settings that CMA-ES
searches, each with its bounds and its scale, and the normalized box [0, 1]^k it searches in.

A :class:`Parameter` is a weight of eq. 10 (``smooth``, ``obs``, ``demo``, ``man``) or any
continuous :class:`tgo.PlannerConfig` setting (``min_margin``, ``margin_scale``, ``k_w2``, ...),
searched between ``low`` and ``high`` in ``log`` (log10) or ``linear`` scale: CMA-ES works on
z ∈ [0, 1], and the value is 10^(log10 low + z·(log10 high − log10 low)) or low + z·(high − low).
A :class:`SearchSpace` is the searched parameters plus the weights it holds fixed. When a search
ends on a bound, :meth:`SearchSpace.widened` gives the box that goes on past it (a decade on a
log scale, the box's width on a linear one), never past the setting's own limits (a weight is
>= 0, ``min_margin`` > 0, ``metric_floor`` <= 1, ...).

Example::

    from tgo.tuning.space import Parameter, SearchSpace
    space = SearchSpace([Parameter("obs", 30, 3000), Parameter("min_margin", 0.01, 0.15, "linear")],
                        fixed={"smooth": 1.0, "demo": 0.01, "man": 0.0})
    c = space.decode([[0.5, 0.5]])            # Candidates: weights (1, 4), settings {"min_margin": (1,)}
    c.weights, c.settings, space.values([0.5, 0.5])   # ..., {"obs": 300.0, "min_margin": 0.08}
    space.widened({"obs": "high"})            # obs searched in [30, 30000]
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np

from tgo.core.checked_fields import field_range, field_type
from tgo.optim.planner import PROBLEM_SETTINGS
from tgo.optim.planner_config import TERM_NAMES, PlannerConfig

__all__ = ["SCALES", "TUNABLE_SETTINGS", "Parameter", "Candidates", "SearchSpace"]

SCALES = ("log", "linear")
# every continuous setting of the planner; the problem settings (margins, metric) are planned
# per problem in one batched call, the others (the loop's) one candidate per planner call
TUNABLE_SETTINGS = tuple(f.name for f in dataclasses.fields(PlannerConfig) if field_type(f) is float)


def _limits(name: str) -> tuple[float, bool, float, bool]:
    """(low, low is strict, high, high is strict): where a parameter's values may lie at all."""
    if name in TERM_NAMES:
        return 0.0, False, math.inf, True
    gt, ge, lt, le = field_range(next(f for f in dataclasses.fields(PlannerConfig) if f.name == name))
    low, low_strict = (gt, True) if gt is not None else (ge, False) if ge is not None else (-math.inf, True)
    high, high_strict = (lt, True) if lt is not None else (le, False) if le is not None else (math.inf, True)
    return low, low_strict, high, high_strict


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One searched parameter: a weight or a continuous planner setting, its bounds and scale."""

    name: str
    low: float
    high: float
    scale: str = "log"

    def __post_init__(self):
        if self.name not in TERM_NAMES and self.name not in TUNABLE_SETTINGS:
            raise ValueError(f"tuning: cannot search '{self.name}': expected a weight ({', '.join(TERM_NAMES)}) or a "
                             f"continuous planner setting ({', '.join(TUNABLE_SETTINGS)})")
        if self.scale not in SCALES:
            raise ValueError(f"tuning: expected the scale of '{self.name}' to be one of {list(SCALES)}, got '{self.scale}'")
        lo, hi = float(self.low), float(self.high)
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"tuning: expected bounds lo < hi for '{self.name}', got {[lo, hi]}")
        if self.scale == "log" and not lo > 0:
            raise ValueError(f"tuning: expected bounds 0 < lo < hi for '{self.name}' (log scale), got {[lo, hi]}; "
                             "use the linear scale for a range that includes 0")
        a, a_strict, b, b_strict = _limits(self.name)
        if lo < a or (a_strict and lo <= a) or hi > b or (b_strict and hi >= b):
            raise ValueError(f"tuning: bounds {[lo, hi]} of '{self.name}' leave its range "
                             f"{'(' if a_strict else '['}{a:g}, {b:g}{')' if b_strict else ']'}")

    @property
    def is_setting(self) -> bool:
        return self.name not in TERM_NAMES

    def decode(self, z) -> np.ndarray:
        """Normalized coordinates (clipped to [0, 1]) -> values."""
        z = np.clip(np.asarray(z, dtype=np.float64), 0.0, 1.0)
        if self.scale == "log":
            lo, hi = math.log10(self.low), math.log10(self.high)
            return 10.0 ** (lo + z * (hi - lo))
        return self.low + z * (self.high - self.low)

    def encode(self, value) -> np.ndarray:
        """Values -> normalized coordinates (not clipped)."""
        v = np.asarray(value, dtype=np.float64)
        if self.scale == "log":
            lo, hi = math.log10(self.low), math.log10(self.high)
            return (np.log10(v) - lo) / (hi - lo)
        return (v - self.low) / (self.high - self.low)

    def widened(self, side: str) -> "Parameter | None":
        """The parameter with its ``side`` ("low" or "high") bound moved out by a decade (log)
        or by the box's width (linear), within the setting's own limits; None where the bound
        is that limit already."""
        a, a_strict, b, b_strict = _limits(self.name)
        lo, hi = self.low, self.high
        if side == "low":
            new = lo / 10.0 if self.scale == "log" else lo - (hi - lo)
            if a_strict or self.scale == "log":  # stay off an open limit: go a tenth of the way to it
                new = max(new, a + 0.1 * (lo - a)) if math.isfinite(a) else new
            else:
                new = max(new, a)
            return dataclasses.replace(self, low=new) if new < lo else None
        if side != "high":
            raise ValueError(f"tuning: expected the side 'low' or 'high', got {side!r}")
        new = hi * 10.0 if self.scale == "log" else hi + (hi - lo)
        if math.isfinite(b):
            new = min(new, b - 0.1 * (b - hi)) if b_strict else min(new, b)
        return dataclasses.replace(self, high=new) if new > hi else None

    def to_dict(self) -> dict:
        return {"low": self.low, "high": self.high, "scale": self.scale}


@dataclasses.dataclass
class Candidates:
    """Decoded candidates: weights (C, 4) [smooth, obs, demo, man] and the searched settings,
    name -> (C,)."""

    weights: np.ndarray
    settings: dict

    def __len__(self) -> int:
        return self.weights.shape[0]

    def row(self, c: int) -> dict:
        """Candidate ``c`` as one mapping: every weight and every searched setting."""
        out = {n: float(v) for n, v in zip(TERM_NAMES, self.weights[c])}
        out.update({n: float(v[c]) for n, v in self.settings.items()})
        return out


class SearchSpace:
    """The searched :class:`Parameter` s (in order: the CMA-ES coordinates) and the values of the
    weights that are not searched (``fixed``, all of smooth, obs, demo, man not among the
    parameters)."""

    def __init__(self, parameters: Sequence[Parameter], fixed: Mapping[str, float]):
        self.parameters = tuple(parameters)
        names = [p.name for p in self.parameters]
        if not names:
            raise ValueError("tuning: nothing to search (every weight fixed and no setting given bounds)")
        if len(set(names)) != len(names):
            raise ValueError(f"tuning: a parameter is listed twice in {names}")
        self.fixed = {k: float(v) for k, v in fixed.items()}
        missing = [n for n in TERM_NAMES if n not in names and n not in self.fixed]
        both = [n for n in names if n in self.fixed]
        if missing or both:
            raise ValueError(f"tuning: every weight is either searched or fixed; {missing or both} "
                             f"{'is neither' if missing else 'is both'}")
        for n, v in self.fixed.items():
            if n not in TERM_NAMES:
                raise ValueError(f"tuning: only weights are held fixed, got '{n}' (a setting not searched keeps the "
                                 "planner config's value)")
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"tuning: expected the fixed weight {n} >= 0, got {v}")

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def settings(self) -> list[str]:
        return [p.name for p in self.parameters if p.is_setting]

    def __len__(self) -> int:
        return len(self.parameters)

    def __eq__(self, other) -> bool:
        return isinstance(other, SearchSpace) and self.to_dict() == other.to_dict()

    def decode(self, z) -> Candidates:
        """Normalized coordinates (C, k) (or (k,)) -> :class:`Candidates`."""
        z = np.atleast_2d(np.asarray(z, dtype=np.float64))
        if z.shape[-1] != len(self):
            raise ValueError(f"tuning: expected coordinates (C, {len(self)}), got {z.shape}")
        w = np.empty((z.shape[0], len(TERM_NAMES)))
        settings = {}
        for j, p in enumerate(self.parameters):
            v = p.decode(z[:, j])
            if p.is_setting:
                settings[p.name] = v
            else:
                w[:, TERM_NAMES.index(p.name)] = v
        for n, v in self.fixed.items():
            w[:, TERM_NAMES.index(n)] = v
        return Candidates(w, settings)

    def values(self, z) -> dict:
        """One point's values, name -> float, for every weight and searched setting."""
        return self.decode(np.asarray(z, dtype=np.float64).reshape(1, -1)).row(0)

    def encode(self, values: Mapping[str, float]) -> np.ndarray:
        """Values (a mapping that names every parameter) -> normalized coordinates (k,)."""
        return np.array([float(p.encode(values[p.name])) for p in self.parameters])

    def on_bounds(self, z, tolerance: float = 0.01) -> dict[str, str]:
        """The parameters whose coordinate in ``z`` (k,) lies within ``tolerance`` of the box's
        edge, name -> "low" or "high"."""
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        out = {}
        for p, x in zip(self.parameters, z):
            if x <= tolerance:
                out[p.name] = "low"
            elif x >= 1.0 - tolerance:
                out[p.name] = "high"
        return out

    def widened(self, sides: Mapping[str, str]) -> tuple["SearchSpace", dict[str, str]]:
        """The space with the named bounds moved out (:meth:`Parameter.widened`), and the ones
        that could not move (the setting's own limit), name -> side."""
        params, stuck = [], {}
        for p in self.parameters:
            q = p.widened(sides[p.name]) if p.name in sides else p
            if q is None:
                stuck[p.name] = sides[p.name]
                q = p
            params.append(q)
        return SearchSpace(params, self.fixed), stuck

    def to_dict(self) -> dict:
        return {"parameters": {p.name: p.to_dict() for p in self.parameters}, "fixed": dict(self.fixed)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "SearchSpace":
        return cls([Parameter(n, v["low"], v["high"], v.get("scale", "log")) for n, v in d["parameters"].items()],
                   d.get("fixed", {}))

    def describe(self) -> str:
        parts = [f"{p.name} in [{p.low:.4g}, {p.high:.4g}] ({p.scale})" for p in self.parameters]
        fixed = ", ".join(f"{n} = {v:g}" for n, v in self.fixed.items())
        return "; ".join(parts) + (f"; fixed {fixed}" if fixed else "")


def problem_settings(names: Sequence[str]) -> tuple[list[str], list[str]]:
    """The settings among ``names`` that are planned per problem in one batched call, and those of
    the optimizer's loop, which need one planner call per candidate."""
    return [n for n in names if n in PROBLEM_SETTINGS], [n for n in names if n not in PROBLEM_SETTINGS]
