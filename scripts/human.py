"""Recorded human motion (the LASA handwriting demonstrations) on the planar arm, tgo beside CHOMP.

    python scripts/human.py                       # conf/human.yaml: all 30 LASA shapes, one obstacle each
    python scripts/human.py hydra.run.dir=docs/figures/human
"""

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from tgo.experiments.config import register
from tgo.experiments.human import run

register()
CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base="1.3", config_path=CONF, config_name="human")
def main(cfg: DictConfig) -> None:
    out = Path(HydraConfig.get().runtime.output_dir)
    metrics = run(cfg, out)
    s = metrics["summary"]
    print(f"[human] {s['cases']} shapes planned, {len(s['skipped'])} skipped: collision-free tgo {s['tgo_collision_free']}, chomp {s['chomp_collision_free']}; "
          f"tgo closer to the demonstrations in {s['tgo_closer_than_chomp']}; wrote {out} "
          f"(total {metrics['total_wall_time_s']:.1f} s)")


if __name__ == "__main__":
    main()
