"""Where a robot's points and joints sit in its kinematic tree, as tensors on one device and dtype.

A :class:`KinematicLayout` is what the differential kinematics (:class:`tgo.robot.kinematic_state.KinematicState`)
and the costs need to know about a robot besides the frames of an FK pass: which frame carries each
point, which joints move it, which joints are revolute, the task axes, the joint limits and the
body-sphere radii. :meth:`tgo.Robot.layout` builds it once per device and dtype and keeps it.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    layout = robot.layout(torch.zeros((), dtype=torch.float64))
    layout.point_mask.shape          # (K, M): point k moved by motion j, K = 1 + body spheres
    layout.lower, layout.upper       # (D,), (D,) joint limits
"""

from __future__ import annotations

import dataclasses

from torch import Tensor

__all__ = ["KinematicLayout"]


@dataclasses.dataclass(frozen=True, eq=False)
class KinematicLayout:
    """The index and constant tensors of one robot on one device and dtype.

    Points are ordered ``[end effector, body sphere 0, ..., body sphere U-1]`` (K = U + 1); M counts the
    motions (D joints, plus mimic joints that follow a leader); P the task axes."""

    point_frame_idx: Tensor  # (K,) long: the frame that carries each point
    point_offsets: Tensor  # (K, 3) each point in its frame
    point_mask: Tensor  # (K, M) 1 where motion j moves point k
    motion_frame_idx: Tensor  # (M,) long: the frame of each motion's joint
    is_revolute: Tensor  # (M,) bool
    joint_ancestor: Tensor  # (M, M) bool: motion i is motion j or one of its ancestors
    axes: Tensor  # (M, 3) joint axes in their frames
    task_index: Tensor  # (P,) long: the task axes among x, y, z
    task_axes: tuple[int, ...]  # the same, on the host
    lower: Tensor  # (D,) joint limits
    upper: Tensor  # (D,)
    radii: Tensor  # (U,) body-sphere radii
    skeleton_idx: Tensor  # (L,) long: the frames from the root to the end-effector link
    readout: Tensor  # (K + 2M, 4F) reads points, joint axes and origins off the FK columns in one GEMM
    motion_map: Tensor | None  # (M, D) per-motion -> per-joint values (None without mimic joints)

    @property
    def full_task_space(self) -> bool:
        """The task space is x, y, z in that order (no axis is dropped or reordered)."""
        return self.task_axes == (0, 1, 2)
