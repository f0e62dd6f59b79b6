"""Cost terms of the demonstration-guided cost functional (paper eq. 10).

Every term is a ``torch.nn.Module`` over batched joint trajectories ``traj`` (B, N, D) on
t in [0, 1] (dt = 1/(N-1)), with fixed start ``traj[:, 0]`` and goal ``traj[:, -1]``:

* ``forward(traj) -> (B,)``: the discretized cost (differentiable by autograd);
* ``functional_gradient(traj) -> (B, N, D)``: the analytic gradient with respect to the
  waypoints, i.e. the functional gradient of the paper times dt. Start and goal rows are 0.

Weights are not part of a term: the planner multiplies them in, so a tuner can change them
without rebuilding anything.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    traj = torch.zeros(1, 40, 3, dtype=torch.float64)
    smooth = tgo.SmoothnessCost()
    c, g = smooth(traj), smooth.functional_gradient(traj)      # (1,), (1, 40, 3)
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
    "CostTerm",
    "SmoothnessCost",
    "DemonstrationCost",
    "ObstacleCost",
    "ManipulabilityCost",
    "local_collision_cost",
    "manipulability",
    "adjugate",
    "OBSTACLE_GRADIENTS",
]

SPEED_EPS = 1e-6  # m/s; keeps ‖ẋ‖ differentiable where a body point is at rest
MANIP_EPS = 1e-12  # keeps √det(JJᵀ) differentiable at singularities


@dataclasses.dataclass
class TrajectoryKinematics:
    """One FK pass over a trajectory upsampled ``subsamples`` times (waypoints included).

    ``state.positions`` is (B, Nf, K, P) with Nf = (N-1)·S + 1; point 0 is the end effector,
    points 1..U are the body spheres. Costs return task-space gradients on these samples and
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

    def joint_gradient(self, point_grads: Tensor) -> Tensor:
        """(B, Nf, K, P) task-space gradients -> (B, N, D) waypoint gradients."""
        return upsample_transpose(self.state.vjp(point_grads), self.subsamples)


def _zero_ends(g: Tensor) -> Tensor:
    g = g.clone()
    g[:, 0] = 0
    g[:, -1] = 0
    return g


class CostTerm(nn.Module):
    """Base class. Subclasses implement :meth:`evaluate`, which the planner calls with a shared
    :class:`TrajectoryKinematics` so all terms use one FK pass."""

    name = "cost"
    needs_kinematics = True
    batched: tuple[str, ...] = ()  # attributes with a leading problem dimension (B or 1)

    def __init__(self, robot: Robot | None = None, subsamples: int = 1):
        super().__init__()
        self.robot = robot
        self.subsamples = subsamples

    def evaluate(self, tk: TrajectoryKinematics, grad: bool = True) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """Returns cost (B,), task-space point gradients (B, Nf, K, P) or None, and joint-space
        waypoint gradients (B, N, D) or None."""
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
        return self.evaluate(self._kinematics(traj), grad=False)[0]

    def functional_gradient(self, traj: Tensor) -> Tensor:
        tk = self._kinematics(traj.detach())
        _, pg, jg = self.evaluate(tk, grad=True)
        g = torch.zeros_like(traj)
        if pg is not None:
            g = g + tk.joint_gradient(pg)
        if jg is not None:
            g = g + jg
        return _zero_ends(g)


class SmoothnessCost(CostTerm):
    """c_smooth = ½∫‖q̇‖²dt (eq. 19), discretized as ½‖Kτ + e‖²/dt (eq. 20) with the
    first-difference matrix K over the interior waypoints and the fixed start and goal in e
    (eqs. 21-22). Its gradient is Kᵀ(Kτ + e)/dt (eq. 23). K is never formed: differences of
    neighbouring waypoints compute the same products."""

    name = "smooth"
    needs_kinematics = False

    def __init__(self):
        super().__init__(None, 1)

    def evaluate(self, tk, grad=True):
        traj, dt = tk.traj, tk.dt
        vel = torch.diff(traj, dim=1)  # (B, N-1, D) = rows of Kτ + e
        cost = 0.5 * vel.pow(2).sum((1, 2)) / dt
        if not grad:
            return cost, None, None
        g = torch.zeros_like(traj)
        g[:, 1:-1] = (vel[:, :-1] - vel[:, 1:]) / dt
        return cost, None, g


