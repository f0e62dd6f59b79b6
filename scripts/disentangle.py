"""Rope-disentangling experiment of the paper (Sec. IV-B, Fig. 5-10) on a Franka Panda, as a Hydra app.

    python scripts/disentangle.py                               # panda_scene=mid, tgo (+ CHOMP)
    python scripts/disentangle.py panda_scene=end
    python scripts/disentangle.py -m panda_scene=mid,end planner=tgo,chomp
    python scripts/disentangle.py panda_scene=random            # benchmark: 50 seeded random scenes

Outputs (Hydra run directory): metrics.json, trajectory.npz, run.rrd, fig8_<scene>.png,
deviation_<scene>.png, costs.png and, for the benchmark, summary.json.
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from tgo.experiments.disentangle.experiment import run
from tgo.experiments.disentangle.config import register
from tgo.experiments.runner import hydra_run

register()
CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base="1.3", config_path=CONF, config_name="disentangle")
def main(cfg: DictConfig) -> None:
    hydra_run(run, cfg, "disentangle")


if __name__ == "__main__":
    main()
