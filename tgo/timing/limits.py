"""The velocity and acceleration limits a timed trajectory keeps: from the URDF, given per joint,
or as a scale of them.

A URDF gives velocity limits (``<limit velocity=...>``) and no acceleration limits. Where no
acceleration limit is given, tgo uses :data:`DEFAULT_ACCELERATION_PER_VELOCITY` times the
joint's velocity limit: every joint may reach its full speed in half a second, which is well
inside what industrial arms and cobots allow (the Panda's datasheet gives 7.5 to 20 rad/s²
against 4.35 here). Pass the robot's own values where they are known.

Example::

    limits = motion_limits(robot)                                   # URDF velocities, default accelerations
    limits = motion_limits(robot, velocity_scale=0.5,               # half the URDF's speed,
                           acceleration={"panda_joint1": 7.5})      # one joint's acceleration given
    limits.velocity, limits.acceleration                            # (D,), (D,) float64 arrays
    limits.summary()                                                # per joint, value and where it came from
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence, Union

import numpy as np

__all__ = ["DEFAULT_ACCELERATION_PER_VELOCITY", "MotionLimits", "motion_limits", "positive_limit"]

DEFAULT_ACCELERATION_PER_VELOCITY = 2.0  # 1/s: full speed in 0.5 s where no acceleration limit is given

LimitSpec = Union[None, float, Mapping[str, float], Sequence[float]]


@dataclasses.dataclass(frozen=True)
class MotionLimits:
    """Per-joint limits (D,) in rad/s and rad/s² (m/s, m/s² for prismatic joints), in the robot's
    joint order, with where each value came from (``"urdf"``, ``"given"``, ``"default"``, with
    ``" x <scale>"`` where a scale applies)."""

    joint_names: tuple[str, ...]
    velocity: np.ndarray
    acceleration: np.ndarray
    velocity_source: tuple[str, ...]
    acceleration_source: tuple[str, ...]

    def summary(self) -> dict:
        """``{joint: {velocity, acceleration, velocity_source, acceleration_source}}`` (for metrics.json)."""
        return {n: {"velocity": float(v), "velocity_source": vs, "acceleration": float(a), "acceleration_source": as_}
                for n, v, a, vs, as_ in zip(self.joint_names, self.velocity, self.acceleration,
                                            self.velocity_source, self.acceleration_source)}

    def describe(self) -> str:
        """One line: the limits' sources, e.g. ``velocity from the URDF, acceleration 2 x velocity per s``."""
        def words(sources, default):
            kinds = sorted(set(sources))
            return ", ".join(default if k == "default" else k.replace("urdf", "the URDF") for k in kinds)
        return (f"velocity: {words(self.velocity_source, 'default')}; acceleration: "
                f"{words(self.acceleration_source, f'the default ({DEFAULT_ACCELERATION_PER_VELOCITY:g} x velocity per s)')}")


def positive_limit(value, what: str) -> float:
    """``value`` as a float, or ValueError starting with ``what`` unless it is positive and finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{what}: expected a positive finite number, got {value!r}")
    return v


def _given(spec: LimitSpec, names: Sequence[str], what: str, unit: str) -> list[float | None]:
    """Per joint the given value or None: a number for every joint, a sequence of D, or a mapping
    of joint names (each checked) to values."""
    if spec is None:
        return [None] * len(names)
    if isinstance(spec, Mapping):
        unknown = [k for k in spec if k not in names]
        if unknown:
            raise ValueError(f"{what}: no joint named '{unknown[0]}', expected one of {list(names)}")
        return [None if n not in spec else positive_limit(spec[n], f"{what} of joint '{n}' ({unit})") for n in names]
    if isinstance(spec, (int, float, np.floating, np.integer)):
        v = positive_limit(spec, f"{what} ({unit})")
        return [v] * len(names)
    values = list(spec)
    if len(values) != len(names):
        raise ValueError(f"{what}: expected {len(names)} values (one per joint {list(names)}), got {len(values)}")
    return [positive_limit(v, f"{what} of joint '{n}' ({unit})") for n, v in zip(names, values)]


def motion_limits(
    robot,
    velocity: LimitSpec = None,
    acceleration: LimitSpec = None,
    velocity_scale: float = 1.0,
    acceleration_scale: float = 1.0,
) -> MotionLimits:
    """The limits of ``robot``'s joints: the URDF's velocity limits, replaced per joint by
    ``velocity`` (a number for every joint, D values, or ``{joint: value}``) and then multiplied
    by ``velocity_scale``; accelerations from ``acceleration`` (same forms) or
    :data:`DEFAULT_ACCELERATION_PER_VELOCITY` times the velocity limit, then multiplied by
    ``acceleration_scale``. ValueError for a value that is not positive and finite, a joint the
    robot lacks, or a joint with no velocity limit from either source (the message says how to
    pass one)."""
    names = tuple(robot.joint_names)
    vs = positive_limit(velocity_scale, "velocity scale")
    acs = positive_limit(acceleration_scale, "acceleration scale")
    urdf_v = robot.max_velocity.tolist()
    given_v = _given(velocity, names, "velocity limit", "rad/s or m/s")
    given_a = _given(acceleration, names, "acceleration limit", "rad/s² or m/s²")
    missing = [n for n, u, g in zip(names, urdf_v, given_v) if g is None and not math.isfinite(u)]
    if missing:
        raise ValueError(
            f"robot '{robot.name}': joint{'s' if len(missing) > 1 else ''} {', '.join(repr(m) for m in missing)} "
            f"{'have' if len(missing) > 1 else 'has'} no velocity limit in the URDF (<limit velocity=...> missing or 0): "
            f"pass one with --max-velocity {missing[0]}=V (rad/s or m/s; tgo.motion_limits(robot, "
            f"velocity={{'{missing[0]}': V}})) or add it to the URDF")
    scale = "" if vs == 1.0 else f" x {vs:g}"
    velocity_out = np.array([(u if g is None else g) * vs for u, g in zip(urdf_v, given_v)], dtype=np.float64)
    v_src = tuple(("urdf" if g is None else "given") + scale for g in given_v)
    ascale = "" if acs == 1.0 else f" x {acs:g}"
    accel = np.array([(DEFAULT_ACCELERATION_PER_VELOCITY * v if g is None else g) * acs
                      for v, g in zip(velocity_out, given_a)], dtype=np.float64)
    a_src = tuple(("default" if g is None else "given") + ascale for g in given_a)
    return MotionLimits(names, velocity_out, accel, v_src, a_src)