class DemonstrationCost(CostTerm):
    """c_demo = ½∫ x̃ₑᵀ Σₑ⁻¹ x̃ₑ dt (eq. 12), x̃ₑ = xₑ(t) − μₑ(t); gradient Jᵀ Σₑ⁻¹ x̃ₑ (eq. 13).

    ``mean`` (B, N, P) and ``precision`` (B, N, P, P) (B may be 1) come from
    :meth:`tgo.TrajectoryDistribution.condition`."""

    name = "demo"
    batched = ("mean", "precision")

    def __init__(self, robot: Robot, mean: Tensor, precision: Tensor, subsamples: int = 1):
        super().__init__(robot, subsamples)
        self.mean = mean
        self.precision = precision

    def evaluate(self, tk, grad=True):
        x = tk.ee  # (B, N, P)
        if x.shape[1] != self.mean.shape[1]:
            raise ValueError(f"demonstration cost: expected {self.mean.shape[1]} waypoints, got {x.shape[1]}")
        err = x - self.mean.to(x)
        prec = self.precision.to(x)
        perr = (prec @ err[..., None]).squeeze(-1)  # (B, N, P)
        cost = 0.5 * (err * perr).sum((1, 2)) * tk.dt
        if not grad:
            return cost, None, None
        pg = tk.state.positions.new_zeros(tk.state.positions.shape)  # (B, Nf, K, P)
        pg[:, :: tk.subsamples, 0] = perr * tk.dt
        return cost, pg, None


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


OBSTACLE_GRADIENTS = ("functional", "exact")


class ObstacleCost(CostTerm):
    """c_obs = ½∫∫ c(x_u(t)) ‖ẋ_u(t)‖ du dt (eq. 15) over every body sphere u, with the local
    cost of eq. 16 (third case corrected, see :func:`local_collision_cost`) and d the signed
    distance from the sphere's surface (the sphere radius is subtracted).

    The cost is evaluated on the trajectory upsampled ``subsamples`` times, so obstacles are
    seen between waypoints as well. ``margin`` is a float or a tensor (B, N, U) of per-waypoint,
    per-body-point margins (the paper's ε·σ_u^max(t), floored by a minimum margin); it is
    interpolated to the fine samples. The analytic gradient is eq. 17-18 (CHOMP's workspace
    functional gradient) at every fine sample, with ẋ and ẍ from central differences, mapped
    to the waypoints through Jᵀ and the upsampling's adjoint (``gradient="functional"``). With
    ``gradient="exact"`` it is instead the exact gradient of the discretized cost above (the
    velocity stencil's adjoint replaces the curvature term; the two agree as the sampling is
    refined, since Dᵀ(c·v̂) → −d/dt(c·v̂) = −‖ẋ‖(v̂v̂ᵀ∇c + c·κ)); it equals autograd to round-off,
    so a line search on the discrete cost always sees a descent direction."""

    name = "obs"
    batched = ("scene", "margin")

    def __init__(self, robot: Robot, scene: Scene, margin: Tensor | float, subsamples: int = 4,
                 gradient: str = "functional"):
        super().__init__(robot, subsamples)
        if scene.dim != robot.task_dim:
            raise ValueError(f"obstacle cost: scene is {scene.dim}-D but robot '{robot.name}' works in {robot.task_dim}-D")
        if gradient not in OBSTACLE_GRADIENTS:
            raise ValueError(f"obstacle cost: expected gradient in {list(OBSTACLE_GRADIENTS)}, got '{gradient}'")
        self.scene = scene
        self.margin = margin
        self.gradient = gradient

    def _margin(self, like: Tensor, num_waypoints: int) -> Tensor:
        m = self.margin
        if not isinstance(m, Tensor):
            return like.new_full((1, 1, 1), float(m))
        m = m.to(like)
        if m.ndim == 3 and m.shape[1] == num_waypoints:
            m = upsample(m, self.subsamples) if self.subsamples > 1 else m
        return m.clamp_min(1e-6)

    def evaluate(self, tk, grad=True):
        x = tk.body  # (B, Nf, U, P)
        B, Nf = x.shape[:2]
        h = tk.dt / tk.subsamples
        m = self._margin(x, tk.traj.shape[1])
        sd, sd_grad = self.scene.signed_distance(x)  # (B', Nf, U), (B', Nf, U, P)
        d = sd - self.robot.radii(x)
        c, dc = local_collision_cost(d, m)
        vel = torch.empty_like(x)
        vel[:, 1:-1] = (x[:, 2:] - x[:, :-2]) / (2 * h)
        vel[:, 0] = (x[:, 1] - x[:, 0]) / h
        vel[:, -1] = (x[:, -1] - x[:, -2]) / h
        speed = torch.hypot(torch.linalg.vector_norm(vel, dim=-1), vel.new_tensor(SPEED_EPS))  # (B, Nf, U)
        cost = 0.5 * (c * speed).sum((1, 2)) * h
        if not grad:
            return cost, None, None
        if self.gradient == "exact":
            return cost, _exact_obstacle_gradient(x, sd_grad, c, dc, vel, speed, h), None
        acc = torch.zeros_like(x)
        acc[:, 1:-1] = (x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]) / h**2
        vhat = vel / speed[..., None]

        def perp(v):  # (I − v̂v̂ᵀ) v
            return v - vhat * (vhat * v).sum(-1, keepdim=True)

        grad_c = dc[..., None] * sd_grad
        kappa = perp(acc) / speed[..., None].pow(2)
        g = 0.5 * h * speed[..., None] * (perp(grad_c) - c[..., None] * kappa)  # (B, Nf, U, P)
        pg = torch.cat([torch.zeros_like(g[:, :, :1]), g], 2)  # end effector gets no obstacle gradient here
        return cost, pg.expand(max(B, g.shape[0]), *pg.shape[1:]), None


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
    J3 = state.jacobian_world(0)  # (..., 3, D)
    J = J3[..., r["task_axes"], :]  # (..., P, D)
    det = torch.linalg.det(J @ J.transpose(-1, -2))
    man = torch.sqrt(det.clamp_min(0) + MANIP_EPS)
    if not grad:
        return man, None, J
    G3 = torch.zeros_like(J3)
    G3[..., r["task_axes"], :] = adjugate(J @ J.transpose(-1, -2)) @ J  # (..., 3, D)
    z = state.joint_axes.permute(1, 0, 2).reshape(*J3.shape[:-2], -1, 3)  # (..., D, 3)
    Jc, Gc = J3.transpose(-1, -2), G3.transpose(-1, -2)  # columns as vectors, (..., D, 3)
    rev = r["is_revolute"].to(J.dtype)  # (D,)
    anc = r["joint_ancestor"].to(J.dtype)  # (D, D): i is j or an ancestor of j
    strict = anc * (1 - torch.eye(anc.shape[0], dtype=J.dtype, device=J.device))
    s1 = torch.einsum("ij,...jc->...ic", anc, torch.linalg.cross(Jc, Gc, dim=-1))
    s2 = torch.einsum("ji,...jc->...ic", strict, rev[:, None] * torch.linalg.cross(Gc, z, dim=-1))
    dman = (rev * (z * s1).sum(-1) + (Jc * s2).sum(-1)) / man[..., None]
    return man, dman, J


