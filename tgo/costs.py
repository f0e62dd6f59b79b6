"""Cost terms of the demonstration-guided cost functional (paper eq. 10), and the protocol that
a user's own term follows.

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
  ``curvature[:, k, i]`` is the D×D block of waypoints i and i−k; see :mod:`tgo.banded`).

Public conveniences on every term: ``forward(traj) -> (B,)``, ``functional_gradient(traj) ->
(B, N, D)`` (rows 0 and N−1 zero) and ``curvature(traj) -> (B, b+1, N, D, D)``.

Weights are not part of the built-in terms: the planner multiplies them in, so a tuner can
change them without rebuilding anything. A user's term carries a default ``weight``.

Example::

    import torch, tgo
    from tgo.costs import CostTerm, TermEvaluation

    robot = tgo.Robot.builtin("planar3")
    traj = torch.zeros(1, 40, 3, dtype=torch.float64)
    smooth = tgo.SmoothnessCost()
    c, g, H = smooth(traj), smooth.functional_gradient(traj), smooth.curvature(traj)   # (1,), (1, 40, 3), (1, 2, 40, 3, 3)

A term of one's own, a task-space via point (its gradient and curvature are checked against
autograd in the tests)::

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

    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(40)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    via = ViaPoint(robot, guide.mean_ee[:, 20] + torch.tensor([0.0, 0.1], dtype=torch.float64), 20)
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="tgo"), terms=[via])
    result = planner.plan(guide.mean_q, tgo.Scene.empty(robot.task_dim), guide)
    result.costs["via"][:, -1]                                  # the via term's final value
"""

from __future__ import annotations

import copy
import dataclasses

import torch
from torch import Tensor, nn

from .robot import KinematicState, Robot
from .scene import Scene
from .trajectory import time_step, upsample, upsample_transpose

__all__ = [
    "TrajectoryKinematics",
    "TermEvaluation",
    "CostTerm",
    "SmoothnessCost",
    "DemonstrationCost",
    "ObstacleCost",
    "ManipulabilityCost",
    "local_collision_cost",
    "collision_curvature",
    "manipulability",
    "adjugate",
    "add_bands",
    "OBSTACLE_GRADIENTS",
]

SPEED_EPS = 1e-6  # m/s; keeps ‖ẋ‖ differentiable where a body point is at rest
MANIP_EPS = 1e-12  # keeps √det(JJᵀ) differentiable at singularities


def add_bands(a: Tensor | None, b: Tensor | None) -> Tensor | None:
    """Sum of two lower block bands (…, b+1, N, D, D) of possibly different widths and
    broadcastable batch shapes (None is zero)."""
    if a is None:
        return b
    if b is None:
        return a
    if a.shape[-4] < b.shape[-4]:
        a, b = b, a
    if a.shape[-4] == b.shape[-4]:
        return a + b
    out = a.expand(torch.broadcast_shapes(a.shape[:-4], b.shape[:-4]) + a.shape[-4:]).clone()
    out[..., : b.shape[-4], :, :, :] += b
    return out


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
        return cls(traj, subsamples, robot.kinematics(fine, validate=validate))

    @property
    def dt(self) -> float:
        return time_step(self.traj.shape[1])

    @property
    def ee(self) -> Tensor:
        """End-effector positions at the waypoints, (B, N, P)."""
        return self.state.positions[:, :: self.subsamples, 0]

    @property
    def body(self) -> Tensor:
        """Body-point positions at every fine sample, (B, Nf, U, P)."""
        return self.state.positions[:, :, 1:]

    def point_zeros(self) -> Tensor:
        """A zero task-space gradient (B, Nf, K, P) to fill in."""
        return self.state.positions.new_zeros(self.state.positions.shape)

    def joint_gradient(self, point_grads: Tensor) -> Tensor:
        """(B, Nf, K, P) task-space gradients -> (B, N, D) waypoint gradients."""
        return upsample_transpose(self.state.vjp(point_grads), self.subsamples)

    def point_jacobian_products(self, point_vectors: Tensor, first: int = 0) -> Tensor:
        """J_kᵀ a_k per point and fine sample (not summed): (B, Nf, K', P) -> (B, Nf, K', D) for
        the points ``first .. first+K'-1`` (see :meth:`tgo.robot.KinematicState.point_vjp`)."""
        return self.state.point_vjp(point_vectors, first)

    def waypoint_jacobian(self, point: int = 0) -> Tensor:
        """Positional Jacobian (B, N, P, D) of one point (0: the end effector) at the waypoints."""
        st = self.state.every(self.subsamples)
        J = st.jacobian_world(point)  # (B, N, 3, D)
        axes = st.robot.task_axes
        return J if axes == (0, 1, 2) else J[..., list(axes), :]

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


