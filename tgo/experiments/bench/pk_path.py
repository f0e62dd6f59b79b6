"""The plain pytorch-kinematics path, the baseline of the benchmark's ``pk_ratio`` item.

Example::

    import tgo
    from tgo.experiments.bench.pk_path import PkPathRobot
    pk_robot = PkPathRobot(tgo.Robot.builtin("panda"))   # plans like the robot, on pk's FK and Jacobians
"""

from __future__ import annotations

import pytorch_kinematics as pk
import torch
from torch import Tensor

from tgo.robot.kinematic_state import KinematicState
from tgo.robot.robot import Robot
from tgo.robot.pk_chain import build_chain

__all__ = ["PkPathRobot"]


class PkState(KinematicState):
    """A :class:`KinematicState` whose Jᵀg uses pk's per-link ``SerialChain.jacobian``."""

    q: Tensor | None = None  # (Bf, D) the configurations of the FK pass
    serials: dict | None = None  # link -> (pk SerialChain, its joint columns, its points)

    def vjp(self, point_grads: Tensor) -> Tensor:
        q = self.q
        Bf = q.shape[0]
        g = point_grads.reshape(Bf, -1, point_grads.shape[-1])  # (Bf, K, P)
        axes = self.layout.task_index
        out = q.new_zeros(Bf, q.shape[1])
        pw = self.points_world.transpose(0, 1)  # (Bf, K, 3)
        for link, (serial, cols, points) in self.serials.items():
            J6, T = serial.jacobian(q[:, cols], ret_eef_pose=True)  # FK again, (Bf, 6, d), (Bf, 4, 4)
            r = pw[:, points] - T[:, None, :3, 3]  # (Bf, k, 3) lever from the link origin
            Jv, Jw = J6[:, None, :3], J6[:, None, 3:]  # (Bf, 1, 3, d)
            Jp = Jv + torch.linalg.cross(Jw, r[..., None].expand_as(Jw.expand(-1, len(points), -1, -1)), dim=2)
            Jp = Jp[:, :, axes]  # (Bf, k, P, d): one materialized Jacobian per point
            out[:, cols] += torch.einsum("bkp,bkpd->bd", g[:, points], Jp)
        return out.reshape(*self.batch_shape, -1)


class PkPathRobot(Robot):
    """``robot`` on the plain pytorch-kinematics path: FK by ``chain.forward_kinematics_tensor``
    (float32-parsed constants) and Jacobians by one ``SerialChain`` per body link. For
    benchmarks only; it plans like ``robot`` up to pk's 1e-8 m constant error."""

    def __init__(self, robot: Robot):
        self.__dict__.update(robot.__dict__)
        self._cache = {}
        self._pk_cache: dict = {}
        self._point_links = [robot.end_effector_link, *robot.body.links]

    def _pk(self, like: Tensor):
        key = (like.device, like.dtype)
        if key not in self._pk_cache:
            chain = build_chain(self.urdf).to(dtype=like.dtype, device=like.device)
            base = build_chain(self.urdf)  # SerialChain needs pk's default float32 chain
            serials = {}
            names = self.joint_names
            for link in dict.fromkeys(self._point_links):
                serial = pk.SerialChain(base, link).to(dtype=like.dtype, device=like.device)
                cols = [names.index(j) for j in serial.get_joint_parameter_names()]
                points = [k for k, l in enumerate(self._point_links) if l == link]
                serials[link] = (serial, torch.tensor(cols, device=like.device), torch.tensor(points, device=like.device))
            self._pk_cache[key] = (chain, serials)
        return self._pk_cache[key]

    def kinematic_state(self, q: Tensor, validate: bool = True) -> KinematicState:
        if validate:
            self.check_configuration(q)
        c = self.layout(q)
        chain, serials = self._pk(q)
        qf = q.reshape(-1, self.dof)
        T = chain.forward_kinematics_tensor(qf, analytical_grad=False)  # (F, Bf, 4, 4)
        Tp = T[c.point_frame_idx]
        pw = (Tp[..., :3, :3] @ c.point_offsets[:, None, :, None]).squeeze(-1) + Tp[..., :3, 3]
        Td = T[c.motion_frame_idx]
        z = (Td[..., :3, :3] @ c.axes[:, None, :, None]).squeeze(-1)
        pos = pw[..., c.task_index].transpose(0, 1)
        st = PkState(pos.reshape(*q.shape[:-1], *pos.shape[1:]), z, Td[..., :3, 3], pw, c, q.shape[:-1])
        st.q, st.serials = qf, serials
        return st
