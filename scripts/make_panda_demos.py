"""Generate the Panda rope-disentangling demonstrations shipped as tgo/data/panda_demos.npz.

Eight "kinesthetic" demonstrations at eight can positions (a seeded Latin hypercube): from a
common home pose the hand approaches the can, circles its axis once 3.5 cm above its top and
retreats to a drop-off pose that varies by ~8 cm between demonstrations. Joint trajectories come
from damped-least-squares IK (pytorch-kinematics' Jacobian), warm-started along the path; every
demonstration has its own duration (160-240 samples) and timing. See
tgo.experiments.disentangle.demos.make_demos.

    python scripts/make_panda_demos.py            # writes tgo/data/panda_demos.npz
    python scripts/make_panda_demos.py --out x.npz --seed 3 --num 8
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from tgo.experiments.disentangle.demos import make_demos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "tgo" / "data" / "panda_demos.npz")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--num", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(1)
    demos = make_demos(args.num, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    demos.save(args.out)
    print(f"wrote {args.out}: {demos.num_demos} demonstrations, lengths {demos.lengths}, "
          f"IK error <= {demos.metadata['ik_max_error_m']:.1e} m")


if __name__ == "__main__":
    main()