def _zero_ends(g: Tensor) -> Tensor:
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

    def functional_gradient(self, traj: Tensor) -> Tensor:
        """The gradient (B, N, D) that the planner uses (rows 0 and N−1 zero)."""
        tk = self._kinematics(traj.detach())
        ev = self.evaluate(tk, order=1)
        g = torch.zeros_like(traj)
        if ev.point_gradient is not None:
            g = g + tk.joint_gradient(ev.point_gradient)
        if ev.joint_gradient is not None:
            g = g + ev.joint_gradient
        return _zero_ends(g)

    def curvature(self, traj: Tensor) -> Tensor | None:
        """The Gauss–Newton curvature (B, b+1, N, D, D) over all waypoints (None: zero)."""
        return self.evaluate(self._kinematics(traj.detach()), order=2).curvature


def _difference_band(N: int, D: int, like: Tensor, scale: float) -> Tensor:
    """scale·KᵀK over all N waypoints as a block band (1, 2, N, D, D): K the first differences."""
    eye = torch.eye(D, dtype=like.dtype, device=like.device)
    diag = like.new_full((N,), 2 * scale)
    diag[0] = diag[-1] = scale
    band = like.new_zeros(1, 2, N, D, D)
    band[0, 0] = diag[:, None, None] * eye
    band[0, 1, 1:] = -scale * eye
    return band


class SmoothnessCost(CostTerm):
    """c_smooth = ½∫‖q̇‖²dt (eq. 19), discretized as ½‖Kτ + e‖²/dt (eq. 20) with the
    first-difference matrix K over the interior waypoints and the fixed start and goal in e
    (eqs. 21-22). Its gradient is Kᵀ(Kτ + e)/dt (eq. 23) and its curvature KᵀK/dt exactly
    (block tridiagonal, identity blocks). K is never formed: differences of neighbouring
    waypoints compute the same products."""

    name = "smooth"
    needs_kinematics = False

    def __init__(self):
        super().__init__(None, 1)

    def evaluate(self, tk, order=1):
        traj, dt = tk.traj, tk.dt
        vel = torch.diff(traj, dim=1)  # (B, N-1, D) = rows of Kτ + e
        out = TermEvaluation(0.5 * vel.pow(2).sum((1, 2)) / dt)
        if order >= 1:
            g = torch.zeros_like(traj)
            g[:, 1:-1] = (vel[:, :-1] - vel[:, 1:]) / dt
            out.joint_gradient = g
        if order >= 2:
            out.curvature = _difference_band(traj.shape[1], traj.shape[2], traj, 1.0 / dt)
        return out


