"""What a demonstration distribution was made from, for the checks of its use: the robot
(:class:`RobotSignature`, which a conditioned distribution carries and the planner compares with
its own robot) and the demonstrated contexts (:func:`outside_range`: a conditioning context beyond
their range makes the conditional distribution extrapolate).

Example::

    import numpy as np, tgo
    from tgo.demos.provenance import RobotSignature, outside_range

    robot = tgo.Robot.builtin("planar3")
    RobotSignature.of(robot).describe()              # "'planar3' (3 joints, 28 body spheres)"
    contexts = np.array([[0.4, 0.0], [0.5, 0.1]])    # (M, S) demonstrated contexts
    outside_range(contexts, [[0.45, 0.05]])          # None: within the range
    outside_range(contexts, [[0.9, 0.05]])           # 'context [0.9, 0.05] lies outside the demonstrated range ...'
"""

from __future__ import annotations

import dataclasses
import hashlib
import warnings
from typing import Any, Sequence

import numpy as np

__all__ = ["EXTRAPOLATION_SLACK", "RobotSignature", "demonstrated_range", "outside_range", "warn_outside_range"]

# a context counts as outside the demonstrated range where, in some dimension, it lies beyond
# [min, max] of the demonstrations' contexts by more than this fraction of max − min
EXTRAPOLATION_SLACK = 0.25


@dataclasses.dataclass(frozen=True)
class RobotSignature:
    """The robot a distribution was made for: its name, joints D, body spheres U and a digest of
    its body-sphere set (the links, offsets and radii of ``robot.body``; None for a robot without
    one). Robots with equal D, U and digest give the same distribution, whatever their names."""

    name: str
    dof: int
    num_body_spheres: int
    spheres: str | None = None

    @classmethod
    def of(cls, robot: Any) -> "RobotSignature":
        body = getattr(robot, "body", None)
        digest = None
        if body is not None and all(hasattr(body, a) for a in ("links", "offsets", "radii")):
            h = hashlib.sha256("\0".join(body.links).encode())
            h.update(np.ascontiguousarray(body.offsets, dtype=np.float64).tobytes())
            h.update(np.ascontiguousarray(body.radii, dtype=np.float64).tobytes())
            digest = h.hexdigest()[:16]
        return cls(str(getattr(robot, "name", "robot")), int(robot.dof), int(robot.num_body_spheres), digest)

    def describe(self, note: str = "") -> str:
        return f"'{self.name}' ({self.dof} joints, {self.num_body_spheres} body spheres{note})"

    def check(self, robot: Any, what: str = "guide") -> None:
        """Raise ``ValueError`` unless ``robot`` has this signature's joints and body spheres."""
        other = RobotSignature.of(robot)
        counts = (self.dof, self.num_body_spheres) == (other.dof, other.num_body_spheres)
        spheres = self.spheres is None or other.spheres is None or self.spheres == other.spheres
        if not (counts and spheres):
            raise ValueError(f"{what}: made for robot {self.describe()}, but the planner's robot is "
                             f"{other.describe('' if not counts else ', another body-sphere set')}; condition a "
                             "TrajectoryDistribution of the planner's robot")

    @staticmethod
    def common(signatures: Sequence["RobotSignature | None"], what: str) -> "RobotSignature | None":
        """The one signature of ``signatures`` (all equal, or all None), else ``ValueError``."""
        if any(s != signatures[0] for s in signatures):
            shown = sorted({s.describe() if s is not None else "none" for s in signatures})
            raise ValueError(f"{what}: expected distributions of one robot, got robots {shown}")
        return signatures[0]


def demonstrated_range(contexts: Any) -> str:
    """The range [min..max, ...] of the demonstrated contexts (M, S), per dimension."""
    c = np.asarray(contexts, dtype=np.float64)
    return "[" + ", ".join(f"{a:.4g}..{b:.4g}" for a, b in zip(c.min(0), c.max(0))) + "]"


def outside_range(contexts: Any, context: Any) -> str | None:
    """A message naming the contexts of ``context`` (B, S) or (S,) that lie outside the range of
    the demonstrated ``contexts`` (M, S) (see :data:`EXTRAPOLATION_SLACK`), or None."""
    c = np.asarray(contexts, dtype=np.float64)
    s = np.asarray(context, dtype=np.float64).reshape(-1, c.shape[1])
    lo, hi = c.min(0), c.max(0)
    slack = EXTRAPOLATION_SLACK * np.maximum(hi - lo, 1e-9)
    out = (s < lo - slack) | (s > hi + slack)  # (B, S)
    rows = np.flatnonzero(out.any(1))
    if not rows.size:
        return None
    shown = "; ".join(f"{s[b].tolist()}" + (f" (problem {b})" if len(s) > 1 else "") for b in rows[:3])
    more = f" and {rows.size - 3} more" if rows.size > 3 else ""
    return (f"context {shown}{more} lies outside the demonstrated range {demonstrated_range(c)} (beyond it by "
            f"more than {EXTRAPOLATION_SLACK:g} of its span in dimension(s) {np.flatnonzero(out.any(0)).tolist()}): "
            "the conditional distribution extrapolates (its mean is linear in the context, eq. 9, and it follows "
            "the nearest demonstrations)")


def warn_outside_range(contexts: Any, context: Any) -> None:
    """:func:`outside_range` as a ``UserWarning`` of :meth:`TrajectoryDistribution.condition`
    (shown at its caller); tensors are read on the host, once per call."""
    def host(t):
        return t.detach().cpu().numpy() if hasattr(t, "detach") else t

    message = outside_range(host(contexts), host(context))
    if message is not None:
        warnings.warn(f"condition: {message}", UserWarning, stacklevel=3)
