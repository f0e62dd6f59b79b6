"""Generate the planar 3-link demonstration set (paper Fig. 2(a)) shipped as tgo/data/planar_demos.npz.

Ten point-to-point joint trajectories from one start to one goal. Each demonstration adds to a
common mean motion a smooth joint-space deviation whose envelope is large early in the motion and
small at the end, and is played back with its own duration and time warp (so DTW has work to do).

    python scripts/make_planar_demos.py            # writes tgo/data/planar_demos.npz
    python scripts/make_planar_demos.py --out x.npz --seed 3
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tgo.demos.demonstrations import Demonstrations

Q_START = np.array([-0.7, 0.9, 0.7])
Q_GOAL = np.array([1.9, 0.5, 0.3])
BUMP = np.array([0.0, -0.3, -0.2])  # mean deviation from the straight line in joint space (rad)
SPREAD = np.array([0.05, 0.25, 0.25])  # std of the per-demo deviation at the envelope peak (rad)
ENVELOPE_DECAY = 4.0  # envelope sin(πs)·exp(-k s): peaks near s = 0.2, ~5 % of its peak at s = 0.8


def envelope(s: np.ndarray) -> np.ndarray:
    e = np.sin(np.pi * s) * np.exp(-ENVELOPE_DECAY * s)
    return e / e.max()


def make_demos(num: int = 10, seed: int = 7) -> Demonstrations:
    rng = np.random.default_rng(seed)
    dense = np.linspace(0.0, 1.0, 2001)
    trajs = []
    for _ in range(num):
        a = rng.normal(0.0, 1.0, size=(2, 3)) * SPREAD  # two smooth modes per joint
        dev = envelope(dense)[:, None] * (a[0] + a[1] * np.cos(np.pi * dense)[:, None] * 0.5)
        mean = Q_START + (Q_GOAL - Q_START) * dense[:, None] + np.sin(np.pi * dense)[:, None] * BUMP
        path = mean + dev  # (2001, 3) as a function of phase s
        length = int(rng.integers(80, 141))
        warp = rng.uniform(-0.08, 0.08)
        u = np.linspace(0.0, 1.0, length)
        phase = u + warp * np.sin(np.pi * u)  # monotone for |warp| < 1/π
        trajs.append(np.stack([np.interp(phase, dense, path[:, j]) for j in range(3)], 1))
    meta = {"seed": seed, "generator": "scripts/make_planar_demos.py", "robot": "planar3"}
    return Demonstrations(trajs, metadata=meta)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "tgo" / "data" / "planar_demos.npz")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--num", type=int, default=10)
    args = ap.parse_args()
    demos = make_demos(args.num, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    demos.save(args.out)
    print(f"wrote {args.out}: {demos.num_demos} demonstrations, lengths {demos.lengths}")


if __name__ == "__main__":
    main()