class DemonstrationCost(CostTerm):
    """c_demo = ½∫ x̃ₑᵀ Σₑ⁻¹ x̃ₑ dt (eq. 12), x̃ₑ = xₑ(t) − μₑ(t); gradient Jᵀ Σₑ⁻¹ x̃ₑ (eq. 13);
    Gauss–Newton curvature JᵀΣₑ⁻¹J per waypoint (block diagonal).

    ``mean`` (B, N, P) and ``precision`` (B, N, P, P) (B may be 1) come from
    :meth:`tgo.TrajectoryDistribution.condition`."""

    name = "demo"
    batched = ("mean", "precision")

    def __init__(self, robot: Robot, mean: Tensor, precision: Tensor, subsamples: int = 1):
        super().__init__(robot, subsamples)
        self.mean = mean
        self.precision = precision

    def evaluate(self, tk, order=1):
        x = tk.ee  # (B, N, P)
        if x.shape[1] != self.mean.shape[1]:
            raise ValueError(f"demonstration cost: expected {self.mean.shape[1]} waypoints, got {x.shape[1]}")
        err = x - self.mean.to(x)
        prec = self.precision.to(x)
        perr = (prec @ err[..., None]).squeeze(-1)  # (B, N, P)
        out = TermEvaluation(0.5 * (err * perr).sum((1, 2)) * tk.dt)
        if order >= 1:
            pg = tk.point_zeros()  # (B, Nf, K, P)
            pg[:, :: tk.subsamples, 0] = perr * tk.dt
            out.point_gradient = pg
        if order >= 2:
            J = tk.waypoint_jacobian(0)  # (B, N, P, D)
            out.curvature = (J.transpose(-1, -2) @ (prec * tk.dt) @ J)[:, None]  # (B, 1, N, D, D)
        return out


def local_collision_cost(d: Tensor, margin: Tensor) -> tuple[Tensor, Tensor]:
    """Eq. 16 with its third case corrected to be continuous (as in CHOMP):

    c = 0 for d > m;  (d − m)²/(2m) for 0 < d ≤ m;  −d + m/2 for d ≤ 0.
    Returns c and dc/dd.

    Computed branch-free: with e = clamp(d, 0, m) − m (−m inside, 0 beyond the margin),
    c = e²/(2m) − min(d, 0) and dc/dd = e/m, which are the three cases above."""
    m = margin
    e = torch.minimum(d.clamp_min(0), m) - m
    dc = e / m
    c = 0.5 * e * dc - d.clamp_max(0)
    return c, dc


def collision_curvature(d: Tensor, margin: Tensor) -> Tensor:
    """The Gauss–Newton curvature of eq. 16's local cost along d, from writing c = ½r²:
    (c′)²/(2c) = 1/m inside the margin (0 < d < m, where it is c″ exactly), 1/(m − 2d) in
    penetration (d ≤ 0, continuous at d = 0, where c itself is linear) and 0 beyond the margin."""
    m = margin
    return torch.where(d < m, 1.0 / (m - 2 * d.clamp_max(0)), torch.zeros_like(d))


OBSTACLE_GRADIENTS = ("exact", "functional")


