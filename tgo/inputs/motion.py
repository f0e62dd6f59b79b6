"""The velocity and acceleration limits a user gives, on the command line or in a YAML file.

Each of ``--max-velocity`` and ``--max-acceleration`` takes items (repeatable):

* ``JOINT=VALUE``: that joint's limit (rad/s, rad/s²; m/s, m/s² for a prismatic joint);
* ``VALUE``: every joint's limit (a ``JOINT=VALUE`` item overrides it for that joint);
* ``SCALEx``: a scale of the limits otherwise in use, e.g. ``0.5x`` for half the URDF's velocities
  (of the accelerations: of the default, or of the values given).

A limits YAML holds the same, each key optional::

    velocity: {shoulder_pan_joint: 1.5, elbow_joint: 2.0}   # or one number for every joint
    velocity_scale: 0.5
    acceleration: 4.0
    acceleration_scale: 1.0

The command line's values win over the file's, joint by joint, and its scales over the file's.

Example::

    limits = load_motion_limits(robot, ["0.5x"], ["joint1=3.0"], path=None)   # a tgo.timing.MotionLimits
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from tgo.inputs.files import input_error, read_yaml
from tgo.timing.limits import MotionLimits, motion_limits, positive_limit

__all__ = ["load_motion_limits", "parse_limit_items"]

_KEYS = ("velocity", "velocity_scale", "acceleration", "acceleration_scale")


def _number(text, what: str) -> float:
    try:
        return positive_limit(text, what)
    except ValueError as exc:
        input_error(str(exc))


def parse_limit_items(items: Sequence[str], flag: str, joints: Sequence[str]) -> tuple[dict | None, float | None]:
    """``(per joint {name: value} or None, scale or None)`` of a flag's items; InputError for a
    value that is not positive and finite, a joint the robot lacks, or a repeated scale."""
    every, per_joint, scale = None, {}, None
    for item in items:
        text = str(item).strip()
        name, sep, value = text.partition("=")
        if sep:
            name = name.strip()
            if name not in joints:
                input_error(f"{flag}: no joint named '{name}', expected one of {list(joints)}")
            per_joint[name] = _number(value, f"{flag} {name}")
        elif text.lower().endswith("x"):
            if scale is not None:
                input_error(f"{flag}: a scale given twice ({scale:g}x and {text})")
            scale = _number(text[:-1], f"{flag} scale {text!r}")
        else:
            every = _number(text, flag)
    if every is None and not per_joint:
        return None, scale
    values = {n: every for n in joints} if every is not None else {}
    values.update(per_joint)
    return values, scale


def _from_file(path: Path, joints: Sequence[str]) -> dict:
    data = read_yaml(Path(path), "limits")
    if data is None:
        return {}
    if not isinstance(data, dict):
        input_error(f"limits: {path}: expected a mapping with keys {list(_KEYS)}, got {type(data).__name__}")
    unknown = [k for k in data if k not in _KEYS]
    if unknown:
        input_error(f"limits: {path}: unknown key '{unknown[0]}', expected some of {list(_KEYS)}")
    out = {}
    for key in ("velocity", "acceleration"):
        value = data.get(key)
        if value is None:
            continue
        if isinstance(value, dict):
            items = [f"{k}={v}" for k, v in value.items()]
        elif isinstance(value, list):
            if len(value) != len(joints):
                input_error(f"limits: {path}: {key}: expected {len(joints)} values (one per joint {list(joints)}), "
                            f"got {len(value)}")
            items = [f"{n}={v}" for n, v in zip(joints, value)]
        else:
            items = [str(value)]
        out[key] = parse_limit_items(items, f"limits: {path}: {key}", joints)[0]
    for key in ("velocity_scale", "acceleration_scale"):
        if data.get(key) is not None:
            out[key] = _number(data[key], f"limits: {path}: {key}")
    return out


def load_motion_limits(robot, velocity: Sequence[str] = (), acceleration: Sequence[str] = (),
                       path: str | Path | None = None) -> MotionLimits:
    """The limits from the flags' items and the YAML ``path`` (the flags win, key by key), on top
    of the URDF's velocities and the default accelerations (:func:`tgo.timing.limits.motion_limits`).
    Every problem is an InputError with one message."""
    joints = list(robot.joint_names)
    spec = {} if path is None else _from_file(path, joints)
    for key, items, flag in (("velocity", velocity, "--max-velocity"), ("acceleration", acceleration, "--max-acceleration")):
        values, scale = parse_limit_items(items, flag, joints)
        if values is not None:
            spec[key] = {**spec.get(key, {}), **values}
        if scale is not None:
            spec[f"{key}_scale"] = scale
    try:
        return motion_limits(robot, **spec)
    except ValueError as exc:
        input_error(str(exc))
