"""Avoiding demonstrations for tuning: a YAML listing of demonstrations, each recorded in its own
obstacle scene, with its context and its split.

The listing (paths relative to its own folder)::

    demonstrations:
      - name: scene_00                 # optional; default: the demonstration file's stem
        demo: avoid_00.csv             # one demonstration: a CSV (time + joints) or an .npz of one (T, D) array
        obstacles: [scene_00.yaml]     # obstacle YAML files (spheres, boxes, cylinders) and/or
        point_clouds: [scan_00.ply]    # point clouds: at least one of the two (its scene)
        context: [0.49, 0.01, 0.02]    # where the guide demonstrations carry contexts (or context_* CSV columns)
        split: train                   # train | heldout, on every entry or on none (then k-fold cross-validation)

Every problem is an :class:`tgo.inputs.InputError` whose one-line message names the listing, the
entry and the file: a missing scene, a demonstration with another number of joints, a
demonstration that passes into its own scene's obstacles by more than ``tolerance`` (its body
spheres' clearance, the check of ``tgo plan``'s start and goal applied along the whole
demonstration), contexts on some entries but not others, or a split without a held-out entry.

Example::

    import tgo
    from tgo.inputs import load_avoiding
    robot = tgo.Robot.builtin("panda")
    avoiding = load_avoiding("tgo/data/panda_tuning/avoiding.yaml", robot, context_dim=3)
    avoiding[0].name, avoiding[0].q.shape, avoiding[0].split, avoiding[0].obstacles.count
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from tgo.scene.clearance import body_clearance
from tgo.demos.demonstrations import read_npz
from tgo.robot.robot import Robot
from tgo.inputs.demonstrations import read_demo_csv
from tgo.inputs.files import InputError, input_error, read_yaml
from tgo.inputs.obstacles import ObstacleSet, check_obstacle_units, collisions, load_obstacles

__all__ = ["AvoidingDemonstration", "load_avoiding", "SPLITS", "DEFAULT_PENETRATION_TOLERANCE"]

SPLITS = ("train", "heldout")
DEFAULT_PENETRATION_TOLERANCE = 0.02  # m: body spheres are a conservative cover, a grazing demonstration may dip into them
_KEYS = ("name", "demo", "obstacles", "point_clouds", "context", "split")


@dataclasses.dataclass
class AvoidingDemonstration:
    """One avoiding demonstration: ``q`` (T, D) on a uniform time grid over [0, ``duration``] s,
    its scene (:class:`ObstacleSet`), its context (S,) or None, its split ("train", "heldout" or
    None), and where it came from (``path``, the scene ``files``)."""

    name: str
    q: np.ndarray
    duration: float | None
    obstacles: ObstacleSet
    context: np.ndarray | None
    split: str | None
    path: Path
    files: list[Path]
    min_clearance: float = math.nan  # its body spheres' least clearance to its scene (m)


def _paths(value, base: Path, where: str, key: str) -> list[Path]:
    if value is None:
        return []
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(v, str) and v for v in items):
        input_error(f"{where}: expected '{key}' as a file name or a list of them, got {value!r}")
    return [(base / v) if not Path(v).is_absolute() else Path(v) for v in items]


def _read_one(path: Path, robot: Robot, where: str) -> tuple[np.ndarray, np.ndarray | None, float | None]:
    """(q (T, D), context or None, duration or None) of one demonstration file."""
    if not path.is_file():
        input_error(f"{where}: demonstration file not found: {path}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            return read_demo_csv(path, robot)
        if suffix == ".npz":
            try:
                data = read_npz(path, "demonstration")
            except ValueError as exc:
                input_error(str(exc))
            arrays = {k: v for k, v in data.items() if k != "contexts"}
            if len(arrays) != 1 or next(iter(arrays.values())).ndim != 2:
                input_error(f"demonstration: {path}: expected one (T, D) array (one demonstration), got "
                      f"{[f'{k} {v.shape}' for k, v in arrays.items()]}")
            (key, q), = arrays.items()
            if q.dtype.kind not in "fiu":
                input_error(f"demonstration: {path}: array '{key}' holds {q.dtype}, expected numbers")
            if q.shape[1] != robot.dof:
                input_error(f"demonstration: {path}: expected {robot.dof} joints for robot '{robot.name}', '{key}' has "
                      f"{q.shape[1]} (shape {q.shape})")
            if len(q) < 2 or not np.isfinite(q).all():
                input_error(f"demonstration: {path}: expected at least 2 finite samples in '{key}'")
            return np.asarray(q, dtype=np.float64), None, None
        input_error(f"demonstration: {path}: unsupported file type '{path.suffix}', expected .csv or .npz (one demonstration)")
    except InputError as exc:
        input_error(f"{where}: {exc}")


def _check_clearance(robot: Robot, item: AvoidingDemonstration, tolerance: float, where: str) -> float:
    """The least body-sphere clearance of the demonstration to its own scene; InputError if it
    passes into an obstacle by more than ``tolerance``."""
    q = torch.as_tensor(item.q, dtype=torch.float64)
    x = robot.kinematic_state(q, validate=False).positions[:, 1:]  # (T, U, P)
    scene = item.obstacles.scene.to(dtype=torch.float64)
    if scene.batch_size == 0 or not any(item.obstacles.count.values()):
        return math.inf
    d, _ = body_clearance(robot, scene, x[None])  # (1, T, U)
    d = d[0]
    worst = float(d.min())
    if worst < -tolerance:
        t = int(d.min(1).values.argmin())
        hits = collisions(robot, item.obstacles, q[t], limit=1)
        what = hits[0] if hits else "an obstacle"
        input_error(f"{where}: the demonstration {item.path.name} passes {-worst * 100:.3g} cm into its own scene at "
              f"sample {t} of {len(q)} (t = {t / max(1, len(q) - 1):.2f}): {what}; more than the tolerance "
              f"{tolerance * 100:.3g} cm (--penetration-tolerance): check that the scene belongs to this demonstration")
    return worst


def load_avoiding(
    listing: str | Path,
    robot: Robot,
    context_dim: int | None = None,
    voxel: float = 0.02,
    units: str | None = None,
    tolerance: float = DEFAULT_PENETRATION_TOLERANCE,
    require_heldout: bool = True,
) -> list[AvoidingDemonstration]:
    """The avoiding demonstrations of ``listing`` (see the module docstring), each checked against
    ``robot``: its joint count, its scene (``voxel`` m spheres for point clouds; ``units`` as
    ``tgo plan --units``, None: metres with the unit check), its context (``context_dim`` values
    where the guide demonstrations carry contexts, none otherwise) and its clearance to its own
    scene (at least ``-tolerance`` m). ``require_heldout``: a listing that gives splits must mark
    at least one entry ``heldout``."""
    listing = Path(listing)
    data = read_yaml(listing, "avoiding demonstrations")
    top = f"avoiding demonstrations: {listing}"
    if not isinstance(data, dict) or "demonstrations" not in data:
        input_error(f"{top}: expected a mapping with a 'demonstrations' list, got {type(data).__name__}")
    unknown = sorted(set(data) - {"demonstrations"})
    if unknown:
        input_error(f"{top}: unknown key(s) {unknown}, expected 'demonstrations'")
    entries = data["demonstrations"]
    if not isinstance(entries, list) or not entries:
        input_error(f"{top}: expected 'demonstrations' to be a non-empty list, got {entries!r}")
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance >= 0):
        input_error(f"{top}: expected a penetration tolerance >= 0 (m), got {tolerance!r}")
    base = listing.parent
    out: list[AvoidingDemonstration] = []
    for i, entry in enumerate(entries):
        where = f"{top}: entry {i}"
        if not isinstance(entry, dict):
            input_error(f"{where}: expected a mapping with {list(_KEYS)}, got {entry!r}")
        name = entry.get("name")
        if name is not None:
            where += f" ('{name}')"
        bad = sorted(set(entry) - set(_KEYS))
        if bad:
            input_error(f"{where}: unknown key(s) {bad}, expected some of {list(_KEYS)}")
        if not isinstance(entry.get("demo"), str) or not entry["demo"]:
            input_error(f"{where}: expected 'demo', the file of the demonstration")
        path = _paths(entry["demo"], base, where, "demo")[0]
        if name is None:
            name = path.stem
            where += f" ('{name}')"
        yamls = _paths(entry.get("obstacles"), base, where, "obstacles")
        clouds = _paths(entry.get("point_clouds"), base, where, "point_clouds")
        if not yamls and not clouds:
            input_error(f"{where}: the demonstration {path.name} has no scene: give the obstacles it avoided as 'obstacles' "
                  "(YAML files) and/or 'point_clouds'")
        split = entry.get("split")
        if split is not None and split not in SPLITS:
            input_error(f"{where}: expected split to be one of {list(SPLITS)}, got {split!r}")
        q, csv_context, duration = _read_one(path, robot, where)
        context = entry.get("context")
        if context is not None:
            if (not isinstance(context, list) or not context
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in context)):
                input_error(f"{where}: expected 'context' as a list of numbers, got {context!r}")
            context = np.asarray(context, dtype=np.float64)
            if not np.isfinite(context).all():
                input_error(f"{where}: expected finite context values, got {context.tolist()}")
        else:
            context = csv_context
        if context_dim is None and context is not None:
            input_error(f"{where}: it gives a context {context.tolist()}, but the guide demonstrations carry none")
        if context_dim is not None:
            if context is None:
                input_error(f"{where}: the guide demonstrations carry {context_dim}-D contexts; give this demonstration's "
                      "as 'context' (or context_* columns in its CSV)")
            if context.shape != (context_dim,):
                input_error(f"{where}: expected a context of {context_dim} values (the guide demonstrations'), got {len(context)}")
        for f in yamls + clouds:
            if not f.is_file():
                input_error(f"{where}: scene file not found: {f}")
        try:
            obstacles = load_obstacles(robot, clouds, yamls, voxel, units or "m")
            if units is None:
                check_obstacle_units(robot, obstacles, clouds, yamls)
        except InputError as exc:
            input_error(f"{where}: {exc}")
        if not any(obstacles.count.values()):
            input_error(f"{where}: its scene ({', '.join(f.name for f in yamls + clouds)}) holds no obstacle")
        lo, hi = robot.lower.numpy(), robot.upper.numpy()
        outside = ((q < lo - 1e-6) | (q > hi + 1e-6)).any(0)
        if outside.any():
            j = int(np.flatnonzero(outside)[0])
            input_error(f"{where}: the demonstration {path.name} leaves the limits of joint '{robot.joint_names[j]}' "
                  f"[{lo[j]:.4g}, {hi[j]:.4g}]; the planner cannot follow it there")
        item = AvoidingDemonstration(name, q, duration, obstacles, context, split, path, yamls + clouds)
        item.min_clearance = _check_clearance(robot, item, tolerance, where)
        out.append(item)
    names = [a.name for a in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        input_error(f"{top}: the name(s) {dup} are given to several entries; names must be distinct")
    given = [a.split is not None for a in out]
    if any(given) and not all(given):
        missing = [a.name for a in out if a.split is None]
        input_error(f"{top}: entries {missing} give no split while others do; give 'split' on every entry, or on none "
              "for k-fold cross-validation")
    if all(given):
        if not any(a.split == "train" for a in out):
            input_error(f"{top}: no entry has split 'train': nothing to tune on")
        if require_heldout and not any(a.split == "heldout" for a in out):
            input_error(f"{top}: no entry has split 'heldout', so the tuned settings cannot be checked on held-out "
                  "demonstrations: mark some 'split: heldout', leave 'split' out everywhere for k-fold "
                  "cross-validation, or pass --no-heldout")
    return out


def splits(items: Sequence[AvoidingDemonstration]) -> dict[str, list[int]]:
    """Indices per split ("train", "heldout"); empty lists where no split is given."""
    return {s: [i for i, a in enumerate(items) if a.split == s] for s in SPLITS}
