"""The built-in cost terms of the demonstration-guided cost functional (paper eq. 10).

:class:`SmoothnessCost` (eqs. 19-23), :class:`DemonstrationCost` (eqs. 12-13),
:class:`ObstacleCost` (eqs. 15-18) and :class:`ManipulabilityCost` (eqs. 24-25), each a
:class:`tgo.optim.cost_term.CostTerm`: its cost (B,), gradient (B, N, D) and Gauss–Newton curvature
in lower block-band form (B, b+1, N, D, D). The protocol (:class:`CostTerm`,
:class:`TermEvaluation`, :class:`TrajectoryKinematics`) is exported here as well, for terms of
one's own; see :mod:`tgo.optim.cost_term`.

Weights are not part of the built-in terms: the planner multiplies them in, so a tuner can
change them without rebuilding anything. A user's term carries a default ``weight``.

Example::

    import torch, tgo

    robot = tgo.Robot.builtin("planar3")
    traj = torch.zeros(1, 40, 3, dtype=torch.float64)
    smooth = tgo.SmoothnessCost()
    c, g, H = smooth(traj), smooth.grad(traj), smooth.curvature(traj)   # (1,), (1, 40, 3), (1, 2, 40, 3, 3)
"""

from __future__ import annotations

import math
import numbers

import torch
from torch import Tensor

from tgo.linalg.band_storage import add_bands
from tgo.scene.clearance import body_clearance
from tgo.optim.cost_term import CostTerm, TermEvaluation, TrajectoryKinematics, zero_ends
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.core.trajectory import time_step, upsample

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
    "MANIPULABILITY_GRADIENTS",
]

SPEED_EPS = 1e-6  # m/s; keeps ‖ẋ‖ differentiable where a body sphere is at rest
MANIP_EPS = 1e-12  # keeps √det(JJᵀ) differentiable at singularities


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


OBSTACLE_GRADIENTS = ("exact", "functional")  # the words of tgo.GradientSource
MANIPULABILITY_GRADIENTS = ("exact", "functional", "autograd")


class ObstacleCost(CostTerm):
    """c_obs = ½∫∫ c(x_u(t)) ‖ẋ_u(t)‖ du dt (eq. 15) over every body sphere u, with the local
    cost of eq. 16 (third case corrected, see :func:`local_collision_cost`) and d the signed
    distance from the sphere's surface (the sphere radius is subtracted).

    The cost is evaluated on the trajectory upsampled ``subsamples`` times, so obstacles are
    seen between waypoints as well. ``margin`` is a float or a tensor (B, N, U) of per-waypoint,
    per-body-sphere margins in metres, each finite and > 0 since eq. 16 divides by it (the
    paper's ε·σ_u^max(t), floored by a minimum margin); it is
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
        if isinstance(margin, Tensor):  # eq. 16 divides by the margin: it must be > 0 everywhere
            if margin.numel() and not bool((torch.isfinite(margin) & (margin > 0)).all()):
                bad = margin[~(torch.isfinite(margin) & (margin > 0))]
                raise ValueError(f"obstacle cost: expected margin > 0 (m, finite), got a smallest margin of {float(bad.min())}")
        elif isinstance(margin, bool) or not isinstance(margin, numbers.Real) or not math.isfinite(margin) or margin <= 0:
            raise ValueError(f"obstacle cost: expected margin > 0 (m, finite), got {margin}")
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
        d, sd_grad = body_clearance(self.robot, self.scene, x)  # (B', Nf, U), (B', Nf, U, P)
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
    r = state.layout
    J3 = state.jacobian_world(0, per_motion=True)  # (..., 3, M): M = D without mimic joints
    J = state.to_joints(J3[..., r.task_index, :])  # (..., P, D)
    det = torch.linalg.det(J @ J.transpose(-1, -2))
    man = torch.sqrt(det.clamp_min(0) + MANIP_EPS)
    if not grad:
        return man, None, J
    G3 = torch.zeros_like(J3)
    G3[..., r.task_index, :] = state.from_joints(adjugate(J @ J.transpose(-1, -2)) @ J)  # (..., 3, M)
    z = state.joint_axes.permute(1, 0, 2).reshape(*J3.shape[:-2], -1, 3)  # (..., M, 3)
    Jc, Gc = J3.transpose(-1, -2), G3.transpose(-1, -2)  # columns as vectors, (..., D, 3)
    rev = r.is_revolute.to(J.dtype)  # (D,)
    anc = r.joint_ancestor.to(J.dtype)  # (D, D): i is j or an ancestor of j
    strict = anc * (1 - torch.eye(anc.shape[0], dtype=J.dtype, device=J.device))
    s1 = torch.einsum("ij,...jc->...ic", anc, torch.linalg.cross(Jc, Gc, dim=-1))
    s2 = torch.einsum("ji,...jc->...ic", strict, rev[:, None] * torch.linalg.cross(Gc, z, dim=-1))
    dman = state.to_joints(rev * (z * s1).sum(-1) + (Jc * s2).sum(-1)) / man[..., None]
    return man, dman, J


class ManipulabilityCost(CostTerm):
    """c_man = −∫ √det(J Jᵀ) dt (eq. 24, with JJᵀ instead of the paper's JᵀJ, which is
    singular for a redundant arm). ``gradient`` uses the planner's words
    (:class:`tgo.GradientSource`): ``"exact"`` (the default) is the closed form
    (:func:`manipulability`, from the shared FK pass); ``"autograd"`` differentiates a second FK
    pass instead; ``"functional"`` is the paper's eq. 25, the exact gradient projected onto the
    null space of the end-effector Jacobian, (I − J⁺J)∇c, so it does not move the end effector
    to first order. That direction is not the gradient of this cost, so the planner uses it
    only with the paper's functional gradients (``gradient: functional``). Its curvature is zero (None): the step along it is
    set by the other terms' curvature and the damping, and the demonstration term's JᵀΣ⁻¹J
    keeps it out of the end effector's way, as the projection does."""

    name = "man"

    def __init__(self, robot: Robot, gradient: str = "exact"):
        super().__init__(robot, 1)
        if gradient not in MANIPULABILITY_GRADIENTS:
            raise ValueError(f"manipulability cost: expected gradient in {list(MANIPULABILITY_GRADIENTS)}, got '{gradient}'")
        self.gradient = gradient

    def _cost(self, traj: Tensor) -> tuple[Tensor, Tensor]:
        st = self.robot.kinematic_state(traj, validate=False)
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
            st = tk.state.every(tk.subsamples) if tk.state is not None else self.robot.kinematic_state(tk.traj, validate=False)
            man, dman, J = manipulability(st, order >= 1)
            cost = -man.sum(1) * dt
            if order == 0:
                return TermEvaluation(cost)
            g = -dman * dt
        if self.gradient == "functional":
            null = torch.eye(J.shape[-1], dtype=J.dtype, device=J.device) - torch.linalg.pinv(J) @ J  # (B, N, D, D)
            g = (null @ g[..., None]).squeeze(-1)
        return TermEvaluation(cost, joint_gradient=zero_ends(g))
