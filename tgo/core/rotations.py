"""Rotations as URDF writes them: roll-pitch-yaw angles and rotation matrices.

Example::

    import numpy as np
    from tgo.core.rotations import matrix_rpy, rpy_matrix
    R = rpy_matrix((0.1, -0.2, 0.3))          # (3, 3), R = Rz(yaw) Ry(pitch) Rx(roll)
    assert np.allclose(matrix_rpy(R), (0.1, -0.2, 0.3))
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["rpy_matrix", "matrix_rpy"]


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (rad) -> rotation matrix (3, 3), R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ],
        dtype=np.float64,
    )


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_matrix` (pitch in [-π/2, π/2])."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything into yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])
