"""Generate the point clouds of the Panda scenes `mid` and `end` (tgo/data/panda_scenes/*.ply).

For each scene, the can position and the obstacle layout are read from conf/panda_scene/<scene>.yaml;
the demonstrations are conditioned on the can (with the experiment's default settings) and the
obstacles are placed relative to the predicted TCP path (tgo.experiments.disentangle.clouds.scene_obstacles):
`mid` puts a box where it cuts the loop half-way round, `end` a bottle and a box beside the
retreat. The surfaces of the can and of the obstacles are sampled every 6 mm with 1.5 mm of
Gaussian noise, as a depth camera would see them, and written as binary PLY files, with a JSON
description of the obstacles next to them.

    python scripts/make_panda_scenes.py                 # both scenes
    python scripts/make_panda_scenes.py --scenes mid --seed 4
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
import yaml

from tgo.experiments.disentangle.experiment import fit_model
from tgo.experiments.disentangle.clouds import scene_clouds
from tgo.experiments.disentangle.demos import load_demos
from tgo.experiments.disentangle.scenes import SCENE_DIR
from tgo.experiments.disentangle.config import DisentangleConfig
from tgo.scene.pointcloud import save_point_cloud
from tgo.robot.robot import Robot

ROOT = Path(__file__).resolve().parents[1]
CAN_COLOR = (240, 150, 20)
OBSTACLE_COLOR = (40, 170, 60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["mid", "end"])
    ap.add_argument("--out", type=Path, default=ROOT / "tgo" / "data" / SCENE_DIR)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = DisentangleConfig()
    robot = Robot.builtin("panda", finger_opening=cfg.finger_opening)
    demos = load_demos()
    for i, name in enumerate(args.scenes):
        spec = yaml.safe_load((ROOT / "conf" / "panda_scene" / f"{name}.yaml").read_text())
        model = fit_model(demos, robot, [spec["can"]], cfg.waypoints, cfg.align_smooth, cfg.bandwidth, cfg.cov_floor,
                            cfg.align_features)
        can, obs, info = scene_clouds(spec["kind"], spec["can"], model.cond.mean_ee[0].numpy(), model.loop,
                                        spec.get("layout"), seed=args.seed + i)
        save_point_cloud(args.out / spec["can_cloud"], can.astype("float32"), [CAN_COLOR] * len(can))
        save_point_cloud(args.out / spec["obstacle_cloud"], obs.astype("float32"), [OBSTACLE_COLOR] * len(obs))
        (args.out / Path(spec["obstacle_cloud"]).with_suffix(".json")).write_text(json.dumps({"can": spec["can"], "obstacles": info}, indent=2) + "\n")
        print(f"{name}: {len(can)} can points, {len(obs)} obstacle points -> {args.out}")


if __name__ == "__main__":
    main()
