"""An independent demonstrator: obstacle-avoiding trajectories of another cost family, solved by
another optimizer than tgo's planner, to tune tgo's weights on data that tgo did not make.

It shares only the robot's geometry with tgo (URDF text, end-effector link, joint names and
limits, body spheres); its forward kinematics (pytorch-kinematics), distances, cost and
optimizer are its own. A demonstration q (S, D) on t in [0, 1], start and goal fixed at the
reference's, minimises

    J(q) = w_acc ∫‖q̈ − q̈_ref‖² dt + w_track ∫‖x_e(t) − x_ref(t)‖² dt
           + w_hinge ∫ Σ_u max(0, c − clearance_u(t))² dt + w_hinge ∫‖joint-limit excess‖² dt

(second finite differences and Riemann sums over the S samples): the acceleration of the detour
from the joint reference, the hand's (end effector's) squared Euclidean distance to the hand
reference, and a squared hinge on every body sphere's clearance (distance between centres minus
both radii) below the preferred clearance c. ``torch.optim.LBFGS`` (strong Wolfe line search,
float64, autograd through the FK) solves it on the interior waypoints, from the joint reference,
over a continuation of hinge weights, until every body sphere keeps c within ``tolerance``. It
runs in coordinates y with interior waypoints z = z_ref + M y, M a fixed factor of the
acceleration and tracking terms' Hessian (:meth:`Demonstrator.preconditioner`); the result is
clamped into the joint limits (their penalty leaves less than ``tolerance`` outside).

Why the acceleration of the detour and not of the motion: the hand term leaves the arm's null
space (and, on the Panda, the hand's orientation) to the acceleration term alone, and ∫‖q̈‖²
straightens it: on the Panda the posture drifted up to 1 rad from the demonstrations even with
no obstacle, and a fast flick of the skill was cut by 4-8 cm. Penalising q̈ − q̈_ref keeps the
demonstrated motion where nothing is in the way and makes the detour itself smooth. Only the
hand's position is tracked, so a detour may still turn the wrist: on the Panda the avoiding
demonstrations differ from their reference by up to about 1 rad in the wrist joints.

Values, chosen a priori from the terms' physics (never from a tuner's fit):

* ``tracking_weight`` = 1 (1/m²): the cost's unit, the hand's mean squared deviation in m².
* ``acceleration_weight`` = 1e-5 (1/rad²): hand acceleration ≈ L·q̈ for a reach L ≈ 1 m, and
  balancing w_acc·δx'''' against w_track·L²·δx bends the hand around an obstacle over a time
  scale τ = (w_acc / (w_track L²))^¼ ≈ 0.06 of the motion: a detour that starts and ends
  smoothly over about a tenth of the motion, narrow enough to return to the reference soon
  after the obstacle (1e-4, τ ≈ 0.1, stays off the reference for half of the planar motion).
* ``hinge_weights`` = 1e2 … 1e5 (1/m²), ×√10 per stage, each stage from the last one's
  solution: from a weight that moves the arm out of the obstacle without a stiff first problem
  to one that leaves well under a millimetre of violation; it stops at the first weight whose
  plan keeps c within ``tolerance`` = 1 mm.
* ``gradient_tolerance`` = 1e-5: LBFGS's stop on the largest gradient entry (cost units); a
  stage that ends on another criterion (a stall, the iteration cap) is not converged.

Example::

    import torch, tgo
    from tgo.experiments.demonstrator import Demonstrator
    robot = tgo.Robot.builtin("planar3")
    demonstrator = Demonstrator(robot, clearance=0.07)
    t = torch.linspace(0, 1, 40, dtype=torch.float64)[:, None]
    q_ref = torch.tensor([0.0, 1.0, 0.5], dtype=torch.float64) + t * torch.tensor([1.2, -0.6, 0.3], dtype=torch.float64)
    x_ref = demonstrator.arm.hand(q_ref)                              # (40, 2)
    centers, radii = x_ref[20:21] + 0.05, torch.tensor([0.1], dtype=torch.float64)
    result = demonstrator.demonstrate(q_ref, x_ref, centers, radii, samples=60)
    result.q, result.clearance, result.converged                       # (60, 3), ≈ 0.07, True
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytorch_kinematics as pk
import pytorch_kinematics.transforms as pk_tf
import torch
from pytorch_kinematics.urdf_parser_py.urdf import URDF
from torch import Tensor

__all__ = ["ArmModel", "Demonstrator", "DemonstratorResult", "float64_chain", "sphere_distance", "interpolate",
           "HINGE_WEIGHTS"]

HINGE_WEIGHTS = (1e2, 3e2, 1e3, 3e3, 1e4, 3e4, 1e5)  # 1/m², the continuation of the clearance hinge
LBFGS_TOLERANCE_CHANGE = 1e-14  # LBFGS's stop on a vanishing change of cost or step (a stall)
COST = ("w_acc ∫|q'' - q''_ref|² dt + w_track ∫|x_e - x_ref|² dt + w_hinge ∫ Σ_u max(0, c - clearance_u)² dt "
        "+ w_hinge ∫ |joint-limit excess|² dt")


def _pose(xyz, rpy) -> Tensor:
    """(4, 4) float64 transform of a URDF origin (rpy: fixed-axis roll, pitch, yaw)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.tensor([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                              [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                              [-sp, cp * sr, cp * cr]], dtype=torch.float64)
    T[:3, 3] = torch.tensor([float(a) for a in xyz], dtype=torch.float64)
    return T


def float64_chain(urdf: str) -> pk.Chain:
    """A pytorch-kinematics chain of ``urdf`` with float64 constants: pk's parser rounds joint
    origins to float32 (about 1e-8 m of error), so they and the axes are set again from the same
    parsed URDF in float64 before the chain's tables are built."""
    chain = pk.build_chain_from_urdf(urdf)
    root = chain.find_frame(chain.get_frame_names(exclude_fixed=False)[0]).to(dtype=torch.float64, device="cpu")
    model = URDF.from_xml_string(urdf)
    for link in model.links:
        frame = chain.find_frame(link.name)
        if frame is not None and getattr(link, "origin", None) is not None:
            frame.link.offset = pk_tf.Transform3d(matrix=_pose(link.origin.xyz, link.origin.rpy))
    for joint in model.joints:
        frame = chain.find_frame(joint.child)
        if joint.origin is not None:
            frame.joint.offset = pk_tf.Transform3d(matrix=_pose(joint.origin.xyz, joint.origin.rpy))
        if joint.axis is not None:
            axis = torch.tensor([float(a) for a in joint.axis], dtype=torch.float64)
            frame.joint.axis = axis / axis.norm()
    return pk.Chain(root, dtype=torch.float64)


class ArmModel:
    """Forward kinematics of a robot's hand and body spheres through pytorch-kinematics:
    ``hand(q)`` (..., P) is the origin of ``robot.end_effector_link``, ``body(q)`` (..., U, P)
    the body-sphere centres (link transform applied to the offsets), both on ``robot.task_axes``;
    ``q`` (..., D) follows ``robot.joint_names``."""

    def __init__(self, robot):
        self.chain = float64_chain(robot.urdf)
        names = list(self.chain.get_joint_parameter_names())
        if sorted(names) != sorted(robot.joint_names):
            raise ValueError(f"demonstrator: pytorch-kinematics joints {names} differ from the robot's {robot.joint_names}")
        self.dof = len(names)
        self.perm = torch.tensor([list(robot.joint_names).index(n) for n in names])  # pk joint j is q[..., perm[j]]
        self.axes = torch.tensor(robot.task_axes)
        # the hand (point 0) and the body spheres as columns of a (4F, 1 + U) readout of the frames'
        # [R | t] rows: a point with offset o on frame f reads [o, 1] from rows 4f .. 4f + 3
        frames = [self.chain.frame_to_idx[robot.end_effector_link]] + [self.chain.frame_to_idx[l] for l in robot.body.links]
        offsets = np.concatenate([np.zeros((1, 3)), np.asarray(robot.body.offsets, dtype=np.float64).reshape(-1, 3)])
        self.readout = torch.zeros(4 * len(self.chain.frame_to_idx), len(frames), dtype=torch.float64)
        for k, (f, o) in enumerate(zip(frames, offsets)):
            self.readout[4 * f : 4 * f + 4, k] = torch.tensor([*o, 1.0], dtype=torch.float64)
        self.radii = torch.as_tensor(np.asarray(robot.body.radii), dtype=torch.float64)  # (U,)
        self.lower = robot.lower.to(torch.float64)  # (D,)
        self.upper = robot.upper.to(torch.float64)

    def points(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """Hand (..., P) and body-sphere centres (..., U, P) of ``q`` (..., D), one FK pass."""
        batch = q.shape[:-1]
        T = self.chain.forward_kinematics_tensor(q[..., self.perm].reshape(-1, self.dof))  # (F, B, 4, 4)
        F, B = T.shape[:2]
        rows = T[:, :, :3, :].permute(1, 2, 0, 3).reshape(B, 3, 4 * F)  # (B, 3, 4F)
        x = (rows @ self.readout)[:, self.axes].transpose(1, 2)  # (B, 1 + U, P), one GEMM
        return x[:, 0].reshape(*batch, -1), x[:, 1:].reshape(*batch, x.shape[1] - 1, -1)

    def hand(self, q: Tensor) -> Tensor:
        return self.points(q)[0]

    def clearance(self, q: Tensor, centers: Tensor, radii: Tensor) -> Tensor:
        """(..., U) each body sphere's distance to the nearest obstacle sphere, minus its radius."""
        return sphere_distance(self.points(q)[1], centers, radii).min(-1).values - self.radii


def sphere_distance(points: Tensor, centers: Tensor, radii: Tensor) -> Tensor:
    """Signed distance (..., K) of ``points`` (..., P) to the spheres ``centers`` (K, P), ``radii``
    (K,): ‖p − c‖ − r, negative inside."""
    diff = points[..., None, :] - centers  # (..., K, P)
    return torch.sqrt((diff * diff).sum(-1)) - radii


def interpolate(x: Tensor, samples: int) -> Tensor:
    """``x`` (N, D) on t = linspace(0, 1, N), linearly interpolated to ``samples`` times."""
    N = x.shape[0]
    s = torch.linspace(0.0, N - 1.0, samples, dtype=x.dtype)
    i = s.floor().long().clamp(max=N - 2)
    a = (s - i)[:, None]
    return (1 - a) * x[i] + a * x[i + 1]


@dataclasses.dataclass
class DemonstratorResult:
    """q (S, D): the demonstration; clearance: its least body clearance (m); converged: the last
    stage's LBFGS met ``gradient_tolerance`` and the plan keeps c within ``tolerance`` inside the
    joint limits; stages: the hinge weights run; iterations and gradients: each stage's LBFGS
    iterations and final largest gradient entry; cost: the final unweighted terms."""

    q: Tensor
    clearance: float
    converged: bool
    stages: list[float]
    iterations: list[int]
    gradients: list[float]
    cost: dict[str, float]


class Demonstrator:
    """Minimum-detour-acceleration, hand-tracking, clearance-hinge demonstrations (module text)."""

    def __init__(self, robot, clearance: float = 0.07, acceleration_weight: float = 1e-5,
                 tracking_weight: float = 1.0, hinge_weights=HINGE_WEIGHTS, tolerance: float = 1e-3,
                 gradient_tolerance: float = 1e-5, max_iter: int = 500, history_size: int = 100):
        for what, v in (("clearance", clearance), ("acceleration_weight", acceleration_weight),
                        ("tracking_weight", tracking_weight), ("tolerance", tolerance),
                        ("gradient_tolerance", gradient_tolerance)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"demonstrator: expected a finite {what} > 0, got {v!r}")
        if not hinge_weights or any(not (math.isfinite(w) and w > 0) for w in hinge_weights):
            raise ValueError(f"demonstrator: expected finite positive hinge weights, got {hinge_weights!r}")
        self.arm = ArmModel(robot)
        self.clearance = float(clearance)
        self.acceleration_weight = float(acceleration_weight)
        self.tracking_weight = float(tracking_weight)
        self.hinge_weights = tuple(float(w) for w in hinge_weights)
        self.tolerance = float(tolerance)
        self.gradient_tolerance = float(gradient_tolerance)
        self.max_iter = int(max_iter)
        self.history_size = int(history_size)

    def parameters(self) -> dict:
        """The demonstrator's settings, JSON-able."""
        return {"cost": COST, "optimizer": "torch.optim.LBFGS (strong Wolfe), continuation over hinge_weights",
                "clearance": self.clearance, "acceleration_weight": self.acceleration_weight,
                "tracking_weight": self.tracking_weight, "hinge_weights": list(self.hinge_weights),
                "tolerance": self.tolerance, "gradient_tolerance": self.gradient_tolerance,
                "max_iter": self.max_iter, "history_size": self.history_size}

    def terms(self, q: Tensor, q_ref: Tensor, x_ref: Tensor, centers: Tensor, radii: Tensor) -> dict[str, Tensor]:
        """The unweighted cost terms of q (S, D) for the references q_ref (S, D), x_ref (S, P)."""
        dt = 1.0 / (q.shape[0] - 1)
        e = q - q_ref  # (S, D) the detour
        acc = (e[2:] - 2 * e[1:-1] + e[:-2]) / dt**2  # (S-2, D)
        hand, body = self.arm.points(q)  # (S, P), (S, U, P)
        clear = sphere_distance(body, centers, radii) - self.arm.radii[:, None]  # (S, U, K)
        excess = torch.relu(q - self.arm.upper) + torch.relu(self.arm.lower - q)  # (S, D)
        return {"acceleration": (acc * acc).sum() * dt,
                "tracking": ((hand - x_ref) ** 2).sum() * dt,
                "hinge": ((torch.relu(self.clearance - clear) ** 2).sum() + (excess * excess).sum()) * dt}

    def preconditioner(self, S: int) -> Tensor:
        """(S-2, S-2) M = R⁻ᵀ with R Rᵀ = H, the Hessian of the acceleration term plus the tracking
        term's for a hand that moves 1 m per radian, per joint. LBFGS runs on y with interior
        waypoints z = z_ref + M y, in which the quadratic part of the cost is about ‖y‖²: a fixed
        linear change of variables (without it the acceleration term's conditioning, ~1/dt⁴,
        costs thousands of iterations)."""
        n, dt = S - 2, 1.0 / (S - 1)
        eye = torch.eye(n, dtype=torch.float64)
        ones = torch.ones(n - 1, dtype=torch.float64)
        D2 = -2 * eye + torch.diag(ones, 1) + torch.diag(ones, -1)  # (n, n) second differences of the interior
        H = 2 * self.acceleration_weight / dt**3 * D2.T @ D2 + 2 * self.tracking_weight * dt * eye
        return torch.linalg.solve_triangular(torch.linalg.cholesky(H).T, eye, upper=True)

    def demonstrate(self, q_ref: Tensor, x_ref: Tensor, centers: Tensor, radii: Tensor,
                    samples: int | None = None) -> DemonstratorResult:
        """A demonstration for the joint reference q_ref (N, D) and the hand reference x_ref (N, P)
        among the spheres ``centers`` (K, P), ``radii`` (K,), at ``samples`` times (default N;
        the references are interpolated linearly in time)."""
        q_ref, x_ref = torch.as_tensor(q_ref, dtype=torch.float64), torch.as_tensor(x_ref, dtype=torch.float64)
        centers, radii = torch.as_tensor(centers, dtype=torch.float64), torch.as_tensor(radii, dtype=torch.float64)
        D, P = self.arm.dof, len(self.arm.axes)
        if q_ref.ndim != 2 or q_ref.shape[1] != D or x_ref.shape != (q_ref.shape[0], P) or q_ref.shape[0] < 2:
            raise ValueError(f"demonstrator: expected q_ref (N, {D}) and x_ref (N, {P}), N >= 2, got "
                             f"{tuple(q_ref.shape)} and {tuple(x_ref.shape)}")
        if centers.ndim != 2 or centers.shape[1] != P or radii.shape != centers.shape[:1]:
            raise ValueError(f"demonstrator: expected centers (K, {P}) and radii (K,), got {tuple(centers.shape)} and "
                             f"{tuple(radii.shape)}")
        if not (torch.isfinite(q_ref).all() and torch.isfinite(x_ref).all() and torch.isfinite(centers).all()
                and torch.isfinite(radii).all()):
            raise ValueError("demonstrator: expected finite references and obstacles")
        S = q_ref.shape[0] if samples is None else int(samples)
        if S < 3:
            raise ValueError(f"demonstrator: expected at least 3 samples, got {S}")
        q0, x0 = interpolate(q_ref, S), interpolate(x_ref, S)  # (S, D), (S, P)
        M = self.preconditioner(S)  # (S-2, S-2)
        y = torch.zeros(S - 2, D, dtype=torch.float64, requires_grad=True)
        full = lambda y: torch.cat([q0[:1], q0[1:-1] + M @ y, q0[-1:]])  # (S, D), start and goal fixed
        terms = lambda y: self.terms(full(y), q0, x0, centers, radii)
        stages, iterations, gradients = [], [], []
        for w_hinge in self.hinge_weights:
            weights = {"acceleration": self.acceleration_weight, "tracking": self.tracking_weight, "hinge": w_hinge}
            iterations.append(self._minimise(y, terms, weights))
            gradients.append(float(y.grad.abs().max()))
            stages.append(w_hinge)
            with torch.no_grad():
                q = full(y)
                clear = float(self.arm.clearance(q, centers, radii).min())
                excess = float((torch.relu(q - self.arm.upper) + torch.relu(self.arm.lower - q)).max())
            if clear >= self.clearance - self.tolerance and excess <= self.tolerance:
                break
        with torch.no_grad():
            q = torch.minimum(torch.maximum(full(y), self.arm.lower), self.arm.upper)  # the penalty leaves < tolerance
            clear = float(self.arm.clearance(q, centers, radii).min())
            cost = {k: float(v) for k, v in self.terms(q, q0, x0, centers, radii).items()}
        converged = (clear >= self.clearance - self.tolerance and excess <= self.tolerance
                     and gradients[-1] <= self.gradient_tolerance)
        return DemonstratorResult(q, clear, converged, stages, iterations, gradients, cost)

    def _minimise(self, y: Tensor, terms, weights: dict[str, float]) -> int:
        """LBFGS on ``y`` in place; returns its iterations (``y.grad`` holds the final gradient)."""
        opt = torch.optim.LBFGS([y], lr=1.0, max_iter=self.max_iter, max_eval=2 * self.max_iter,
                                history_size=self.history_size, tolerance_grad=self.gradient_tolerance,
                                tolerance_change=LBFGS_TOLERANCE_CHANGE, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            t = terms(y)
            loss = sum(weights[k] * t[k] for k in t)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"demonstrator: non-finite cost {float(loss)} at hinge weight {weights['hinge']}")
            loss.backward()
            return loss

        opt.step(closure)
        closure()  # the gradient at the final y
        return int(opt.state[y]["n_iter"])
