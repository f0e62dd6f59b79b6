"""``tgo spheres``: fit body spheres to a URDF's collision geometry and write them as YAML and .rrd;
``tgo cache``: the fits kept on disk (:mod:`tgo.robot.spheres.fit_cache`), listed or cleared.

Example::

    tgo spheres robot.urdf --out robot_spheres.yaml --sphere-budget 48
    tgo cache --clear
"""

from __future__ import annotations

import json
from pathlib import Path

from tgo.cli.arguments import sphere_options
from tgo.cli.codes import EXIT_OK
from tgo.cli.info import print_summary


def cmd_spheres(args) -> int:
    import torch

    from tgo import inputs
    from tgo.robot.spheres.link_geometry import link_geometry
    from tgo.viz.sphere_fit_recording import record_fit

    robot = inputs.load_robot(args.urdf, None, "auto", dict(args.fixed_joint) or None, None, args.package_path,
                              None, sphere_options(args), sphere_cache=not args.no_sphere_cache)
    if robot.sphere_fit is None:
        raise inputs.InputError(f"body spheres: {args.urdf}: the URDF has no <collision> shapes to fit spheres to")
    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise inputs.InputError(f"body spheres: --out {out}: expected a .yaml file")
    robot.sphere_fit.write_yaml(out)
    lo, hi = robot.limits(torch.zeros(1, dtype=torch.float64))
    q = torch.zeros(robot.dof, dtype=torch.float64).clamp(lo, hi)
    frames = {k: v.numpy() for k, v in robot.link_frames(q).items()}
    record_fit(robot.sphere_fit, link_geometry(robot.urdf, base_dir=Path(args.urdf).parent, package_dirs=args.package_path), frames, out.with_suffix(".rrd"))
    summary = {"file": str(out), "recording": str(out.with_suffix(".rrd")), **robot.sphere_fit.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)
    return EXIT_OK


def cmd_cache(args) -> int:
    from tgo.robot.spheres.fit_cache import cache_folder, clear_cache, entries

    folder = cache_folder()
    if args.clear:
        print(f"tgo cache: removed {clear_cache()} fitted sphere set(s) from {folder}")
        return EXIT_OK
    found = entries()
    summary = {"folder": str(folder), "fits": len(found), "bytes": sum(n for _, n in found)}
    print(json.dumps(summary, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in summary.items()))
    return EXIT_OK
