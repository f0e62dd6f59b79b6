"""``tgo info``: summarize a demonstrations, bag, scene, trajectory, URDF, point cloud or .rrd file.

Example::

    tgo info runs/plan1/plan.rrd --json
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from tgo.cli.codes import EXIT_OK


def cmd_info(args) -> int:
    from tgo.inputs import InputError

    from tgo.inputs import npz_array_name

    path, array = npz_array_name(Path(args.file))
    if not path.is_file() and not (path / "metadata.yaml").is_file():
        raise InputError(f"{path}: file not found")
    suffix = path.suffix.lower()
    from tgo.scene.pointcloud import POINT_CLOUD_SUFFIXES

    from tgo.demos.bags import bag_info, is_bag

    if is_bag(path):
        try:
            summary = bag_info(path)
        except ValueError as exc:
            raise InputError(str(exc)) from None
    elif suffix == ".npz":
        summary = _info_npz(path, array)
    elif suffix == ".rrd":
        summary = _info_rrd(path)
    elif suffix in (".yaml", ".yml"):
        summary = _info_yaml(path)
    elif suffix == ".urdf":
        summary = _info_urdf(path, args.package_path)
    elif suffix == ".csv" and _looks_like_demo_csv(path):
        summary = _info_csv(path)
    elif suffix in POINT_CLOUD_SUFFIXES:
        summary = _info_cloud(path)
    else:
        raise InputError(f"{path}: unsupported file type '{suffix}', expected .npz, .csv, .yaml, .urdf, .rrd, a point cloud or a ROS bag")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)
    return EXIT_OK


def print_summary(summary: dict, indent: str = "") -> None:
    for k, v in summary.items():
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            print_summary(v, indent + "  ")
        elif isinstance(v, list) and len(v) > 12:
            print(f"{indent}{k}: {v[:12]} ... ({len(v)} in all)")
        else:
            print(f"{indent}{k}: {v}")


def _read_npz_safely(path: Path) -> dict:
    from tgo.demos.demonstrations import read_npz
    from tgo.inputs import InputError

    try:
        return read_npz(path, "npz")
    except ValueError as exc:
        raise InputError(str(exc)) from None


def _info_npz(path: Path, array: str | None = None) -> dict:
    from tgo.demos.demonstrations import Demonstrations
    from tgo.inputs import InputError

    data = _read_npz_safely(path)
    if array is not None:
        return _info_plain_npz(path, data, array)
    if any(k in data for k in ("meta", "names", "metadata_json")):
        try:
            d = Demonstrations.load(path)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        return {"file": str(path), "kind": "demonstrations", "count": d.num_demos, "dof": d.dof,
                "lengths": list(d.lengths), "names": list(d.names), "context_dim": d.context_dim,
                "context_range": None if d.contexts is None else [[float(a), float(b)] for a, b in zip(d.contexts.min(0), d.contexts.max(0))],
                "metadata_keys": sorted(d.metadata)}
    if {"time", "q"} <= set(data):
        q, t = data["q"], data["time"]
        wp = data.get("waypoints", q)
        out = {"file": str(path), "kind": "tgo plan trajectory", "waypoints": int(wp.shape[0]), "dof": int(q.shape[1]),
               "duration_s": float(t[-1] - t[0])}
        if "rate" in data:
            out.update(samples=int(q.shape[0]), rate_hz=float(data["rate"]))
        for key, name in (("qd", "velocity_limit"), ("qdd", "acceleration_limit")):
            if key in data and name in data:
                out[f"peak_{name.split('_')[0]}_fraction"] = float((np.abs(data[key]) / data[name]).max())
        if "joint_names" in data:
            out["joint_names"] = [str(n) for n in data["joint_names"]]
        if "collision_free" in data:
            out["collision_free"] = bool(data["collision_free"])
        return out
    candidates = [v for k, v in data.items() if k != "contexts"]
    looks_like_demos = len(candidates) == 1 or all(v.ndim in (2, 3) and v.dtype.kind in "fiu" for v in candidates)
    if not candidates or not looks_like_demos:  # other arrays: listed, not checked as demonstrations
        return {"file": str(path), "kind": "npz arrays", "arrays": {k: f"{v.dtype} {list(v.shape)}" for k, v in data.items()}}
    return _info_plain_npz(path, data, None)


def _info_plain_npz(path: Path, data: dict, array: str | None) -> dict:
    from tgo.inputs import plain_npz_demonstrations

    d, read_as = plain_npz_demonstrations(path, data, array)
    return {"file": str(path), "kind": "demonstrations (plain arrays)", "read_as": read_as, "count": d.num_demos,
            "dof": d.dof, "lengths": list(d.lengths), "context_dim": d.context_dim,
            "arrays": {k: f"{v.dtype} {list(v.shape)}" for k, v in data.items()}}


def _info_rrd(path: Path) -> dict:
    from tgo.inputs import InputError
    from tgo.viz.recording import read_recording

    try:
        info = read_recording(path)
    except Exception as exc:  # rerun raises its own error types for damaged files
        raise InputError(f"{path}: not a readable Rerun recording ({type(exc).__name__}: {exc})") from None
    return {"file": str(path), "kind": "rerun recording", **info}


def _info_yaml(path: Path) -> dict:
    import torch

    from tgo.inputs import InputError, read_yaml
    from tgo.inputs.obstacles import load_primitives

    data = read_yaml(path, "yaml")
    if isinstance(data, dict) and any(k in data for k in ("spheres", "boxes", "cylinders", "cuboid", "cylinder")):
        P = 3
        for key in ("spheres", "boxes"):
            items = data.get(key)
            if isinstance(items, list) and items and isinstance(items[0], dict) and isinstance(items[0].get("center"), list):
                P = len(items[0]["center"])
                break
        parts, labels, scale = load_primitives(path, P, None)
        from tgo.scene.scene import Scene

        scene = Scene.merge(parts)
        centres = torch.cat([p["centers"][0] for p in scene.primitives.values() if p["centers"].numel()], 0)
        return {"file": str(path), "kind": "obstacle primitives", "dim": P, "count": {k: len(v) for k, v in labels.items()},
                "names": [n for v in labels.values() for n in v],
                "centre_bounds_m": [centres.min(0).values.tolist(), centres.max(0).values.tolist()]}
    if isinstance(data, dict):
        return {"file": str(path), "kind": "yaml", "keys": sorted(map(str, data))}
    raise InputError(f"{path}: expected a YAML mapping, got {type(data).__name__}")


def _info_urdf(path: Path, package_dirs: Sequence[str] = (), fit: bool = True) -> dict:
    """The robot's kinematics and collision geometry, and the body spheres fitted to its meshes
    and boxes with their coverage and overshoot figures (``fit``)."""
    from tgo.inputs import InputError, load_robot
    from tgo.robot.urdf import collision_shapes
    from tgo.robot.packages import resolve_mesh

    robot = load_robot(path, body_spheres="none", package_dirs=package_dirs)
    shapes = collision_shapes(robot.urdf)
    missing = []
    for sh in shapes:
        if sh.kind == "mesh":
            try:
                resolve_mesh(sh.params["filename"], path.parent, list(package_dirs))
            except ValueError as exc:
                missing.append(str(exc))
    if missing:
        raise InputError(f"robot URDF: {path}: {missing[0]}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    kinds: dict[str, int] = {}
    for sh in shapes:
        kinds[sh.kind] = kinds.get(sh.kind, 0) + 1
    limit = lambda v: [None if math.isnan(x) else x for x in v.tolist()]  # JSON has no NaN: null = no limit
    tree = robot.tree
    mimic = {tree.frame_names[int(f)]: robot.joint_names[int(j)]
             for f, j in zip(tree.motion_frame_idx[robot.dof:], tree.motion_joint[robot.dof:])}
    out = {"file": str(path), "kind": "robot URDF", "name": robot.name, "dof": robot.dof, "joints": robot.joint_names,
           "lower": limit(robot.lower), "upper": limit(robot.upper), "links": robot.link_names,
           "base": f"root link '{tree.frame_names[0]}', fixed in the world (tgo plans the joints with the base fixed)",
           "default_end_effector": robot.end_effector_link, "reach_m": round(robot.reach(), 4),
           "collision_shapes": kinds or "none (the end effector alone is checked for collisions)"}
    if mimic:
        out["mimic_links"] = {link: f"follows joint '{leader}'" for link, leader in mimic.items()}
    notes = list(robot.notes)
    if robot.unlimited_joints:
        out["joints_without_limits"] = robot.unlimited_joints
        notes.append("tgo plan needs limits for these joints: --joint-limit JOINT=LOWER,UPPER or --fixed-joint JOINT=VALUE")
    if notes:
        out["notes"] = notes
    if fit and any(sh.kind in ("mesh", "box") for sh in shapes):  # the body spheres tgo plan would fit
        from tgo.robot.spheres.fit import fit_urdf

        try:
            out["sphere_fit"] = fit_urdf(robot.urdf, base_dir=path.parent, package_dirs=list(package_dirs)).summary()
        except ValueError as exc:  # e.g. every shape on the base: tgo plan needs --body-spheres
            out.setdefault("notes", []).append(f"no body spheres: {exc}")
    return out


def _looks_like_demo_csv(path: Path) -> bool:
    try:
        first = path.read_text().splitlines()[0].lower()
    except (OSError, UnicodeDecodeError, IndexError):
        return False
    return any(c.strip() in ("time", "t") for c in first.split(","))


def _info_csv(path: Path) -> dict:
    from tgo.inputs import InputError

    lines = [l for l in path.read_text().splitlines() if l.strip() and not l.lstrip().startswith("#")]
    header = [h.strip() for h in lines[0].split(",")]
    try:
        values = np.array([[float(c) for c in l.split(",")] for l in lines[1:]])
    except ValueError as exc:
        raise InputError(f"{path}: not a numeric CSV after the header ({exc})") from None
    if values.ndim != 2 or values.shape[1] != len(header):
        raise InputError(f"{path}: rows do not match the header's {len(header)} columns")
    t = values[:, [h.lower() for h in header].index("time" if "time" in [h.lower() for h in header] else "t")]
    timed = any(h.endswith((".velocity", ".acceleration")) for h in header)
    return {"file": str(path), "kind": "timed trajectory CSV (tgo plan, tgo time)" if timed else "demonstration CSV",
            "columns": header, "samples": int(len(values)), "time_span_s": [float(t[0]), float(t[-1])]}


def _info_cloud(path: Path) -> dict:
    from tgo.inputs import InputError, millimetre_warning
    from tgo.scene.pointcloud import load_point_cloud, voxel_spheres

    try:
        pts = load_point_cloud(path)
    except Exception as exc:
        raise InputError(f"point cloud: {path}: cannot read it ({type(exc).__name__}: {exc})") from None
    if len(pts) == 0:
        raise InputError(f"point cloud: {path}: the file holds no (finite) points")
    warning = millimetre_warning(pts, f"point cloud {path}", "use tgo plan --units mm")
    out = {"file": str(path), "kind": "point cloud", "points": int(len(pts)), "bounds": [pts.min(0).tolist(), pts.max(0).tolist()],
           "voxel_spheres_at_2cm": None if warning else int(len(voxel_spheres(pts, 0.02)[1]))}
    if warning:
        out["warning"] = warning
    return out
