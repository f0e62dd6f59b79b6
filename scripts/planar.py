"""Planar 3-link experiments of the paper (Sec. IV-A, Fig. 2 and 3), as a Hydra app.

    python scripts/planar.py                                   # defaults (conf/planar.yaml)
    python scripts/planar.py -m planner=tgo,chomp scene=early,late
    python scripts/planar.py -m scene=early,late,random hydra/launcher=joblib
"""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from tgo.experiments.config import register
from tgo.experiments.planar import run
from tgo.experiments.runner import hydra_run

register()
CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base="1.3", config_path=CONF, config_name="planar")
def main(cfg: DictConfig) -> None:
    hydra_run(run, cfg, "planar")


if __name__ == "__main__":
    main()
