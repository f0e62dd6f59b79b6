"""Typed schema of the rope-disentangling experiment's Hydra config (``conf/disentangle.yaml``).

The scene group is ``panda_scene`` (``conf/panda_scene/{mid,end,random}.yaml``), so it does not
collide with the planar experiment's ``scene`` group in the same ``conf/`` folder:

    python scripts/disentangle.py panda_scene=end
    python scripts/disentangle.py panda_scene=random          # the 50-trial benchmark

The planner group (``planner=tgo|chomp``), the optimizer settings and the tgo/CHOMP parameters
reuse the planar experiment's schemas (:mod:`tgo.experiments.config`). Lengths are in metres.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

from tgo.experiments.config import ChoiceEnum, ExperimentConfig, OptimizerConfig, PlannerGroup, WeightsConfig

__all__ = ["PandaSceneKind", "PandaSceneConfig", "SuccessConfig", "VoxelConfig", "DisentangleConfig", "register"]


class PandaSceneKind(ChoiceEnum):
    mid = "mid"  # Fig. 7(a): an obstacle cuts the loop, where the variance is low
    end = "end"  # Fig. 7(b): obstacles near the end, where the variance is high
    random = "random"  # benchmark: seeded random can positions and obstacle placements


@dataclasses.dataclass
class PandaSceneConfig:
    """``mid``/``end``: the can at ``can`` (the context s, centre of its base) and point clouds
    ``can_cloud`` and ``obstacle_cloud`` (PLY/PCD/XYZ; relative names are in
    ``tgo/data/panda_scenes``, made by ``scripts/make_panda_scenes.py`` with ``layout``).
    ``random``: ``trials`` scenes, each with a can drawn uniformly in ``can_low``..``can_high`` and
    the obstacles of a ``mid`` or ``end`` layout (alternating) with randomly drawn parameters,
    redrawn until the start and end poses clear every obstacle by ``endpoint_clearance`` and the
    predicted trajectory collides (so every trial needs avoiding); ``batch`` problems are planned
    at once."""

    kind: PandaSceneKind = PandaSceneKind.mid
    can: list[float] = dataclasses.field(default_factory=lambda: [0.5, 0.02, 0.015])
    can_cloud: Optional[str] = "mid_can.ply"
    obstacle_cloud: Optional[str] = "mid_obstacles.ply"
    layout: dict[str, Any] = dataclasses.field(default_factory=dict)
    trials: int = 50
    batch: int = 10
    can_low: list[float] = dataclasses.field(default_factory=lambda: [0.45, -0.10, 0.005])
    can_high: list[float] = dataclasses.field(default_factory=lambda: [0.55, 0.10, 0.035])
    endpoint_clearance: float = 0.03


@dataclasses.dataclass
class VoxelConfig:
    """Point cloud -> sphere set (:func:`tgo.scene.pointcloud.voxel_spheres`)."""

    resolution: float = 0.02  # voxel side (m)
    radius: Optional[float] = None  # sphere radius (m); None = the voxel half-diagonal
    padding: float = 0.0  # added to every radius (m)


@dataclasses.dataclass
class SuccessConfig:
    """When a disentangling plan counts as a success: it winds around the can, passes the dense
    collision check, stays within the joint limits and ends near the demonstrated end."""

    winding_min: float = 0.9  # turns around the can axis during the loop phase
    end_tolerance: float = 0.05  # m, final TCP from the predicted end
    check_resolution: int = 10  # samples per segment of the dense checks


@dataclasses.dataclass
class DisentangleConfig(ExperimentConfig):
    weights: WeightsConfig = dataclasses.field(default_factory=lambda: WeightsConfig(1.0, 1000.0, 1.0, 0.0))
    optimizer: OptimizerConfig = dataclasses.field(
        default_factory=lambda: OptimizerConfig(step_size=1e-3, max_backtracks=20)
    )
    panda_scene: PandaSceneConfig = dataclasses.field(default_factory=PandaSceneConfig)
    voxel: VoxelConfig = dataclasses.field(default_factory=VoxelConfig)
    success: SuccessConfig = dataclasses.field(default_factory=SuccessConfig)
    demos: Optional[str] = None  # .npz of demonstrations; None = tgo/data/panda_demos.npz
    waypoints: int = 64
    align_features: str = "relative"  # DTW features: relative (TCP path relative to the can) | joints
    align_smooth: float = 3.0
    bandwidth: float = 0.1  # h of eq. 3 (m²)
    cov_floor: float = 0.01
    finger_opening: float = 0.01  # m per finger (the gripper holds the rope)


def register() -> None:
    """Register the schemas with Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="disentangle_schema", node=DisentangleConfig)
    cs.store(group="planner", name="tgo_schema", node=PlannerGroup)
    cs.store(group="panda_scene", name="panda_scene_schema", node=PandaSceneConfig)
