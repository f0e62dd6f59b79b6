"""The protocol of a cost term: what the planner asks of every term, built-in or a user's own.

Every term is a ``torch.nn.Module`` over batched joint trajectories ``traj`` (B, N, D) on
t in [0, 1] (dt = 1/(N-1)), with fixed start ``traj[:, 0]`` and goal ``traj[:, -1]``. The
planner calls :meth:`CostTerm.evaluate` with one shared :class:`TrajectoryKinematics` (one FK
pass for every term) and an ``order``:

* 0: the discretized cost (B,);
* 1: and its gradient with respect to the waypoints, given as task-space gradients on the FK
  samples (``point_gradient``, mapped to joints by one Jᵀ product for all terms together) and/or
  as joint-space gradients (``joint_gradient``);
* 2: and a positive-semidefinite Gauss–Newton curvature in the block-banded layout of the
  second-order step (``curvature``, (B, b+1, N, D, D), lower block-band form:
  ``curvature[:, k, i]`` is the D×D block of waypoints i and i−k; see :mod:`tgo.linalg.band_storage`).

Public conveniences on every term: ``forward(traj) -> (B,)``, ``grad(traj) ->
(B, N, D)`` (rows 0 and N−1 zero) and ``curvature(traj) -> (B, b+1, N, D, D)``. The built-in
terms live in :mod:`tgo.optim.costs`, which exports these names as well.

A term of one's own, a task-space via point (its gradient and curvature are checked against
autograd in the tests). Example::

    import torch, tgo
    from tgo.optim.cost_term import CostTerm, TermEvaluation

    class ViaPoint(CostTerm):
        # ½‖x_e(t_i) − target‖² at waypoint i: the end effector passes through a point

        name = "via"
        batched = ("target",)

        def __init__(self, robot, target, index, weight=100.0):
            super().__init__(robot, subsamples=1, weight=weight)
            self.target, self.index = target, index            # (B or 1, P), waypoint index

        def evaluate(self, tk, order=1):
            err = tk.ee[:, self.index] - self.target            # (B, P)
            out = TermEvaluation(0.5 * err.pow(2).sum(-1))
            if order >= 1:
                pg = tk.point_zeros()                           # (B, Nf, K, P)
                pg[:, self.index * tk.subsamples, 0] = err
                out.point_gradient = pg
            if order >= 2:                                      # JᵀJ at that waypoint
                J = tk.waypoint_jacobian(0)[:, self.index]      # (B, P, D)
                out.curvature = tk.block_diagonal_at(self.index, J.mT @ J)
            return out

    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(40)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    via = ViaPoint(robot, guide.mean_ee[:, 20] + torch.tensor([0.0, 0.1], dtype=torch.float64), 20)
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="tgo"), terms=[via])
    result = planner.plan(guide.mean_q, tgo.Scene.empty(robot.task_dim), guide)
    result.term_costs["via"][:, -1]                             # the via term's final value
"""

from __future__ import annotations

import copy
import dataclasses

import torch
from torch import Tensor, nn

from tgo.robot.kinematic_state import KinematicState
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.core.trajectory import time_step, upsample, upsample_transpose

__all__ = ["TrajectoryKinematics", "TermEvaluation", "CostTerm"]


@dataclasses.dataclass
class TermEvaluation:
    """What a cost term returns for a batch of B trajectories (N waypoints, D joints).

    cost (B,); point_gradient (B, Nf, K, P) task-space gradients on the FK samples (point 0 the
    end effector, 1..U the body spheres) or None; joint_gradient (B, N, D) or None (the
    gradient is Jᵀ·point_gradient, through the upsampling, plus joint_gradient); curvature
    (B, b+1, N, D, D) a symmetric positive-semidefinite Gauss–Newton curvature in lower
    block-band form, or None (zero). Any leading 1 broadcasts over the batch."""

    cost: Tensor
    point_gradient: Tensor | None = None
    joint_gradient: Tensor | None = None
    curvature: Tensor | None = None


