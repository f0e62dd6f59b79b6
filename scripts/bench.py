"""Speed benchmarks of tgo (Hydra app, ``conf/bench.yaml``); logic in :mod:`tgo.experiments.bench.suite`.

    python scripts/bench.py                  # writes bench.json
    python scripts/bench.py quick=true       # a reduced run (6-10 min measured on 2 shared CPU cores, torch 2.13 CPU, float64)
    python scripts/bench.py device=cuda dtype=float32 out=bench_cuda.json

Every item runs in this one process (the memory item also starts one fresh process); quote
medians and ratios from one run, the machine is shared and noisy.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig

from tgo.experiments.bench import suite as bench

CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base="1.3", config_path=CONF, config_name="bench")
def main(cfg: DictConfig) -> None:
    result = bench.run(cfg, progress=lambda item: print(f"[bench] {item}", flush=True))
    out = Path(hydra.utils.get_original_cwd()) / cfg.out
    out.write_text(json.dumps(result, indent=2))
    print(bench.summary(result))
    print(f"[bench] wrote {out}")


if __name__ == "__main__":
    main()
