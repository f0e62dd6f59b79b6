"""Closed forms of the built-in planar3 arm in plain numpy, the golden values of the tests.

The arm (``tgo/robots/planar3.urdf``, ``planar3.yaml``) has three revolute joints about z with
links of 0.5, 0.5 and 0.4 m; its body spheres sit evenly on (0, l_k] of each link: 10, 10 and 8
of them, in that order.
"""

from __future__ import annotations

import numpy as np

LINKS = (0.5, 0.5, 0.4)
SPHERES_PER_LINK = (10, 10, 8)


def forward_kinematics(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q (..., 3) -> end effector (..., 2) and body-sphere centres (..., 28, 2)."""
    q = np.asarray(q, dtype=np.float64)
    phi = np.cumsum(q, -1)
    joint = np.zeros(q.shape[:-1] + (2,))
    points = []
    for k, (length, count) in enumerate(zip(LINKS, SPHERES_PER_LINK)):
        axis = np.stack([np.cos(phi[..., k]), np.sin(phi[..., k])], -1)
        points += [joint + length * i / count * axis for i in range(1, count + 1)]
        joint = joint + length * axis
    return joint, np.stack(points, -2)


def manipulability(q: np.ndarray) -> np.ndarray:
    """√det(J Jᵀ) of the end effector, q (..., 3) -> (...,), by Cauchy–Binet: the sum of the
    squared 2×2 minors of J, each the cross product of two columns,
    J₁×J₂ = l1 l2 sin q2 + l1 l3 sin(q2+q3), J₁×J₃ = l1 l3 sin(q2+q3) + l2 l3 sin q3,
    J₂×J₃ = l2 l3 sin q3."""
    q = np.asarray(q, dtype=np.float64)
    l1, l2, l3 = LINKS
    s2, s3, s23 = np.sin(q[..., 1]), np.sin(q[..., 2]), np.sin(q[..., 1] + q[..., 2])
    m12 = l1 * l2 * s2 + l1 * l3 * s23
    m13 = l1 * l3 * s23 + l2 * l3 * s3
    m23 = l2 * l3 * s3
    return np.sqrt(m12**2 + m13**2 + m23**2)


def manipulability_cost(traj: np.ndarray) -> np.ndarray:
    """c_man = −∫√det(JJᵀ)dt of trajectories (B, N, 3) over t in [0, 1], as the planner sums
    it: one sample per waypoint, dt = 1/(N − 1)."""
    m = manipulability(traj)
    return -m.sum(-1) / (m.shape[-1] - 1)
