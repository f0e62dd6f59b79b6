"""The search of ``tgo tune``: its default for a planner config, and the ``--search`` YAML file.

::

    # search.yaml (every key optional; what is left out keeps the default below)
    fixed: {smooth: 1.0}                 # one weight held fixed: the scale of the others
    hold: {man: 0.0}                     # weights kept at a value, not searched
    parameters:                          # name: {low, high, scale: log | linear}
      obs: {low: 10, high: 100000, scale: log}
      demo: {low: 0.01, high: 100, scale: log}
      min_margin: {low: 0.005, high: 0.2, scale: linear}
      margin_scale: {low: 0, high: 5, scale: linear}
    init: config                         # config (the planner config's values) | random | {name: value}
    popsize: 8                           # default: CMA-ES's own, 4 + 3 ln k for k parameters
    generations: 20
    sigma0: 0.25
    seed: 1
    widen: 2                             # times the box may widen past a bound the best point ends on
    widen_generations: 10

The default searches the weights that the planner config gives a value > 0 (but the smoothness
weight, which sets the scale) over two decades either side of that value in log scale, and
the margins: ``min_margin`` in [0.5, 20] cm and ``margin_scale`` in [0, 5] for tgo,
``chomp_margin`` in [0.5, 20] cm for CHOMP, linearly. It starts from the planner config's own
values, so the search begins at what ``tgo plan`` would do, with CMA-ES's own population size
for k parameters, 4 + ⌊3 ln k⌋ (8 for the four above), and 20 generations.
"""

from __future__ import annotations

import math
from pathlib import Path

from tgo.inputs import InputError, read_yaml
from tgo.optim.planner_config import TERM_NAMES, Method, PlannerConfig
from tgo.tuning.config import TuningConfig

__all__ = ["default_search", "search_config"]

_KEYS = ("fixed", "hold", "parameters", "init", "popsize", "generations", "sigma0", "seed", "widen", "widen_generations",
         "bound_tolerance")


def default_search(cfg: PlannerConfig) -> dict:
    """The default search (the module docstring) around the planner config ``cfg``."""
    w = {n: float(getattr(cfg.weights, n)) for n in TERM_NAMES}
    searched = [n for n in ("obs", "demo", "man") if w[n] > 0 and not (cfg.method is Method.CHOMP and n != "obs")]
    params = {n: {"low": w[n] / 100.0, "high": w[n] * 100.0, "scale": "log"} for n in searched}
    if cfg.method is Method.CHOMP:
        params["chomp_margin"] = {"low": 0.005, "high": 0.2, "scale": "linear"}
    else:
        params["min_margin"] = {"low": 0.005, "high": 0.2, "scale": "linear"}
        params["margin_scale"] = {"low": 0.0, "high": 5.0, "scale": "linear"}
    return {"fixed": {"smooth": w["smooth"]}, "hold": {n: w[n] for n in TERM_NAMES if n != "smooth" and n not in searched},
            "parameters": params, "init": "config", "popsize": None, "generations": 20, "sigma0": 0.25, "seed": 1,
            "widen": 2, "widen_generations": 10}


def _initial(init, cfg: PlannerConfig, params: dict, where: str):
    if init == "random":
        return "random"
    if init == "config":
        values = {n: float(getattr(cfg.weights, n)) for n in TERM_NAMES}
        values.update({n: float(getattr(cfg, n)) for n in params if n not in TERM_NAMES})
        # a value outside the box starts at the nearest edge
        return {n: min(max(values[n], p["low"]), p["high"]) for n, p in params.items()}
    if isinstance(init, dict):
        return {str(k): float(v) for k, v in init.items()}
    raise InputError(f"{where}: expected init to be 'config', 'random' or a mapping of values, got {init!r}")


def search_config(path: str | Path | None, cfg: PlannerConfig, overrides: dict) -> TuningConfig:
    """The :class:`TuningConfig` of ``tgo tune``: the default search around ``cfg``, the keys of
    the ``--search`` file ``path`` over it, then the command line's ``overrides`` (popsize,
    generations, seed, widen; None where not given)."""
    search = default_search(cfg)
    where = "search"
    if path is not None:
        where = f"search: {path}"
        data = read_yaml(Path(path), "search")
        data = {} if data is None else data
        if not isinstance(data, dict):
            raise InputError(f"{where}: expected a mapping of {list(_KEYS)}, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_KEYS))
        if unknown:
            raise InputError(f"{where}: unknown key(s) {unknown}, expected some of {list(_KEYS)}")
        if "parameters" in data:  # the file's parameters replace the default ones
            params = data["parameters"]
            if not isinstance(params, dict) or not params:
                raise InputError(f"{where}: expected 'parameters' as a mapping name: {{low, high, scale}}, got {params!r}")
            for name, p in params.items():
                if not isinstance(p, dict) or not {"low", "high"} <= set(p) or set(p) - {"low", "high", "scale"}:
                    raise InputError(f"{where}: parameter '{name}': expected {{low, high, scale}}, got {p!r}")
            search["hold"] = {}  # weights the file does not search are held at the config's values (below)
        search.update(data)
    search.update({k: v for k, v in overrides.items() if v is not None})
    fixed = search["fixed"]
    if not isinstance(fixed, dict) or len(fixed) != 1:
        raise InputError(f"{where}: expected 'fixed' as one weight and its value, e.g. {{smooth: 1.0}}, got {fixed!r}")
    (fixed_name, fixed_value), = fixed.items()
    params = search["parameters"]
    hold = search.get("hold") or {}
    if not isinstance(hold, dict):
        raise InputError(f"{where}: expected 'hold' as a mapping of weights and values, got {hold!r}")
    hold = {n: v for n, v in hold.items() if n != fixed_name and n not in params}
    hold.update({n: float(getattr(cfg.weights, n)) for n in TERM_NAMES
                 if n != fixed_name and n not in params and n not in hold})
    popsize = search["popsize"] if search["popsize"] is not None else 4 + int(3 * math.log(max(1, len(params))))
    try:
        return TuningConfig(
            fixed=str(fixed_name), fixed_value=fixed_value,
            bounds={n: [p["low"], p["high"]] for n, p in params.items()},
            scales={n: p.get("scale", "log" if n in TERM_NAMES else "linear") for n, p in params.items()},
            hold=hold, popsize=popsize, generations=search["generations"], sigma0=search["sigma0"],
            seed=search["seed"], init=_initial(search.get("init", "config"), cfg, params, where),
            widen=search["widen"], widen_generations=search.get("widen_generations"),
            bound_tolerance=search.get("bound_tolerance", 0.01),
        )
    except (ValueError, TypeError) as exc:
        raise InputError(f"{where}: {exc}") from None