class ObstacleCost(CostTerm):
    """c_obs = ½∫∫ c(x_u(t)) ‖ẋ_u(t)‖ du dt (eq. 15) over every body sphere u, with the local
    cost of eq. 16 (third case corrected, see :func:`local_collision_cost`) and d the signed
    distance from the sphere's surface (the sphere radius is subtracted).

    The cost is evaluated on the trajectory upsampled ``subsamples`` times, so obstacles are
    seen between waypoints as well. ``margin`` is a float or a tensor (B, N, U) of per-waypoint,
    per-body-point margins (the paper's ε·σ_u^max(t), floored by a minimum margin); it is
    interpolated to the fine samples.

    Gradient: with ``gradient="exact"`` (the default) the exact gradient of the discretized
    cost above (it equals autograd to round-off, so a step acceptance test on this cost always
    sees a descent direction); with ``gradient="functional"`` eq. 17-18 (CHOMP's workspace
    functional gradient) at every fine sample, with ẋ and ẍ from central differences. The two
    agree as the sampling is refined, since Dᵀ(c·v̂) → −d/dt(c·v̂) = −‖ẋ‖(v̂v̂ᵀ∇c + c·κ).

    Curvature: ½h·‖ẋ_u‖·c̃(d)·(J_uᵀ∇d)(J_uᵀ∇d)ᵀ per sample and body sphere, with c̃ of
    :func:`collision_curvature` and the speed held fixed (Gauss–Newton), mapped to the
    waypoints through the sub-sample interpolation (block tridiagonal)."""

    name = "obs"
    batched = ("scene", "margin")

    def __init__(self, robot: Robot, scene: Scene, margin: Tensor | float, subsamples: int = 4,
                 gradient: str = "exact"):
        super().__init__(robot, subsamples)
        if scene.dim != robot.task_dim:
            raise ValueError(f"obstacle cost: scene is {scene.dim}-D but robot '{robot.name}' works in {robot.task_dim}-D")
        if gradient not in OBSTACLE_GRADIENTS:
            raise ValueError(f"obstacle cost: expected gradient in {list(OBSTACLE_GRADIENTS)}, got '{gradient}'")
        self.margin = margin
        self.gradient = gradient
        # the cost vanishes beyond the margin: distances are needed exactly only within the largest
        # margin plus the largest body-sphere radius, which lets large point clouds skip far spheres
        radii = robot.body_radii  # (U,) float64 on the host, no device copy
        reach = (float(margin.max()) if isinstance(margin, Tensor) else float(margin)) + (float(radii.max()) if radii.numel() else 0.0)
        self.scene = scene.broad_phase(reach)

    def _margin(self, like: Tensor, num_waypoints: int, subsamples: int) -> Tensor:
        m = self.margin
        if not isinstance(m, Tensor):
            return like.new_full((1, 1, 1), float(m))
        m = m.to(like)
        if m.ndim == 3 and m.shape[1] == num_waypoints:
            m = upsample(m, subsamples) if subsamples > 1 else m
        return m.clamp_min(1e-6)

    def evaluate(self, tk, order=1):
        x = tk.body  # (B, Nf, U, P)
        B, Nf = x.shape[:2]
        h = tk.dt / tk.subsamples
        m = self._margin(x, tk.traj.shape[1], tk.subsamples)
        sd, sd_grad = self.scene.signed_distance(x)  # (B', Nf, U), (B', Nf, U, P)
        d = sd - self.robot.radii(x)
        c, dc = local_collision_cost(d, m)
        vel = torch.empty_like(x)
        vel[:, 1:-1] = (x[:, 2:] - x[:, :-2]) / (2 * h)
        vel[:, 0] = (x[:, 1] - x[:, 0]) / h
        vel[:, -1] = (x[:, -1] - x[:, -2]) / h
        speed = torch.hypot(torch.linalg.vector_norm(vel, dim=-1), vel.new_tensor(SPEED_EPS))  # (B, Nf, U)
        out = TermEvaluation(0.5 * (c * speed).sum((1, 2)) * h)
        if order >= 1:
            if self.gradient == "exact":
                out.point_gradient = _exact_obstacle_gradient(x, sd_grad, c, dc, vel, speed, h)
            else:
                out.point_gradient = _functional_obstacle_gradient(x, sd_grad, c, dc, vel, speed, h)
        if order >= 2:
            w = 0.5 * h * speed * collision_curvature(d, m)  # (B, Nf, U)
            rows = tk.point_jacobian_products(sd_grad.expand(B, *sd_grad.shape[1:]), first=1)  # (B, Nf, U, D)
            H = (rows * w[..., None]).transpose(-1, -2) @ rows  # (B, Nf, D, D)
            out.curvature = tk.sample_curvature(H)
        return out


def _functional_obstacle_gradient(x, sd_grad, c, dc, vel, speed, h: float) -> Tensor:
    """(B, Nf, K, P) point gradients (end effector 0) of eq. 17-18 at every fine sample."""
    B = max(x.shape[0], sd_grad.shape[0])
    acc = torch.zeros_like(x)
    acc[:, 1:-1] = (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]) / h**2
    vhat = vel / speed[..., None]

    def perp(v):  # (I − v̂v̂ᵀ) v
        return v - vhat * (vhat * v).sum(-1, keepdim=True)

    grad_c = dc[..., None] * sd_grad
    kappa = perp(acc) / speed[..., None].pow(2)
    g = 0.5 * h * speed[..., None] * (perp(grad_c) - c[..., None] * kappa)  # (B, Nf, U, P)
    pg = torch.cat([torch.zeros_like(g[:, :, :1]), g], 2)  # end effector gets no obstacle gradient here
    return pg.expand(B, *pg.shape[1:])


