"""The avoidance data set of the weight tuning: obstacle-avoiding demonstrations, each recorded
in its own obstacle scene, with the guide demonstrations and the planner settings they were made
with (a ``.npz`` without pickle; ``scripts/make_planar_avoidance.py`` makes the shipped one).

Example::

    import tgo
    from tgo.tuning.avoidance import AvoidanceSet
    data = AvoidanceSet.load(tgo.data_path("planar_avoidance.npz"))
    train = data.subset("train")
    scenes, demos = train.scenes(), train.demos_tensor()      # one scene per demonstration
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from tgo.demos.demonstrations import read_npz
from tgo.demos.distribution import TrajectoryDistribution
from tgo.optim.planner_config import PlannerConfig
from tgo.scene.scene import Scene

__all__ = ["AvoidanceSet", "planner_config_to_dict", "DATASET_VERSION", "SPLITS"]

DATASET_VERSION = 1
SPLITS = ("train", "heldout")


def planner_config_to_dict(cfg: PlannerConfig) -> dict[str, Any]:
    """A JSON-able dict of a :class:`PlannerConfig` (enums as strings, weights as a dict)."""
    return cfg.to_mapping()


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
