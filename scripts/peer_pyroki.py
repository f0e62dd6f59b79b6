"""PyRoki (jaxls Levenberg–Marquardt) on tgo's planar benchmark, judged by tgo's dense check.

    pip install -e '.[peer]'
    python scripts/peer_pyroki.py                       # scenes early and late, JSON on stdout
    python scripts/peer_pyroki.py --scene late --iterations 100 --repeats 5
    python scripts/peer_pyroki.py --trajectory --out pyroki.json
    python scripts/peer_pyroki.py --precision float32 --linear-solver dense_cholesky

Logic and formulation: :mod:`tgo.experiments.bench.peer`. The machine may be shared and noisy:
quote timings from one run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tgo.experiments.bench.peer import plan_planar_pyroki, pyroki_available


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", choices=["early", "late"], action="append",
                        help="scene to plan (repeatable; default: early and late)")
    parser.add_argument("--iterations", type=int, default=100, help="jaxls max_iterations (default 100)")
    parser.add_argument("--repeats", type=int, default=3, help="timed solves after compilation (default 3)")
    parser.add_argument("--collision-weight", type=float, default=None, help="override the collision weight")
    parser.add_argument("--precision", choices=["float32", "float64"], default="float64",
                        help="JAX's precision for this process (default float64; PyRoki's own default is float32)")
    parser.add_argument("--linear-solver", choices=["conjugate_gradient", "dense_cholesky"], default="conjugate_gradient",
                        help="jaxls' linear solver (default conjugate_gradient, jaxls' own; dense_cholesky fails in float64)")
    parser.add_argument("--trajectory", action="store_true", help="include the planned trajectory (60 × 3)")
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON to this file")
    args = parser.parse_args(argv)
    if not pyroki_available():
        print("peer_pyroki: PyRoki is not installed; pip install -e '.[peer]'", file=sys.stderr)
        return 1
    weights = None if args.collision_weight is None else {"collision": args.collision_weight}
    results = {}
    for scene in args.scene or ["early", "late"]:
        out = plan_planar_pyroki(scene, max_iterations=args.iterations, repeats=args.repeats, weights=weights,
                                 precision=args.precision, linear_solver=args.linear_solver)
        if not args.trajectory:
            out.pop("trajectory")
        results[scene] = out
    text = json.dumps(results, indent=2)
    print(text)
    if args.out is not None:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