class ManipulabilityCost(CostTerm):
    """c_man = −∫ √det(J Jᵀ) dt (eq. 24, with JJᵀ instead of the paper's JᵀJ, which is
    singular for a redundant arm). Its gradient is analytic (:func:`manipulability`, from the
    shared FK pass; ``gradient="autograd"`` differentiates a second FK pass instead) and is projected onto the
    null space of the end-effector Jacobian, (I − J⁺J)∇c (eq. 25), so it does not move the
    end effector to first order."""

    name = "man"

    def __init__(self, robot: Robot, gradient: str = "analytic"):
        super().__init__(robot, 1)
        if gradient not in ("analytic", "autograd"):
            raise ValueError(f"manipulability cost: expected gradient 'analytic' or 'autograd', got '{gradient}'")
        self.gradient = gradient

    def _cost(self, traj: Tensor) -> tuple[Tensor, Tensor]:
        st = self.robot.kinematics(traj, validate=False)
        J = st.jacobians()[..., 0, :, :]  # (B, N, P, D)
        man = torch.sqrt(torch.linalg.det(J @ J.transpose(-1, -2)).clamp_min(0) + MANIP_EPS)
        return -man.sum(1) * time_step(traj.shape[1]), J

    def forward(self, traj):
        return self._cost(traj)[0]

    def evaluate(self, tk, grad=True):
        dt = time_step(tk.traj.shape[1])
        if self.gradient == "autograd" and grad:
            with torch.enable_grad():
                q = tk.traj.detach().requires_grad_(True)
                cost, J = self._cost(q)
                (g,) = torch.autograd.grad(cost.sum(), q)
            cost, J = cost.detach(), J.detach()
        else:
            st = tk.state.every(tk.subsamples) if tk.state is not None else self.robot.kinematics(tk.traj, validate=False)
            man, dman, J = manipulability(st, grad)
            cost = -man.sum(1) * dt
            if not grad:
                return cost, None, None
            g = -dman * dt
        null = torch.eye(J.shape[-1], dtype=J.dtype, device=J.device) - torch.linalg.pinv(J) @ J  # (B, N, D, D)
        g = (null @ g[..., None]).squeeze(-1)
        return cost, None, _zero_ends(g)
