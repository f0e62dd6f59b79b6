"""What a tuning run's data say about each parameter, and the grid it can be checked against.

:func:`sensitivity` moves each searched parameter of the tuned point by a step of its box (10 %
of the box's width in its own scale by default) to either side and evaluates L there, all in
one batched call. A parameter is **determined** by the data when L rises by at least
``threshold`` (1 %) on both sides; **bounded on one side** when it rises on one side only (the
data ask for at least, or at most, this value); **undetermined** when L hardly changes on either
side (the demonstrations do not tell; the value is CMA-ES's guess and another would do as
well); and **not at a minimum** when a step lowers L by more than the threshold (the search
has not converged along that axis). :func:`grid_search` evaluates a full grid over the box,
the reference a tuned point can be compared with.

Example::

    from tgo.tuning.report import grid_search, sensitivity
    report = sensitivity(objective, config.space, result.values_best)
    report["obs"]["verdict"], report["obs"]["rise"]          # "determined", [0.031, 0.054]
    grid = grid_search(heldout_objective, config.space, points=3)   # 3^k settings
    grid.best_values, grid.best_L
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Mapping

import numpy as np

from tgo.tuning.objective import Objective
from tgo.tuning.space import SearchSpace

__all__ = ["sensitivity", "GridResult", "grid_search", "VERDICTS", "report_lines"]

VERDICTS = ("determined", "bounded on one side", "undetermined", "not at a minimum")


def _evaluate(objective: Objective, space: SearchSpace, Z: np.ndarray, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """L (C,) and collision-free fractions (C,) of the points ``Z`` (C, k), ``chunk`` candidates per call."""
    L, free = [], []
    for start in range(0, len(Z), chunk):
        cands = space.decode(Z[start : start + chunk])
        ev = objective.evaluate(cands.weights, settings=cands.settings or None)
        L.append(ev.L)
        free.append(ev.collision_free.mean(1))
    return np.concatenate(L), np.concatenate(free)


def sensitivity(objective: Objective, space: SearchSpace, values: Mapping[str, float], step: float = 0.1,
                threshold: float = 0.01) -> dict:
    """Per searched parameter: its value, the values and L one ``step`` (normalized) to either
    side (None where the box ends), the relative rise of L there, and a verdict (see the module
    docstring). Also ``"L"``: L at ``values``."""
    z0 = np.clip(space.encode(values), 0.0, 1.0)
    rows, where = [z0], []
    for j in range(len(space)):
        for sign in (-1, 1):
            z = z0.copy()
            z[j] = np.clip(z0[j] + sign * step, 0.0, 1.0)
            if abs(z[j] - z0[j]) > 1e-12:
                where.append((j, sign))
                rows.append(z)
    L, _ = _evaluate(objective, space, np.stack(rows))
    L0 = float(L[0])
    out: dict = {"L": L0, "step": step, "threshold": threshold}
    for j, p in enumerate(space.parameters):
        entry = {"value": float(values[p.name]), "scale": p.scale, "values": [None, None], "L": [None, None],
                 "rise": [None, None]}
        for k, (jj, sign) in enumerate(where):
            if jj == j:
                side = 0 if sign < 0 else 1
                entry["values"][side] = float(p.decode(rows[k + 1][j]))
                entry["L"][side] = float(L[k + 1])
                entry["rise"][side] = float(L[k + 1] / L0 - 1.0) if L0 > 0 else None
        rises = [r for r in entry["rise"] if r is not None]
        if any(r <= -threshold for r in rises):
            verdict = "not at a minimum"
        elif rises and all(r >= threshold for r in rises) and len(rises) == 2:
            verdict = "determined"
        elif any(r >= threshold for r in rises):
            verdict = "bounded on one side"
        else:
            verdict = "undetermined"
        entry["verdict"] = verdict
        out[p.name] = entry
    return out


@dataclasses.dataclass
class GridResult:
    """A grid over the search box: ``values`` (C,) mappings, their ``L`` (C,) and collision-free
    fractions ``collision_free`` (C,), and the best point."""

    values: list
    L: np.ndarray
    collision_free: np.ndarray
    points: int

    @property
    def best(self) -> int:
        return int(np.argmin(self.L))

    @property
    def best_values(self) -> dict:
        return self.values[self.best]

    @property
    def best_L(self) -> float:
        return float(self.L[self.best])

    def to_dict(self) -> dict:
        return {"points_per_axis": self.points, "size": len(self.values), "best_values": self.best_values,
                "best_L": self.best_L, "L": self.L.tolist(), "values": self.values,
                "collision_free": self.collision_free.tolist()}


def grid_search(objective: Objective, space: SearchSpace, points: int = 3, chunk: int = 64) -> GridResult:
    """L at every point of a grid of ``points`` values per searched parameter, evenly spaced in
    the parameter's own scale over its box (points^k settings, ``chunk`` per planner call)."""
    if points < 2:
        raise ValueError(f"grid: expected at least 2 points per axis, got {points}")
    axis = np.linspace(0.0, 1.0, points)
    Z = np.array(list(itertools.product(*[axis] * len(space))))
    L, free = _evaluate(objective, space, Z, chunk)
    return GridResult([space.values(z) for z in Z], L, free, points)


def report_lines(on_bound: list, widenings: list, report: dict, searched) -> list[str]:
    """The lines a tuning run ends with: one warning per parameter left on a bound (from
    :attr:`tgo.tuning.tuner.TuningResult.on_bound`), and the verdicts of :func:`sensitivity`."""
    lines = []
    for b in on_bound:
        why = "its own limit" if b["limit"] else f"after {len(widenings)} widening(s) of the box"
        lines.append(f"warning: {b['name']} ended on its {b['side']} bound {b['bound']:.4g} ({why})")
    verdicts: dict = {}
    for n in searched:
        verdicts.setdefault(report[n]["verdict"], []).append(n)
    lines.append("; ".join(f"{v}: {', '.join(ns)}" for v, ns in verdicts.items())
                 + f" (whether L rises by {report['threshold']:.0%} when it moves by {report['step']:.0%} of its box)")
    return lines
