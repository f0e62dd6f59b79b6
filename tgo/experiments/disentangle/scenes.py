"""The rope-disentangling experiment's scenes: the can's and the obstacles' point clouds, their
voxel sphere sets and the planner's :class:`tgo.Scene`, for the shipped scenes ``mid`` and ``end``
(``tgo/data/panda_scenes``) and for seeded random ones (the benchmark).

Example::

    from tgo.experiments.disentangle.scenes import build_scene, load_scene_files
    can, obstacles = load_scene_files("mid_can.ply", "mid_obstacles.ply")
    sd = build_scene(can, obstacles, resolution=0.02)
    scene = sd.scene                                   # one sphere Scene for the planner
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from tgo.scene.clearance import configuration_clearance
from tgo.demos.distribution import ConditionalDistribution, TrajectoryDistribution
from tgo.scene.collision_check import collision_check
from tgo.scene.pointcloud import load_point_cloud, voxel_spheres
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.experiments.disentangle.clouds import draw_layout, scene_clouds
from tgo.experiments.runner import enum_value

__all__ = ["SCENE_DIR", "SceneData", "build_scene", "load_scene_files", "shipped_scene", "estimate_can_position", "random_scenes"]

SCENE_DIR = "panda_scenes"


@dataclasses.dataclass
class SceneData:
    """One problem's scene: the point clouds and their sphere sets, and the planner's Scene."""

    can: np.ndarray  # (Kc, 3) can points
    obstacles: np.ndarray  # (Ko, 3) obstacle points
    can_spheres: tuple[np.ndarray, np.ndarray]
    obstacle_spheres: tuple[np.ndarray, np.ndarray]
    scene: Scene
    info: dict


def build_scene(can: np.ndarray, obstacles: np.ndarray, resolution: float, radius: float | None = None,
                padding: float = 0.0, info: dict | None = None, dtype=torch.float64) -> SceneData:
    """Voxel sphere sets of the can's and the obstacles' point clouds, one sphere Scene (P = 3)."""
    cs = voxel_spheres(can, resolution, radius, padding)
    os_ = voxel_spheres(obstacles, resolution, radius, padding) if len(obstacles) else (np.zeros((0, 3)), np.zeros(0))
    centres = np.concatenate([cs[0], os_[0]], 0)
    radii = np.concatenate([cs[1], os_[1]], 0)
    scene = Scene.spheres(torch.as_tensor(centres, dtype=dtype), torch.as_tensor(radii, dtype=dtype))
    return SceneData(can, obstacles, cs, os_, scene, dict(info or {}))


def _find_data(name: str | Path) -> Path:
    from tgo.core.package_data import data_path

    p = Path(name)
    return p if p.is_file() or p.is_absolute() else data_path(SCENE_DIR) / p


def load_scene_files(can_file: str | Path, obstacle_file: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Point clouds of a shipped scene; relative names are looked up in ``tgo/data/panda_scenes``."""
    return load_point_cloud(_find_data(can_file)), load_point_cloud(_find_data(obstacle_file))


def estimate_can_position(points: np.ndarray) -> np.ndarray:
    """Context s = [x, y, z] from a can's point cloud: the axis from the centroid of its side
    points in x-y, the base from its lowest points (what the paper's Kinect measured)."""
    z0 = float(np.quantile(points[:, 2], 0.01))
    return np.array([points[:, 0].mean(), points[:, 1].mean(), max(z0, 0.0)])


def shipped_scene(scene_cfg, voxel, dtype=torch.float64) -> SceneData:
    """The SceneData of a shipped scene (``panda_scene`` block with ``can``, ``can_cloud`` and
    ``obstacle_cloud``), with the obstacle descriptions written next to its clouds if present."""
    kind = enum_value(scene_cfg.kind)
    can, obs = load_scene_files(scene_cfg.can_cloud, scene_cfg.obstacle_cloud)
    info = {"layout": kind, "can": list(scene_cfg.can), "can_cloud": scene_cfg.can_cloud,
            "obstacle_cloud": scene_cfg.obstacle_cloud}
    described = _find_data(str(scene_cfg.obstacle_cloud)).with_suffix(".json")
    if described.is_file():  # written next to the clouds by scripts/make_panda_scenes.py
        info["obstacles"] = json.loads(described.read_text())["obstacles"]
    return build_scene(can, obs, voxel.resolution, voxel.radius, voxel.padding, info, dtype)


def random_scenes(scene_cfg, robot: Robot, dist: TrajectoryDistribution, loop, voxel, seed: int, dtype=torch.float64,
                  max_draws: int = 2000):
    """``scene_cfg.trials`` seeded random problems: can positions uniform in the configured box,
    obstacle layouts alternating ``mid``/``end`` with random parameters
    (:func:`~tgo.experiments.disentangle.clouds.draw_layout`). A draw is kept when the start and goal poses clear every obstacle and the can by
    ``endpoint_clearance`` and the predicted trajectory collides. Returns contexts (B, 3), the
    conditioned distributions (batch B) and the SceneData of each trial."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(scene_cfg.can_low, float), np.asarray(scene_cfg.can_high, float)
    contexts, conds, scenes = [], [], []
    draws = 0
    while len(scenes) < scene_cfg.trials:
        draws += 1
        if draws > max_draws:
            raise RuntimeError(f"random scenes: only {len(scenes)} of {scene_cfg.trials} accepted after {max_draws} draws")
        layout = "mid" if len(scenes) % 2 == 0 else "end"
        ctx = lo + rng.uniform(0, 1, 3) * (hi - lo)
        cond = dist.condition(torch.tensor(ctx[None], dtype=dist.dtype))
        params = draw_layout(layout, rng)
        can, obs, info = scene_clouds(layout, ctx, cond.mean_ee[0].numpy(), loop, params, seed=int(rng.integers(2**31)))
        sd = build_scene(can, obs, voxel.resolution, voxel.radius, voxel.padding, {"layout": layout, "params": params, "obstacles": info}, dtype)
        ends = torch.stack([cond.mean_q[0, 0], cond.mean_q[0, -1]]).to(dtype)
        if float(configuration_clearance(robot, sd.scene, ends[None]).min()) < scene_cfg.endpoint_clearance:
            continue
        if bool(collision_check(robot, sd.scene, cond.mean_q.to(dtype))[0].all()):
            continue
        sd.info["can"] = ctx.tolist()
        contexts.append(ctx)
        conds.append(cond)
        scenes.append(sd)
    return np.stack(contexts), ConditionalDistribution.cat(conds), scenes
