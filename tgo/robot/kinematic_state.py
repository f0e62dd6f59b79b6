"""Differential kinematics of one forward-kinematics pass: point Jacobians and their products.

:class:`KinematicState` (from :meth:`tgo.Robot.kinematic_state`) holds the world positions of the end
effector and the body spheres and the world axes and origins of the joints; Jacobians,
vector-Jacobian products and per-point rows for a Gauss–Newton curvature come from those,
without a second FK pass.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    st = robot.kinematic_state(torch.zeros(4, 50, robot.dof, dtype=torch.float64))   # (B, N, D)
    J = st.jacobians()                                    # (B, N, K, P, D), K = 1 + body spheres
    g = st.vjp(torch.ones_like(st.positions))             # (B, N, D): sum of J_k^T g_k
"""

from __future__ import annotations

import dataclasses
import torch
from torch import Tensor

from tgo.robot.kinematic_layout import KinematicLayout

__all__ = ["KinematicState"]


@dataclasses.dataclass
class KinematicState:
    """Link frames from one FK pass and the points derived from them.

    Points are ordered ``[end effector, body sphere 0, ..., body sphere U-1]`` (K = U + 1)
    and already reduced to the robot's P task axes.
    """

    positions: Tensor  # (..., K, P)
    joint_axes: Tensor  # (M, Bf, 3) world axes of the motions (M = D without mimic joints)
    joint_origins: Tensor  # (M, Bf, 3) world origins of the motions
    points_world: Tensor  # (K, Bf, 3) world point positions
    layout: KinematicLayout  # the robot's points and joints on this device and dtype
    batch_shape: torch.Size

    def jacobians(self) -> Tensor:
        """Positional Jacobians of every point, (..., K, P, D)."""
        r = self.layout
        z, o, p = self.joint_axes, self.joint_origins, self.points_world
        lever = p[:, None] - o[None]  # (K, D, Bf, 3)
        rev = torch.linalg.cross(z[None].expand_as(lever), lever, dim=-1)
        cols = torch.where(r.is_revolute[None, :, None, None], rev, z[None].expand_as(lever))
        cols = cols * r.point_mask[:, :, None, None]  # (K, D, Bf, 3)
        cols = cols[..., r.task_index]  # (K, M, Bf, P)
        J = self.to_joints(cols.permute(2, 0, 3, 1))  # (Bf, K, P, D)
        return J.reshape(*self.batch_shape, *J.shape[1:])

    def to_joints(self, x: Tensor) -> Tensor:
        """Per-motion values (..., M) -> per-joint values (..., D): a mimic frame's column is added
        to its leader's, times the multiplier (no-op without mimic joints)."""
        A = self.layout.motion_map
        return x if A is None else x @ A

    def from_joints(self, x: Tensor) -> Tensor:
        """Per-joint (..., D) -> per-motion (..., M) values, the transpose of :meth:`to_joints`."""
        A = self.layout.motion_map
        return x if A is None else x @ A.T

    def every(self, step: int) -> "KinematicState":
        """This state at every ``step``-th sample of the last batch dimension (e.g. the waypoints
        of an upsampled trajectory), without recomputing FK."""
        if step == 1:
            return self
        *lead, n = self.batch_shape

        def pick(t: Tensor) -> Tensor:  # (X, Bf, 3) -> (X, B'·n', 3)
            t = t.reshape(t.shape[0], *lead, n, t.shape[-1])[..., ::step, :]
            return t.reshape(t.shape[0], -1, t.shape[-1])

        pos = self.positions[..., ::step, :, :]
        return KinematicState(pos, pick(self.joint_axes), pick(self.joint_origins), pick(self.points_world),
                              self.layout, pos.shape[:-2])

    def jacobian_world(self, point: int = 0, per_motion: bool = False) -> Tensor:
        """Full 3-D positional Jacobian of one point, (..., 3, D) in world coordinates (rows not
        reduced to the task axes); columns of joints that do not move the point are zero.
        ``per_motion``: (..., 3, M), one column per motion (see :meth:`to_joints`)."""
        r = self.layout
        z, o = self.joint_axes, self.joint_origins  # (D, Bf, 3)
        p = self.points_world[point]  # (Bf, 3)
        rev = torch.linalg.cross(z, p[None] - o, dim=-1)
        cols = torch.where(r.is_revolute[:, None, None], rev, z) * r.point_mask[point][:, None, None]
        J = cols.permute(1, 2, 0)  # (Bf, 3, M)
        if not per_motion:
            J = self.to_joints(J)
        return J.reshape(*self.batch_shape, *J.shape[1:])

    def vjp(self, point_grads: Tensor) -> Tensor:
        """Σ_k J_kᵀ g_k for task-space gradients ``point_grads`` (..., K, P) -> (..., D),
        without forming the Jacobians.

        For a revolute joint j with world axis z_j through o_j, J_kᵀ g_k summed over the points
        it moves is z_j · (Σ_k p_k × g_k − o_j × Σ_k g_k); for a prismatic one z_j · Σ_k g_k.
        The six per-point sums [g_k, p_k × g_k] are stacked as (Bf, 6, K) and contracted with the
        (K, D) point-joint mask in one GEMM."""
        r = self.layout
        Bf, K = self.points_world.shape[1], self.points_world.shape[0]
        g = point_grads.reshape(Bf, K, point_grads.shape[-1])  # (Bf, K, P)
        if g.shape[-1] == 3 and self.layout.full_task_space:
            p = self.positions.reshape(Bf, K, 3)  # the world points, (Bf, K, 3)
        else:
            g3 = g.new_zeros(Bf, K, 3)
            g3[..., r.task_index] = g
            g, p = g3, self.points_world.transpose(0, 1)
        gx, gy, gz = g.unbind(-1)
        px, py, pz = p.unbind(-1)
        six = torch.stack([gx, gy, gz, py * gz - pz * gy, pz * gx - px * gz, px * gy - py * gx], 1)  # (Bf, 6, K)
        sums = (six.reshape(Bf * 6, K) @ r.point_mask).reshape(Bf, 6, -1)  # (Bf, 6, D)
        sum_g, sum_pxg = sums[:, :3], sums[:, 3:]
        z = self.joint_axes.permute(1, 2, 0)  # (Bf, 3, D)
        o = self.joint_origins.permute(1, 2, 0)
        pris = (z * sum_g).sum(1)  # (Bf, D)
        rev = (z * (sum_pxg - torch.linalg.cross(o, sum_g, dim=1))).sum(1)
        out = self.to_joints(torch.where(r.is_revolute, rev, pris))  # (Bf, D)
        return out.reshape(*self.batch_shape, -1)

    def point_vjp(self, point_vectors: Tensor, first: int = 0) -> Tensor:
        """J_kᵀ a_k for every point separately (not summed): task-space vectors ``point_vectors``
        (..., K', P) on the points ``first .. first+K'-1`` -> (..., K', D), without forming the
        Jacobians. These are the rows of a residual's joint-space Jacobian, from which a
        Gauss–Newton curvature Σ_k w_k (J_kᵀ a_k)(J_kᵀ a_k)ᵀ is built.

        For a revolute joint j (axis z_j through o_j), a_k · (z_j × (p_k − o_j)) =
        z_j · (p_k × a_k) − (z_j × o_j) · a_k; for a prismatic one z_j · a_k. With the per-point
        [a_k, p_k × a_k] (Bf, K', 6) and the per-joint screw columns (Bf, 6, D) this is one
        batched matrix product, masked by the point-joint ancestry."""
        r = self.layout
        K = point_vectors.shape[-2]
        pts = slice(first, first + K)
        Bf = self.points_world.shape[1]
        a = point_vectors.reshape(Bf, K, point_vectors.shape[-1])
        if a.shape[-1] != 3 or not self.layout.full_task_space:
            a3 = a.new_zeros(Bf, K, 3)
            a3[..., r.task_index] = a
            a = a3
        p = self.points_world[pts].transpose(0, 1)  # (Bf, K', 3)
        six = torch.cat([a, torch.linalg.cross(p, a, dim=-1)], -1)  # (Bf, K', 6)
        z = self.joint_axes.transpose(0, 1)  # (Bf, D, 3)
        o = self.joint_origins.transpose(0, 1)
        rev = r.is_revolute[None, :, None]
        top = torch.where(rev, -torch.linalg.cross(z, o, dim=-1), z)  # (Bf, D, 3): multiplies a
        bottom = torch.where(rev, z, torch.zeros_like(z))  # multiplies p × a
        screws = torch.cat([top, bottom], -1).transpose(1, 2)  # (Bf, 6, D)
        out = self.to_joints((six @ screws) * r.point_mask[pts])  # (Bf, K', D)
        return out.reshape(*self.batch_shape, K, -1)
