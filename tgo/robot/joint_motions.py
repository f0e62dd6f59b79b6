"""How a URDF joint moves its child link: the (4, 4) motion at a joint value, and the leader that a
mimic joint follows (through chains of mimics).

Example::

    import numpy as np
    from tgo.robot.joint_motions import motion_matrix
    from tgo.robot.urdf import JointSpec
    spec = JointSpec("j", "revolute", "base", "arm", np.eye(4), np.array([0.0, 0.0, 1.0]), None)
    motion_matrix(spec, np.pi / 2)[:3, :3].round(6)     # a quarter turn about z
"""

from __future__ import annotations

import math

import numpy as np

from tgo.robot.urdf import JointSpec

__all__ = ["mimic_leader", "motion_matrix", "skew"]


def mimic_leader(name: str, joints: dict, mimics: dict) -> tuple[str | None, float, float]:
    """The independent joint that mimic joint ``name`` follows (through chains of mimics) and the
    composed multiplier and offset; leader None when the chain ends at a fixed joint."""
    mult, off, seen = 1.0, 0.0, {name}
    while name in mimics:
        leader, m, o = mimics[name]
        if leader not in joints:
            raise ValueError(f"kinematics: joint '{name}' mimics an unknown joint '{leader}'")
        if leader in seen:
            raise ValueError(f"kinematics: joint '{name}': the <mimic> tags form a cycle")
        seen.add(leader)
        mult, off = mult * m, off + mult * o
        name = leader
    return (None if joints[name].kind == "fixed" else name), mult, off


def motion_matrix(spec: "JointSpec", value: float) -> np.ndarray:
    """(4, 4) motion of a joint at ``value`` (rad or m) about (along) its axis."""
    T = np.eye(4)
    if spec.kind == "prismatic":
        T[:3, 3] = spec.axis * value
    elif spec.kind == "revolute":
        K = skew(spec.axis)
        T[:3, :3] = np.eye(3) + math.sin(value) * K + (1 - math.cos(value)) * K @ K
    return T


def skew(a: np.ndarray) -> np.ndarray:
    """The cross-product matrix [a]× (3, 3) of a vector a (3,)."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
