"""The record of a tuning run's generations and its JSON checkpoint (no pickle): the checks a
checkpoint must pass to be resumed, the replay that rebuilds the CMA-ES state from it without
planning again, and the atomic rewrite after every generation.

Example::

    import json
    from pathlib import Path
    from tgo.tuning.checkpoint import History, check_checkpoint, replay
    state = json.loads(Path("tune.json").read_text())
    check_checkpoint(Path("tune.json"), state, settings)      # ValueError if written with other settings
    history = History()
    es = replay(Path("tune.json"), state, config, history, make_es)   # make_es(round, x0): a fresh CMA-ES, seeded as the run
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from tgo.tuning.space import SearchSpace

__all__ = ["CHECKPOINT_VERSION", "History", "check_checkpoint", "replay", "write_checkpoint"]

CHECKPOINT_VERSION = 2


class History:
    """The generations of a tuning run, one entry per generation in each list, and its search
    rounds: the first on the configured box, one more after each widening of the box."""

    def __init__(self):
        self.rounds: list = []  # {"space": SearchSpace.to_dict(), "x0": [...], "start": first generation, "widened": ...}
        self.z: list = []  # the candidates (popsize, k) in the normalized coordinates of their round
        self.L: list = []  # their L
        self.penalties: list = []  # how many of them were penalised
        self.means: list = []  # the CMA-ES mean after it, as weights (4,)
        self.sigmas: list = []  # σ after it
        self.errors: list = []  # the first messages of planner calls that raised (not per generation)

    def __len__(self) -> int:
        return len(self.L)

    @property
    def widenings(self) -> list:
        return [r["widened"] for r in self.rounds[1:]]

    def _space(self, g: int) -> SearchSpace:
        r = max(i for i, rd in enumerate(self.rounds) if rd["start"] <= g)
        return SearchSpace.from_dict(self.rounds[r]["space"])

    def record(self, es, space, Z: list, F: list) -> None:
        """Candidates ``Z`` and their ``F`` of the generation just told to ``es`` (searching ``space``)."""
        self.z.append(Z)
        self.L.append(F)
        self.means.append([float(v) for v in space.decode(np.asarray(es.mean)[None]).weights[0]])
        self.sigmas.append(float(es.sigma))

    def best(self) -> tuple[float, dict]:
        """The best L so far and its values (every weight and searched setting; ties: the earliest)."""
        flat = [(f, g, i) for g, F in enumerate(self.L) for i, f in enumerate(F)]
        f, g, i = min(flat)  # ties: the earliest
        return float(f), self._space(g).values(self.z[g][i])


def check_checkpoint(path: Path, state: dict, settings: dict) -> None:
    """ValueError unless the checkpoint ``state`` read from ``path`` has this format version and
    was written with ``settings`` (the generation budget may differ: it may be extended)."""
    if state.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"checkpoint {path}: expected version {CHECKPOINT_VERSION}, got {state.get('version')}")
    saved = {k: state["settings"].get(k) for k in settings}
    saved_t = dict(saved["tuning"]); now_t = dict(settings["tuning"])
    saved_t.pop("generations", None); now_t.pop("generations", None)  # the budget may be extended
    if saved_t != now_t or {k: v for k, v in saved.items() if k != "tuning"} != {k: v for k, v in settings.items() if k != "tuning"}:
        raise ValueError(
            f"checkpoint {path}: written with other settings ({state['settings']}), now {settings}; "
            "use another checkpoint path or delete it"
        )


def replay(path: Path, state: dict, config, history: History, make_es):
    """Rebuild the CMA-ES state by telling fresh ones (``make_es(round, x0)``, seeded as the run
    was) the stored generations of every stored search round, each replayed ``ask`` checked
    against the stored candidates, and fill ``history`` with them. A smaller budget than the
    stored run's replays less. Returns the last round's CMA-ES (None if nothing was stored)."""
    es = None
    z, L = state["z"], state["L"]
    for r, rd in enumerate(state["rounds"][: config.widen + 1]):
        end = state["rounds"][r + 1]["start"] if r + 1 < len(state["rounds"]) else len(L)
        budget = config.generations if r == 0 else (config.widen_generations or config.generations)
        if rd["start"] != len(history):
            break  # an earlier round was cut short by a smaller budget
        space = SearchSpace.from_dict(rd["space"])
        history.rounds.append(dict(rd))
        es = make_es(r, rd["x0"])
        for g in range(rd["start"], min(end, rd["start"] + budget)):
            X = es.ask()
            if not np.allclose(np.asarray(X), np.asarray(z[g]), rtol=0, atol=1e-12):
                raise ValueError(f"checkpoint {path}: replaying generation {g} gave other candidates than stored "
                                 "(another cma version?); cannot resume exactly")
            es.tell(X, list(L[g]))
            history.record(es, space, z[g], list(L[g]))
    history.penalties = list(state["penalties_history"])[: len(history)]
    return es


def _atomic_write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def _es_state(es, history: History) -> dict:
    return {
        "mean_z": [float(x) for x in es.mean],
        "mean_theta": history.means[-1],
        "sigma": float(es.sigma),
        "C": np.asarray(es.sm.C, dtype=np.float64).tolist(),
        "countiter": int(es.countiter),
    }


def write_checkpoint(path: Path, settings: dict, config, es, history: History, best: float, values: dict,
                     wall: float) -> None:
    """Rewrite the checkpoint atomically: settings, seed, generation count, best-so-far, the
    current mean, σ and covariance, the search rounds, every evaluated candidate with its L,
    and the wall time."""
    _atomic_write_json(path, {
        "version": CHECKPOINT_VERSION,
        "settings": settings,
        "seed": config.seed,
        "generation": len(history),
        "best_L": best,
        "values_best": values,
        **_es_state(es, history),
        "rounds": history.rounds,
        "z": history.z,
        "L": history.L,
        "penalties_history": history.penalties,
        "wall_time_s": wall,
    })
