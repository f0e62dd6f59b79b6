"""Tune θ = [λ_smooth, λ_obs, λ_demo, λ_man] by CMA-ES on obstacle-avoiding demonstrations
(paper Sec. III-D, Algorithm 1, eq. 31), as a Hydra app. Schema: tgo/experiments/tune_config.py.

    python scripts/tune.py                                  # the shipped planar avoidance set
    python scripts/tune.py seed=2 popsize=8 generations=16 space=joint
    python scripts/tune.py dataset=my_avoidance.npz fixed=obs fixed_value=500
    python scripts/tune.py dataset=tgo/data/planar_avoidance_independent.npz search=margins grid=3

The logic lives in :mod:`tgo.experiments.tune`.

Writes into the Hydra run dir (``outputs/tune/<time>`` unless ``hydra.run.dir=...``):

* ``tuned_weights.yaml`` (keys smooth, obs, demo, man) and the same file as
  ``weights/tuned.yaml``, so the planar experiment runs with the tuned weights by
      python scripts/planar.py --config-dir <run dir> weights=tuned
* ``tuned.yaml``: the set's planner settings with the tuned weights and settings (``tgo plan --config``);
* ``metrics.json``: L_history (best L of each generation), best_so_far, theta_best, values_best,
  best_L, L_theta_star (L of the expert's own weights θ*, same planner, same scenes), L_default
  (the experiments' weights), heldout_L, heldout_L_theta_star, heldout_L_default, their ratios,
  on_bound, widenings, sensitivity, grid, evaluations, penalties, wall_time_s, ...;
* ``convergence.png``: best L per generation against L(θ*);
* ``tuning.rrd``: Rerun recording, per scene the obstacle, the demonstration and the plans with
  θ̂ and θ* (``rerun tuning.rrd``);
* ``checkpoint.json``: the CMA-ES state after every generation. Running the same command with
  the same ``hydra.run.dir`` again resumes an interrupted tuning from its last generation
  (``checkpoint=null`` turns this off).
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from tgo.experiments.tune import run
from tgo.experiments.tune_config import register
from tgo.tuning.report import report_lines

register()
CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base="1.3", config_path=CONF, config_name="tune")
def main(cfg: DictConfig) -> None:
    out = Path(HydraConfig.get().runtime.output_dir)
    m = run(cfg, out)
    star = m.get("L_theta_star")
    extra = f", L(θ*) = {star:.5g} (ratio {m['ratio_train']:.3f})" if star else ""
    extra += f", default {m['L_default']:.5g} (ratio {m['ratio_train_default']:.3f})"
    if m.get("heldout_L") is not None:
        extra += f"; held-out L {m['heldout_L']:.5g}"
        if m.get("ratio_heldout") is not None:
            extra += f", ratio {m['ratio_heldout']:.3f} to θ*"
        extra += f", {m['ratio_heldout_default']:.3f} to the default"
        if "ratio_heldout_grid" in m:
            extra += f", {m['ratio_heldout_grid']:.3f} to the best of {m['grid']['size']} grid points"
    values = ", ".join(f"{k} {v:.4g}" for k, v in m["values_best"].items())
    print(f"[tune] {values}; L(θ̂) = {m['best_L']:.5g}{extra}; "
          f"{m['evaluations']} evaluations, {m['penalties']} penalised, {m['wall_time_s']:.1f} s; wrote {out}")
    for line in report_lines(m["on_bound"], m["widenings"], m["sensitivity"], m["searched"]):
        print(f"[tune] {line}")
    for split in ("train", "heldout"):
        free = m.get(f"collision_free_{split}")
        if free is not None and not all(free):
            deepest = max(m[f"penetration_{split}_m"])
            print(f"[tune] warning: {free.count(False)} of the {len(free)} {split} plans with the tuned values are not "
                  f"collision-free (deepest {100 * deepest:.1f} cm); raise collision_weight to trade imitation for clearance")


if __name__ == "__main__":
    main()