def _exact_obstacle_gradient(x, sd_grad, c, dc, vel, speed, h: float) -> Tensor:
    """(B, Nf, K, P) point gradients (end effector 0) of ½h·Σ c(d)·‖v‖ over the body samples:
    ½h·(c′·‖v‖·∇d + Dᵀ(c·v/‖v‖)), with Dᵀ the adjoint of :class:`ObstacleCost`'s velocity
    stencil (central differences inside, one-sided at the ends: Σ_j w_j·∂v_j/∂x_k for every
    sample k), accumulated in place into the body columns; h cancels in the adjoint
    (½h/(2h) = ¼ inside, ½h/h = ½ at the ends)."""
    B, Nf, U, P = max(x.shape[0], sd_grad.shape[0]), *x.shape[1:]
    pg = x.new_zeros(B, Nf, U + 1, P)
    body = pg[:, :, 1:]
    body += (0.5 * h * dc * speed)[..., None] * sd_grad
    w = (0.25 * c / speed)[..., None] * vel  # (B, Nf, U, P): ¼·c·v̂
    body[:, 2:] += w[:, 1:-1]
    body[:, :-2] -= w[:, 1:-1]
    body[:, 1] += 2 * w[:, 0]
    body[:, 0] -= 2 * w[:, 0]
    body[:, -1] += 2 * w[:, -1]
    body[:, -2] -= 2 * w[:, -1]
    return pg


def adjugate(A: Tensor) -> Tensor:
    """adj(A) = det(A)·A⁻¹ for (..., P, P) matrices, finite at singular A (closed forms for
    P ≤ 3, from the SVD beyond)."""
    P = A.shape[-1]
    if P == 1:
        return torch.ones_like(A)
    if P == 2:
        a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
        return torch.stack([torch.stack([d, -b], -1), torch.stack([-c, a], -1)], -2)
    if P == 3:  # rows of adj(A) are the cross products of A's columns
        c0, c1, c2 = A[..., :, 0], A[..., :, 1], A[..., :, 2]
        cross = torch.linalg.cross
        return torch.stack([cross(c1, c2, dim=-1), cross(c2, c0, dim=-1), cross(c0, c1, dim=-1)], -2)
    # A = U diag(s) Vᵀ  ->  adj(A) = det(U) det(V) · V diag(Π_{j≠i} s_j) Uᵀ (finite when A is singular)
    U, S, Vh = torch.linalg.svd(A)
    ones = torch.ones_like(S[..., :1])
    left = torch.cumprod(torch.cat([ones, S[..., :-1]], -1), -1)
    right = torch.cumprod(torch.cat([ones, S.flip(-1)[..., :-1]], -1), -1).flip(-1)
    sign = torch.linalg.det(U) * torch.linalg.det(Vh)
    return sign[..., None, None] * (Vh.transpose(-1, -2) * (left * right)[..., None, :]) @ U.transpose(-1, -2)


