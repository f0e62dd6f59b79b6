"""Demonstration inputs: ``.npz`` files (tgo's own or plain arrays), CSV files and ROS bags.

Demonstration CSV files (one per demonstration) have a header row. One column is the time
(``time`` or ``t``, strictly increasing; the samples are resampled to a uniform grid of the same
count); columns named ``context``, ``context_*`` or ``ctx_*`` hold the demonstration's context
(constant over the rows); the remaining columns are the joints, either named exactly as the
robot's joints (any order) or, with other names, exactly ``dof`` of them in the robot's order.
Columns ``<joint>.velocity`` and ``<joint>.acceleration`` of the robot's joints are ignored, so the
``trajectory.csv`` that ``tgo plan`` writes reads back as a demonstration.

Example::

    import tgo
    from tgo.inputs import load_demonstrations, parse_context
    robot = tgo.Robot.builtin("panda")
    demos = load_demonstrations([tgo.data_path("panda_demos.npz")], robot)
    context, warnings = parse_context(None, demos)       # None: the demonstrations carry no context
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import Tensor

from tgo.demos.demonstrations import CONTEXTS_KEY, Demonstrations, read_npz
from tgo.demos.time_alignment import uniform_in_time
from tgo.demos.provenance import outside_range
from tgo.robot.robot import Robot
from tgo.inputs.files import existing_file, input_error, read_text_file

__all__ = [
    "load_demonstrations",
    "plain_npz_demonstrations",
    "duplicate_demonstrations",
    "npz_array_name",
    "parse_context",
    "DEFAULT_TRIM_STILL",
]

TIME_COLUMNS = ("time", "t")
_CONTEXT_COLUMN = re.compile(r"^(context|context_.*|ctx_.*)$", re.IGNORECASE)


def duplicate_demonstrations(demos: Demonstrations, tol: float = 1e-12) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of demonstrations with identical samples (within ``tol``)."""
    out = []
    trajs = demos.trajectories
    for i in range(len(trajs)):
        for j in range(i + 1, len(trajs)):
            if trajs[i].shape == trajs[j].shape and np.max(np.abs(trajs[i] - trajs[j]), initial=0.0) <= tol:
                out.append((i, j))
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _float_cell(cell: str, path: Path, row: int, column: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        input_error(f"demonstration CSV: {path}: row {row}, column '{column}': expected a number, got {cell!r}")
    if not math.isfinite(v):
        input_error(f"demonstration CSV: {path}: row {row}, column '{column}': expected a finite number, got {cell!r}")
    return v


def read_demo_csv(path: Path, robot: Robot) -> tuple[np.ndarray, np.ndarray | None, float]:
    """(samples (T, D) on a uniform time grid, context (S,) or None, duration) of one CSV demonstration."""
    text = read_text_file(path, "demonstration CSV").lstrip("\ufeff")  # spreadsheet exports may start with a BOM
    rows = [r for r in csv.reader(text.splitlines()) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        input_error(f"demonstration CSV: {path}: the file is empty")
    header = [h.strip() for h in rows[0]]
    if all(_is_number(h) for h in header):
        input_error(f"demonstration CSV: {path}: expected a header row (time, joint names...), got numbers {header[:4]}")
    if len(header) == 1 and any(sep in header[0] for sep in ";\t|"):
        sep = next(c for c in ";\t|" if c in header[0])
        input_error(f"demonstration CSV: {path}: the columns are separated by {sep!r}; tgo reads comma-separated files")
    if len(set(header)) != len(header):
        input_error(f"demonstration CSV: {path}: repeated column names in the header {header}")
    body = rows[1:]
    if len(body) < 2:
        input_error(f"demonstration CSV: {path}: expected at least 2 samples, got {len(body)}")
    for r, row in enumerate(body, start=2):
        if len(row) != len(header):
            input_error(f"demonstration CSV: {path}: row {r} has {len(row)} values, the header has {len(header)}")
    values = np.array([[_float_cell(c, path, r, header[k]) for k, c in enumerate(row)]
                       for r, row in enumerate(body, start=2)])
    lower = [h.lower() for h in header]
    tcols = [k for k, h in enumerate(lower) if h in TIME_COLUMNS]
    if len(tcols) != 1:
        input_error(f"demonstration CSV: {path}: expected one time column named 'time' or 't', got columns {header}")
    ccols = [k for k, h in enumerate(header) if _CONTEXT_COLUMN.match(h)]
    # the derivative columns of a timed trajectory (tgo.timing.export): a written plan reads back as a demonstration
    dcols = [k for k, h in enumerate(header) if h.rpartition(".")[2] in ("velocity", "acceleration")
             and h.rpartition(".")[0] in robot.joint_names]
    jcols = [k for k in range(len(header)) if k not in tcols and k not in ccols and k not in dcols]
    names = [header[k] for k in jcols]
    if set(names) == set(robot.joint_names) and len(names) == robot.dof:
        jcols = [jcols[names.index(n)] for n in robot.joint_names]
    elif len(jcols) != robot.dof:
        input_error(f"demonstration CSV: {path}: expected {robot.dof} joint columns for robot '{robot.name}' "
              f"({robot.joint_names}), got {len(jcols)}: {names}")
    elif set(names) & set(robot.joint_names):
        missing = sorted(set(robot.joint_names) - set(names))
        input_error(f"demonstration CSV: {path}: joint columns {names} name some of the robot's joints but not all "
              f"(missing {missing})")
    t = values[:, tcols[0]]
    dt = np.diff(t)
    if (dt <= 0).any():
        r = int(np.flatnonzero(dt <= 0)[0]) + 3
        input_error(f"demonstration CSV: {path}: the time column must increase strictly, it does not at row {r} "
              f"({t[r - 3]:.6g} -> {t[r - 2]:.6g})")
    q = uniform_in_time(t, values[:, jcols])
    context = None
    if ccols:
        c = values[:, ccols]
        if np.ptp(c, axis=0).max() > 1e-12 * max(1.0, np.abs(c).max()):
            input_error(f"demonstration CSV: {path}: context columns {[header[k] for k in ccols]} must be constant over the rows")
        context = c[0]
    return q, context, float(t[-1] - t[0])


_NATIVE_KEYS = ("meta", "names", "metadata_json")
DEFAULT_TRIM_STILL = 1e-3  # rad (m for prismatic joints): resting samples of a bag's demonstration


def npz_array_name(path: Path) -> tuple[Path, str | None]:
    """``demos.npz:ARRAY`` names the array of a plain ``.npz`` to read as the demonstrations."""
    head, sep, name = str(path).rpartition(":")
    if sep and name and head.lower().endswith(".npz") and not path.exists():
        return Path(head), name
    return path, None


def plain_npz_demonstrations(path: Path, data: dict[str, np.ndarray], array: str | None = None,
                             robot: Robot | None = None) -> tuple[Demonstrations, str]:
    """Demonstrations from a plain ``.npz``: one ``(M, N, D)`` array, or one ``(T_i, D)`` array per
    demonstration (in the file's order), and an optional ``(M, S)`` array named ``contexts``;
    ``array`` names the one demonstration array to read. Returns them and a line that says which
    arrays were read as what."""
    where = f"demonstrations: {path}"
    hint = f"name the demonstration array as {path}:ARRAY"
    if array is not None:
        if array not in data:
            input_error(f"{where}: no array '{array}', the file has {list(data)}")
        arrays = {array: data[array]}
    else:
        arrays = {k: v for k, v in data.items() if k != CONTEXTS_KEY}
    for k, v in arrays.items():
        if v.dtype.kind not in "fiu":
            input_error(f"{where}: array '{k}' holds {v.dtype}, expected numbers; {hint}")
        if v.ndim not in (2, 3):
            input_error(f"{where}: array '{k}' has shape {v.shape}: expected one (M, N, D) array or one (T, D) array "
                  f"per demonstration; {hint}")
    if not arrays:
        input_error(f"{where}: the file holds no demonstration arrays")
    three = [k for k, v in arrays.items() if v.ndim == 3]
    if three and len(arrays) > 1:
        shapes = ", ".join(f"'{k}' {v.shape}" for k, v in arrays.items())
        input_error(f"{where}: ambiguous: it holds {shapes}; keep one (M, N, D) array, or {hint}")
    if three:
        (key,) = three
        trajs, names = list(arrays[key]), [f"{key}[{i}]" for i in range(len(arrays[key]))]
        read_as = f"'{key}' {arrays[key].shape} as {len(trajs)} demonstration{'s' if len(trajs) != 1 else ''}"
    else:
        trajs, names = list(arrays.values()), list(arrays)
        read_as = f"{len(trajs)} arrays {list(arrays)} as one demonstration each"
    dof = robot.dof if robot is not None else trajs[0].shape[-1]
    for name, t in zip(names, trajs):
        if t.shape[-1] != dof:
            who = f" for robot '{robot.name}'" if robot is not None else f" (as '{names[0]}')"
            input_error(f"{where}: expected {dof} joints{who}, '{name}' has {t.shape[-1]} (shape {t.shape})")
        if not np.isfinite(t).all():
            i, j = _first_nonfinite_sample(t)
            joint = f"joint '{robot.joint_names[j]}'" if robot is not None else f"joint {j}"
            input_error(f"{where}: demonstration '{name}': expected finite values, got {t[i, j]} at sample {i} ({joint})")
    if len(trajs) < 2:
        input_error(f"{where}: expected at least 2 demonstrations, got {len(trajs)} ({read_as})")
    contexts = data.get(CONTEXTS_KEY)
    if contexts is not None:
        if contexts.dtype.kind not in "fiu" or contexts.ndim != 2 or contexts.shape[0] != len(trajs):
            input_error(f"{where}: array 'contexts' {contexts.dtype} {contexts.shape}: expected (M, S) with M={len(trajs)}")
        read_as += f", 'contexts' {contexts.shape} as their contexts"
    try:
        demos = Demonstrations(trajs, contexts, names=names, metadata={"read_as": f"{path}: read {read_as}"})
    except ValueError as exc:
        input_error(f"{where}: {exc}")
    return demos, f"{path}: read {read_as}"


def _first_nonfinite_sample(a: np.ndarray) -> tuple[int, int]:
    i, j = np.argwhere(~np.isfinite(a))[0]
    return int(i), int(j)


def _bag_demonstrations(paths: list[Path], robot: Robot, topic: str | None, split_gap: float | None,
                        trim_still: float | None) -> Demonstrations:
    from tgo.demos.bags import read_demonstrations

    trajs, names, durations, notes = [], [], [], []
    for p in paths:
        try:
            segments = read_demonstrations(p, robot.joint_names, topic, split_gap, trim_still)
        except ValueError as exc:
            input_error(str(exc))
        for k, seg in enumerate(segments):
            trajs.append(uniform_in_time(seg.t, seg.q))
            names.append(p.stem if len(segments) == 1 else f"{p.stem}_{k}")
            durations.append(float(seg.t[-1]))
        seg = segments[0]
        note = f"{p}: {len(segments)} demonstration(s) from '{seg.topic}' ({seg.stamps} stamps)"
        if seg.skipped:
            note += f", {seg.skipped} message(s) without all of the robot's joints skipped"
        notes.append(note)
    if len(trajs) < 2:
        input_error(f"demonstrations: expected at least 2 demonstrations, got {len(trajs)} from {[str(p) for p in paths]}; "
              "give more bags, or --split-gap to split one bag at its pauses")
    return Demonstrations(trajs, names=names, metadata={"durations_s": durations, "read_as": "; ".join(notes)})


def load_demonstrations(
    paths: Sequence[str | Path],
    robot: Robot,
    topic: str | None = None,
    split_gap: float | None = None,
    trim_still: float | None = DEFAULT_TRIM_STILL,
) -> Demonstrations:
    """Demonstrations from one ``.npz`` file, one CSV file per demonstration, or ROS bags.

    - ``.npz`` written by :meth:`tgo.Demonstrations.save` (it has ``meta``), or a plain one
      (:func:`plain_npz_demonstrations`; ``file.npz:ARRAY`` names its demonstration array);
    - CSV files, at least two (see the module docstring);
    - ROS 1 ``.bag`` / ROS 2 ``.db3``, ``.mcap`` or bag folders of ``sensor_msgs/JointState`` on
      ``topic`` (:mod:`tgo.demos.bags`: one demonstration per bag, or per segment split by a gap in time
      longer than ``split_gap`` s; resting samples within ``trim_still`` of the ends dropped).

    Checks the joint count against ``robot``, finite values, at least 2 demonstrations, no
    duplicates, and contexts on all or none. What was read as what is in ``metadata["read_as"]``."""
    from tgo.demos.bags import is_bag

    paths = [Path(p) for p in paths]
    if not paths:
        input_error("demonstrations: no file given")
    bags = [p for p in paths if is_bag(p)]
    npz = [p for p in paths if npz_array_name(p)[0].suffix.lower() == ".npz"]
    if bags:
        if len(bags) != len(paths):
            input_error(f"demonstrations: give ROS bags or other files, not both, got {[str(p) for p in paths]}")
        for p in paths:
            if not p.exists():
                input_error(f"demonstrations: file not found: {p}")
        demos = _bag_demonstrations(paths, robot, topic, split_gap, trim_still)
    elif topic is not None or split_gap is not None:
        input_error(f"demonstrations: --topic and --split-gap apply to ROS bags, got {[str(p) for p in paths]}")
    elif npz:
        if len(paths) != 1:
            input_error(f"demonstrations: give one .npz file or several CSV files, got {[str(p) for p in paths]}")
        path, array = npz_array_name(paths[0])
        existing_file(path, "demonstrations")
        try:
            data = read_npz(path, "demonstrations")
        except ValueError as exc:
            input_error(str(exc))
        if array is None and any(k in data for k in _NATIVE_KEYS):
            try:
                demos = Demonstrations.load(path)
            except ValueError as exc:
                input_error(str(exc))
        else:
            demos, _ = plain_npz_demonstrations(path, data, array, robot)
        if demos.dof != robot.dof:
            input_error(f"demonstrations: {paths[0]}: expected {robot.dof} joints for robot '{robot.name}', the file has {demos.dof}")
    else:
        other = [p for p in paths if p.suffix.lower() != ".csv"]
        if other:
            input_error(f"demonstrations: unsupported file type '{other[0].suffix}' ({other[0]}), expected .npz, .csv or a ROS bag (.bag, .db3, .mcap)")
        if len(paths) < 2:
            input_error(f"demonstrations: expected at least 2 demonstrations (one CSV file each), got 1 ({paths[0]})")
        read = [read_demo_csv(p, robot) for p in paths]
        has_ctx = [c is not None for _, c, _ in read]
        if any(has_ctx) and not all(has_ctx):
            input_error(f"demonstrations: context columns in {[str(p) for p, h in zip(paths, has_ctx) if h]} but not in "
                  f"{[str(p) for p, h in zip(paths, has_ctx) if not h]}; give a context for every demonstration or none")
        if all(has_ctx):
            dims = {len(c) for _, c, _ in read}
            if len(dims) != 1:
                input_error(f"demonstrations: the CSV files have contexts of different sizes {sorted(dims)}")
        contexts = np.stack([c for _, c, _ in read]) if all(has_ctx) else None
        try:
            demos = Demonstrations([q for q, _, _ in read], contexts, names=[p.stem for p in paths],
                                   metadata={"durations_s": [d for _, _, d in read]})
        except ValueError as exc:
            input_error(str(exc))
    dups = duplicate_demonstrations(demos)
    if dups:
        i, j = dups[0]
        input_error(f"demonstrations: '{demos.names[j]}' duplicates '{demos.names[i]}' (identical samples); "
              "a repeated demonstration fakes certainty in the distribution, remove it")
    return demos


def parse_context(values: Sequence[float] | None, demos: Demonstrations) -> tuple[Tensor | None, list[str]]:
    """The conditioning context (S,) checked against the demonstrations' contexts, and warnings."""
    S = demos.context_dim
    if values is None:
        if S is not None:
            input_error(f"context: the demonstrations carry {S}-D contexts; pass --context with {S} values "
                  f"(demonstrated range {_range(demos.contexts)})")
        return None, []
    c = np.asarray(values, dtype=np.float64)
    if S is None:
        input_error("context: the demonstrations carry no contexts, so a plan cannot be conditioned on one; drop --context")
    if c.shape != (S,):
        input_error(f"context: expected {S} values (the demonstrations' context dimension), got {len(c)}")
    if not np.isfinite(c).all():
        input_error(f"context: expected finite values, got {c.tolist()}")
    outside = outside_range(demos.contexts, c)  # the rule of TrajectoryDistribution.condition's warning
    return torch.as_tensor(c), [] if outside is None else [outside]


def _range(c: np.ndarray) -> str:
    return "[" + ", ".join(f"{a:.4g}..{b:.4g}" for a, b in zip(c.min(0), c.max(0))) + "]"