@dataclasses.dataclass
class TrajectoryKinematics:
    """One FK pass over a trajectory upsampled ``subsamples`` times (waypoints included), and
    the maps from task space to the waypoints that the terms share.

    ``state.positions`` is (B, Nf, K, P) with Nf = (N-1)·S + 1; point 0 is the end effector,
    points 1..U are the body spheres. Terms return task-space gradients on these samples and
    :meth:`joint_gradient` maps them to the waypoints with one vector-Jacobian product."""

    traj: Tensor  # (B, N, D)
    subsamples: int
    state: KinematicState | None

    @classmethod
    def compute(cls, robot: Robot | None, traj: Tensor, subsamples: int = 1, validate: bool = False) -> "TrajectoryKinematics":
        if robot is None:
            return cls(traj, subsamples, None)
        fine = upsample(traj, subsamples)
        return cls(traj, subsamples, robot.kinematic_state(fine, validate=validate))

    @property
    def dt(self) -> float:
        return time_step(self.traj.shape[1])

    @property
    def ee(self) -> Tensor:
        """End-effector positions at the waypoints, (B, N, P)."""
        return self.state.positions[:, :: self.subsamples, 0]

    @property
    def body(self) -> Tensor:
        """Body-sphere positions at every fine sample, (B, Nf, U, P)."""
        return self.state.positions[:, :, 1:]

    def point_zeros(self) -> Tensor:
        """A zero task-space gradient (B, Nf, K, P) to fill in."""
        return self.state.positions.new_zeros(self.state.positions.shape)

    def joint_gradient(self, point_grads: Tensor) -> Tensor:
        """(B, Nf, K, P) task-space gradients -> (B, N, D) waypoint gradients."""
        return upsample_transpose(self.state.vjp(point_grads), self.subsamples)

    def point_jacobian_products(self, point_vectors: Tensor, first: int = 0) -> Tensor:
        """J_kᵀ a_k per point and fine sample (not summed): (B, Nf, K', P) -> (B, Nf, K', D) for
        the points ``first .. first+K'-1`` (see :meth:`tgo.robot.kinematic_state.KinematicState.point_vjp`)."""
        return self.state.point_vjp(point_vectors, first)

    def waypoint_jacobian(self, point: int = 0) -> Tensor:
        """Positional Jacobian (B, N, P, D) of one point (0: the end effector) at the waypoints."""
        st = self.state.every(self.subsamples)
        J = st.jacobian_world(point)  # (B, N, 3, D)
        return J if st.layout.full_task_space else J[..., st.layout.task_index, :]

    def sample_curvature(self, H: Tensor) -> Tensor:
        """Per-sample joint-space curvatures H (B, Nf, D, D) -> the waypoint block band
        (B, 2, N, D, D) (block diagonal (B, 1, N, D, D) without sub-samples): a sample at
        fraction α of segment k depends on (1−α)·q_k + α·q_{k+1}, so it adds (1−α)²H, α²H and
        α(1−α)H to the blocks (k, k), (k+1, k+1) and (k+1, k)."""
        S = self.subsamples
        if S == 1:
            return H[:, None]
        B, Nf, D = H.shape[0], H.shape[1], H.shape[-1]
        N = (Nf - 1) // S + 1
        a = torch.arange(S, dtype=H.dtype, device=H.device) / S
        wts = torch.stack([(1 - a) ** 2, a**2, a * (1 - a)])  # (3, S)
        seg = H[:, :-1].reshape(B, N - 1, S, D * D)
        parts = torch.einsum("ws,bksx->wbkx", wts, seg).reshape(3, B, N - 1, D, D)
        band = H.new_zeros(B, 2, N, D, D)
        band[:, 0, :-1] = parts[0]
        band[:, 0, 1:] += parts[1]
        band[:, 0, -1] += H[:, -1]
        band[:, 1, 1:] = parts[2]
        return band

    def block_diagonal_at(self, index: int, block: Tensor) -> Tensor:
        """A block-diagonal band (B, 1, N, D, D) that is ``block`` (B, D, D) at waypoint ``index``
        and zero elsewhere."""
        N = self.traj.shape[1]
        band = block.new_zeros(block.shape[0], 1, N, *block.shape[-2:])
        band[:, 0, index] = block
        return band


def zero_ends(g: Tensor) -> Tensor:
    g = g.clone()
    g[:, 0] = 0
    g[:, -1] = 0
    return g


class CostTerm(nn.Module):
    """Base class of the cost terms, and the protocol that a user's own term follows.

    A term has a ``name`` (unique among the planner's terms; the key of its cost history), a
    default ``weight`` (used where the planner is not given one, e.g. for a user's term),
    ``needs_kinematics`` (False for terms of the joint values only), ``subsamples`` (the FK
    samples per segment it needs: a term may use more or fewer than the planner's, but the
    planner shares one FK pass, so every term it holds must use the planner's ``subsamples`` or
    not need kinematics), and ``batched``: the names of attributes with a leading problem
    dimension (B or 1), which :meth:`take` slices when the planner drops finished problems.

    :meth:`evaluate` (tk, order) returns a :class:`TermEvaluation`: order 0 the cost, 1 and its
    gradient, 2 and its curvature (None where it has none: a zero curvature is valid, and the
    planner's damping then decides the step along it)."""

    name = "cost"
    needs_kinematics = True
    batched: tuple[str, ...] = ()

    def __init__(self, robot: Robot | None = None, subsamples: int = 1, weight: float = 1.0):
        super().__init__()
        self.robot = robot
        self.subsamples = subsamples
        self.weight = weight

    def evaluate(self, tk: TrajectoryKinematics, order: int = 1) -> TermEvaluation:
        raise NotImplementedError

    def take(self, idx: Tensor) -> "CostTerm":
        """This term restricted to problems ``idx``; data broadcast over the batch (B = 1) stays."""
        out = copy.copy(self)
        for name in self.batched:
            value = getattr(self, name)
            if isinstance(value, Scene):
                setattr(out, name, value.take(idx))
            elif isinstance(value, Tensor) and value.ndim > 0 and value.shape[0] > 1:
                setattr(out, name, value[idx])
        return out

    def _kinematics(self, traj: Tensor) -> TrajectoryKinematics:
        robot = self.robot if self.needs_kinematics else None
        return TrajectoryKinematics.compute(robot, traj, self.subsamples, validate=True)

    def forward(self, traj: Tensor) -> Tensor:
        return self.evaluate(self._kinematics(traj), order=0).cost

    def grad(self, traj: Tensor) -> Tensor:
        """The gradient (B, N, D) that the planner uses (rows 0 and N−1 zero)."""
        tk = self._kinematics(traj.detach())
        ev = self.evaluate(tk, order=1)
        g = torch.zeros_like(traj)
        if ev.point_gradient is not None:
            g = g + tk.joint_gradient(ev.point_gradient)
        if ev.joint_gradient is not None:
            g = g + ev.joint_gradient
        return zero_ends(g)

    def curvature(self, traj: Tensor) -> Tensor | None:
        """The Gauss–Newton curvature (B, b+1, N, D, D) over all waypoints (None: zero)."""
        return self.evaluate(self._kinematics(traj.detach()), order=2).curvature