def manipulability(state, grad: bool = True) -> tuple[Tensor, Tensor | None, Tensor]:
    """√det(J Jᵀ) of the end effector (...,), its gradient d/dq (..., D) (or None) and J (..., P, D),
    from the frames of one FK pass (no autograd).

    With A = JJᵀ, d√det A / dq_i = ⟨adj(A) J, ∂J/∂q_i⟩_F / √det A, and for the geometric
    Jacobian (J_j = z_j × (p − o_j) for a revolute joint, z_j for a prismatic one)
    ∂J_j/∂q_i = z_i × J_j if joint i is j or an ancestor of j (and revolute), z_j × J_i if j is a
    strict ancestor of i (and revolute), else 0."""
    r = state.robot._consts(state.points_world)
    J3 = state.jacobian_world(0, per_motion=True)  # (..., 3, M): M = D without mimic joints
    J = state.to_joints(J3[..., r["task_axes"], :])  # (..., P, D)
    det = torch.linalg.det(J @ J.transpose(-1, -2))
    man = torch.sqrt(det.clamp_min(0) + MANIP_EPS)
    if not grad:
        return man, None, J
    G3 = torch.zeros_like(J3)
    G3[..., r["task_axes"], :] = state.from_joints(adjugate(J @ J.transpose(-1, -2)) @ J)  # (..., 3, M)
    z = state.joint_axes.permute(1, 0, 2).reshape(*J3.shape[:-2], -1, 3)  # (..., M, 3)
    Jc, Gc = J3.transpose(-1, -2), G3.transpose(-1, -2)  # columns as vectors, (..., D, 3)
    rev = r["is_revolute"].to(J.dtype)  # (D,)
    anc = r["joint_ancestor"].to(J.dtype)  # (D, D): i is j or an ancestor of j
    strict = anc * (1 - torch.eye(anc.shape[0], dtype=J.dtype, device=J.device))
    s1 = torch.einsum("ij,...jc->...ic", anc, torch.linalg.cross(Jc, Gc, dim=-1))
    s2 = torch.einsum("ji,...jc->...ic", strict, rev[:, None] * torch.linalg.cross(Gc, z, dim=-1))
    dman = state.to_joints(rev * (z * s1).sum(-1) + (Jc * s2).sum(-1)) / man[..., None]
    return man, dman, J


class ManipulabilityCost(CostTerm):
    """c_man = −∫ √det(J Jᵀ) dt (eq. 24, with JJᵀ instead of the paper's JᵀJ, which is
    singular for a redundant arm). Its gradient is analytic (:func:`manipulability`, from the
    shared FK pass; ``gradient="autograd"`` differentiates a second FK pass instead). With
    ``project=True`` it is projected onto the null space of the end-effector Jacobian,
    (I − J⁺J)∇c (eq. 25), so it does not move the end effector to first order; that direction
    is not the gradient of this cost, so the planner projects only with the paper's functional
    gradients (``gradient: functional``). Its curvature is zero (None): the step along it is
    set by the other terms' curvature and the damping, and the demonstration term's JᵀΣ⁻¹J
    keeps it out of the end effector's way, as the projection does."""

    name = "man"

    def __init__(self, robot: Robot, gradient: str = "analytic", project: bool = False):
        super().__init__(robot, 1)
        if gradient not in ("analytic", "autograd"):
            raise ValueError(f"manipulability cost: expected gradient 'analytic' or 'autograd', got '{gradient}'")
        self.gradient = gradient
        self.project = bool(project)

    def _cost(self, traj: Tensor) -> tuple[Tensor, Tensor]:
        st = self.robot.kinematics(traj, validate=False)
        J = st.jacobians()[..., 0, :, :]  # (B, N, P, D)
        man = torch.sqrt(torch.linalg.det(J @ J.transpose(-1, -2)).clamp_min(0) + MANIP_EPS)
        return -man.sum(1) * time_step(traj.shape[1]), J

    def evaluate(self, tk, order=1):
        dt = time_step(tk.traj.shape[1])
        if self.gradient == "autograd" and order >= 1:
            with torch.enable_grad():
                q = tk.traj.detach().requires_grad_(True)
                cost, J = self._cost(q)
                (g,) = torch.autograd.grad(cost.sum(), q)
            cost, J = cost.detach(), J.detach()
        else:
            st = tk.state.every(tk.subsamples) if tk.state is not None else self.robot.kinematics(tk.traj, validate=False)
            man, dman, J = manipulability(st, order >= 1)
            cost = -man.sum(1) * dt
            if order == 0:
                return TermEvaluation(cost)
            g = -dman * dt
        if self.project:
            null = torch.eye(J.shape[-1], dtype=J.dtype, device=J.device) - torch.linalg.pinv(J) @ J  # (B, N, D, D)
            g = (null @ g[..., None]).squeeze(-1)
        return TermEvaluation(cost, joint_gradient=_zero_ends(g))
