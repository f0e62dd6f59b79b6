"""The record of a tuning run's generations and its JSON checkpoint (no pickle): the checks a
checkpoint must pass to be resumed, the replay that rebuilds the CMA-ES state from it without
planning again, and the atomic rewrite after every generation.

Example::

    import json
    from pathlib import Path
    from tgo.tuning_checkpoint import History, check_checkpoint, replay
    state = json.loads(Path("tune.json").read_text())
    check_checkpoint(Path("tune.json"), state, settings)      # ValueError if written with other settings
    history = History()
    replay(Path("tune.json"), state, es, config, history)     # es: a fresh CMA-ES of the same seed
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

__all__ = ["CHECKPOINT_VERSION", "History", "check_checkpoint", "replay", "write_checkpoint"]

CHECKPOINT_VERSION = 1


class History:
    """The generations of a tuning run, one entry per generation in each list."""

    def __init__(self):
        self.z: list = []  # the candidates (popsize, k) in normalized coordinates
        self.L: list = []  # their L
        self.penalties: list = []  # how many of them were penalised
        self.means: list = []  # the CMA-ES mean after it, as weights (4,)
        self.sigmas: list = []  # σ after it
        self.errors: list = []  # the first messages of planner calls that raised (not per generation)

    def __len__(self) -> int:
        return len(self.L)

    def record(self, es, config, Z: list, F: list) -> None:
        """Candidates ``Z`` and their ``F`` of the generation just told to ``es``."""
        self.z.append(Z)
        self.L.append(F)
        self.means.append([float(v) for v in config.to_theta(es.mean)])
        self.sigmas.append(float(es.sigma))

    def best(self, config) -> tuple[float, np.ndarray]:
        """The best L so far and its weights (ties: the earliest)."""
        flat = [(f, g, i) for g, F in enumerate(self.L) for i, f in enumerate(F)]
        f, g, i = min(flat)  # ties: the earliest
        return float(f), config.to_theta(self.z[g][i])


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


def replay(path: Path, state: dict, es, config, history: History) -> None:
    """Rebuild the CMA-ES state of ``es`` (fresh, same seed) by telling it the stored generations
    (at most ``config.generations``), each replayed ``ask`` checked against the stored candidates,
    and fill ``history`` with them."""
    stored = list(zip(state["z"], state["L"]))[: config.generations]  # a smaller budget replays less
    for g, (Z, F) in enumerate(stored):
        X = es.ask()
        if not np.allclose(np.asarray(X), np.asarray(Z), rtol=0, atol=1e-12):
            raise ValueError(f"checkpoint {path}: replaying generation {g} gave other candidates than stored "
                             "(another cma version?); cannot resume exactly")
        es.tell(X, list(F))
        history.record(es, config, Z, list(F))
    history.penalties = list(state["penalties_history"])[: len(history)]


def _atomic_write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def _es_state(es, config) -> dict:
    return {
        "mean_z": [float(x) for x in es.mean],
        "mean_theta": [float(x) for x in config.to_theta(es.mean)],
        "sigma": float(es.sigma),
        "C": np.asarray(es.sm.C, dtype=np.float64).tolist(),
        "countiter": int(es.countiter),
    }


def write_checkpoint(path: Path, settings: dict, config, es, history: History, best: float, theta, wall: float) -> None:
    """Rewrite the checkpoint atomically: settings, seed, generation count, best-so-far, the
    current mean, σ and covariance, every evaluated candidate with its L, and the wall time."""
    _atomic_write_json(path, {
        "version": CHECKPOINT_VERSION,
        "settings": settings,
        "seed": config.seed,
        "generation": len(history),
        "best_L": best,
        "theta_best": [float(x) for x in theta],
        **_es_state(es, config),
        "z": history.z,
        "L": history.L,
        "penalties_history": history.penalties,
        "wall_time_s": wall,
    })
