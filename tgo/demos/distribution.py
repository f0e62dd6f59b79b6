"""Distribution of demonstrated trajectories in task space, conditioned on a context (Sec. III-A).

:class:`TrajectoryDistribution` maps M time-aligned demonstrations ``q (M, N, D)`` through the
robot's forward kinematics to end-effector samples ``x_e (M, N, P)`` and body-sphere samples
``x_u (M, N, U, P)`` and models every time step and every point as a Gaussian (eqs. 1, 2, 11, 14).
:meth:`TrajectoryDistribution.condition` gives the locally weighted, context-conditioned Gaussians
(eqs. 3-9) as a batched :class:`ConditionalDistribution`: means, regularised covariances,
end-effector precisions (for c_demo, eq. 12), the largest variances sigma_u^max / sigma_e^max
(eqs. 16, 29) and the conditional mean joint trajectory (the optimizer's initial trajectory).

Example::

    import torch
    from tgo.robot.robot import Robot
    from tgo.demos.demonstrations import Demonstrations
    from tgo.demos.distribution import TrajectoryDistribution

    robot = Robot.builtin("planar3")
    # trajs: M joint trajectories (T_i, D); targets: (M, S) contexts, e.g. goal positions
    demos = Demonstrations(trajs, contexts=targets).align().resample(64)
    dist = TrajectoryDistribution(robot, demos, bandwidth=0.05, cov_floor=0.01)
    cond = dist.condition(torch.tensor([0.4, 0.2], dtype=torch.float64))  # B = 1
    cond.mean_ee      # (1, 64, P)   conditional mean of the end-effector trajectory
    cond.prec_ee      # (1, 64, P, P) inverse of the floored covariance
    cond.mean_q       # (1, 64, D)   initial joint trajectory
    batch = dist.condition(torch.rand(8, 2, dtype=torch.float64))  # B = 8
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, fields
from typing import Any, Sequence

import torch
from torch import Tensor

from tgo.demos.demonstrations import Demonstrations
from tgo.demos.provenance import RobotSignature, warn_outside_range

__all__ = ["TrajectoryDistribution", "ConditionalDistribution", "FLOOR_METHODS"]

FLOOR_METHODS = ("clip", "add")


def _sym(A: Tensor) -> Tensor:
    return 0.5 * (A + A.transpose(-1, -2))


def _axis_size(attr: str, axis: int, doc: str) -> property:
    """A read-only property: the size of axis ``axis`` of the tensor ``self.<attr>``."""
    return property(lambda self: getattr(self, attr).shape[axis], doc=doc)


def _placement(attr: str) -> tuple[property, property]:
    """Read-only ``dtype`` and ``device`` properties: those of the tensor ``self.<attr>``."""
    return (property(lambda self: getattr(self, attr).dtype, doc=f"The dtype of ``{attr}``."),
            property(lambda self: getattr(self, attr).device, doc=f"The device of ``{attr}``."))


@dataclass
class ConditionalDistribution:
    """Per-time-step Gaussians of the demonstrated trajectory for B contexts (all fields ``(B, ...)``).

    ``cov_*`` are regularised (see :class:`TrajectoryDistribution`), ``cov_*_raw`` are the plain
    conditional covariances of eq. 9. ``var_max_*`` are the largest diagonal elements of the
    regularised covariances (a variance, in m^2: the paper's sigma^max). ``kernel_weights`` are the
    normalised kernel weights (sum to 1 over the M demos). ``context`` is the (B, S) conditioning
    context, or None when unconditioned. ``robot``: the robot it was made for (the planner checks it).
    """

    mean_ee: Tensor  # (B, N, P)
    cov_ee: Tensor  # (B, N, P, P)
    prec_ee: Tensor  # (B, N, P, P)
    mean_body: Tensor  # (B, N, U, P)
    cov_body: Tensor  # (B, N, U, P, P)
    var_max_ee: Tensor  # (B, N)
    var_max_body: Tensor  # (B, N, U)
    mean_q: Tensor  # (B, N, D)
    kernel_weights: Tensor  # (B, M)
    cov_ee_raw: Tensor  # (B, N, P, P)
    cov_body_raw: Tensor  # (B, N, U, P, P)
    context: Tensor | None = None  # (B, S) or None
    robot: RobotSignature | None = None  # None: made by hand, for no robot in particular

    def _tensors(self) -> dict[str, Tensor | None]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "robot"}

    batch_size = _axis_size("mean_ee", 0, "B, the number of contexts.")
    num_steps = _axis_size("mean_ee", 1, "N, the number of time steps.")
    dtype, device = _placement("mean_ee")

    def __len__(self) -> int:
        return self.batch_size

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> "ConditionalDistribution":
        """A copy on ``device`` and/or with floating ``dtype``."""
        return ConditionalDistribution(
            **{k: None if v is None else v.to(device=device, dtype=dtype) for k, v in self._tensors().items()}, robot=self.robot
        )

    def index(self, i: int | slice) -> "ConditionalDistribution":
        """Batch element ``i`` as a B = 1 distribution (a slice keeps its length)."""
        B = self.batch_size
        if isinstance(i, slice):
            sel = i
        else:
            try:
                i = operator.index(i)  # int, numpy integer, 0-d integer tensor
            except TypeError:
                raise ValueError(f"conditional distribution: expected an int or slice index, got {type(i).__name__}") from None
            if not -B <= i < B:
                raise ValueError(f"conditional distribution: expected an index in [0, {B}), got {i}")
            i %= B
            sel = slice(i, i + 1)
        out = ConditionalDistribution(**{k: None if v is None else v[sel] for k, v in self._tensors().items()}, robot=self.robot)
        if out.batch_size == 0:
            raise ValueError(f"conditional distribution: slice {i} of a batch of {B} is empty")
        return out

    def __getitem__(self, i: int | slice) -> "ConditionalDistribution":
        return self.index(i)

    @classmethod
    def cat(cls, items: Sequence["ConditionalDistribution"]) -> "ConditionalDistribution":
        """Concatenate along B; all items need equal N, P, U, D, M (and all or none with a context)."""
        items = list(items)
        if not items:
            raise ValueError("conditional distribution: cat expected at least one item, got none")
        ref = items[0]._tensors()
        out = {"robot": RobotSignature.common([it.robot for it in items], "conditional distribution: cat")}
        for k, v in ref.items():
            vals = [it._tensors()[k] for it in items]
            if v is None or any(x is None for x in vals):
                if any(x is not None for x in vals):
                    raise ValueError(f"conditional distribution: cat expected '{k}' in all items or in none")
                out[k] = None
                continue
            for j, x in enumerate(vals):
                if x.shape[1:] != v.shape[1:]:
                    raise ValueError(
                        f"conditional distribution: cat expected '{k}' of shape (B, {', '.join(map(str, v.shape[1:]))}), "
                        f"got {tuple(x.shape)} in item {j}"
                    )
            out[k] = torch.cat(vals, 0)
        return cls(**out)


class TrajectoryDistribution:
    """Task-space distribution of M demonstrated trajectories, conditioned by locally weighted estimation.

    Args:
        robot: an object with ``dof`` (D), ``task_dim`` (P), ``num_body_spheres`` (U), ``name``,
            ``end_effector(q (..., D)) -> (x (..., P), J)`` and ``body_spheres(q) -> (x (..., U, P), J)``.
        demos: equal-length demonstrations, a :class:`~tgo.demos.demonstrations.Demonstrations` (already aligned
            and resampled) or a tensor ``(M, N, D)``. A tensor's dtype and device are used
            throughout; a Demonstrations gives float64 on the CPU unless ``dtype``/``device`` say otherwise.
        contexts: optional ``(M, S)`` contexts; taken from ``demos`` when it is a Demonstrations
            with contexts (giving both is an error).
        bandwidth: h > 0 of the kernel w_i = exp(-||s_i - s||^2 / h) (eq. 3). The weights are
            evaluated as softmax(-||s_i - s||^2 / h) over the demos, i.e. already normalised by
            sum(w), so contexts far from every demo stay finite (they select the nearest demos).
        cov_floor: a standard deviation in metres (default 1 cm) that keeps each P x P covariance
            positive definite with few demonstrations. ``floor_method="clip"`` clamps the
            eigenvalues of every P x P covariance from below at ``cov_floor**2`` (matrices whose
            eigenvalues are all >= cov_floor**2 are returned unchanged); ``"add"`` adds
            ``cov_floor**2 * I`` to every covariance.
        floor_method: ``"clip"`` or ``"add"``.
        context_ridge: Tikhonov term for the weighted context covariance before it is inverted
            in eq. 9: ``Sigma_s + context_ridge * c * I`` with ``c = trace(Sigma_s_bar) / S``, where
            Sigma_s_bar is the equal-weight covariance of the demos' contexts (c = 1 if that is
            zero). The ridge is thus relative to the spread of the demonstrated contexts, but the
            same for every test context (so it still acts when the kernel puts all weight on one
            demo and the weighted Sigma_s vanishes). 0 disables it (a singular Sigma_s then falls
            back to the pseudo-inverse).
        dtype, device: optional conversion of everything (demos, contexts, results).

    Conditioning (``condition``) uses, per time step t and per point (end effector and each body
    point), the weighted moments of eqs. 5-8 (normalised by sum(w)) and the Gaussian conditional of
    eq. 9. Without a context (or without demo contexts) every demo has weight 1/M and no
    conditioning is done: the result is the plain sample mean and the biased (1/M) covariance.
    """

    def __init__(
        self,
        robot: Any,
        demos: Demonstrations | Tensor,
        contexts: Tensor | None = None,
        bandwidth: float = 1.0,
        cov_floor: float = 0.01,
        floor_method: str = "clip",
        context_ridge: float = 1e-6,
        *,
        dtype: torch.dtype | None = None,
        device: torch.device | str | None = None,
    ):
        for attr in ("dof", "task_dim", "num_body_spheres", "end_effector", "sphere_centers"):
            if not hasattr(robot, attr):
                raise ValueError(f"trajectory distribution: expected a robot with '{attr}', got {type(robot).__name__}")
        self.robot = robot
        name = getattr(robot, "name", "robot")
        D, P, U = int(robot.dof), int(robot.task_dim), int(robot.num_body_spheres)

        # ---- options
        if not isinstance(floor_method, str) or floor_method not in FLOOR_METHODS:
            raise ValueError(f"trajectory distribution: expected floor_method in {FLOOR_METHODS}, got {floor_method!r}")
        for what, v, strict in (("bandwidth", bandwidth, True), ("cov_floor", cov_floor, True),
                                ("context_ridge", context_ridge, False)):
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v > 0 or (not strict and v == 0))
            if not ok:
                bound = "> 0" if strict else ">= 0"
                raise ValueError(f"trajectory distribution: expected a finite {what} {bound}, got {v!r}")
        self.bandwidth = float(bandwidth)
        self.cov_floor = float(cov_floor)
        self.floor_method = floor_method
        self.context_ridge = float(context_ridge)

        # ---- demonstrations
        if isinstance(demos, Demonstrations):
            demos.check_dof(D, robot=name)
            if demos.contexts is not None:
                if contexts is not None:
                    raise ValueError(
                        "trajectory distribution: contexts given both in the Demonstrations and as an argument; pass one"
                    )
                contexts = demos.contexts_as_tensor()
            q = demos.as_tensor(dtype=dtype or torch.float64, device=device)  # (M, N, D)
        else:
            q = torch.as_tensor(demos)
            if not q.is_floating_point():
                q = q.to(torch.float64)
            q = q.to(device=device, dtype=dtype)
            if q.ndim != 3:
                raise ValueError(f"trajectory distribution: demos: expected (M, N, D) with D={D}, got {tuple(q.shape)}")
            if q.shape[2] != D:
                raise ValueError(f"trajectory distribution: demos: expected D={D} joints for robot '{name}', got {q.shape[2]}")
        M, N, _ = q.shape
        if M < 2 or N < 1:
            raise ValueError(f"trajectory distribution: demos: expected (M, N, D) with M >= 2, N >= 1, got {tuple(q.shape)}")
        if not torch.isfinite(q).all():
            raise ValueError("trajectory distribution: demos: expected finite joint values, got NaN or inf")
        self.q = q  # (M, N, D)

        # ---- contexts
        if contexts is not None:
            c = torch.as_tensor(contexts).to(device=q.device, dtype=q.dtype)
            if c.ndim != 2 or c.shape[0] != M or c.shape[1] < 1:
                raise ValueError(f"trajectory distribution: contexts: expected (M, S) with M={M}, got {tuple(c.shape)}")
            if not torch.isfinite(c).all():
                raise ValueError("trajectory distribution: contexts: expected finite values, got NaN or inf")
            self.contexts: Tensor | None = c  # (M, S)
            S = c.shape[1]
            dc = c - c.mean(0)  # (M, S)
            scale = float((dc * dc).sum() / (M * S))  # trace(Sigma_s_bar) / S
            self.ridge_scale = scale if scale > 0 else 1.0
        else:
            self.contexts = None
            self.ridge_scale = 1.0

        # ---- task-space samples: one batched FK call for all M*N configurations
        qf = q.reshape(M * N, D)  # (M*N, D)
        x_ee, _ = robot.end_effector(qf)
        x_body, _ = robot.sphere_centers(qf)
        if tuple(x_ee.shape) != (M * N, P):
            raise ValueError(f"trajectory distribution: robot.end_effector: expected (M*N, P)=({M * N}, {P}), got {tuple(x_ee.shape)}")
        if tuple(x_body.shape) != (M * N, U, P):
            raise ValueError(
                f"trajectory distribution: robot.body_spheres: expected (M*N, U, P)=({M * N}, {U}, {P}), got {tuple(x_body.shape)}"
            )
        self.x_ee = x_ee.reshape(M, N, P).to(q)  # (M, N, P)
        self.x_body = x_body.reshape(M, N, U, P).to(q)  # (M, N, U, P)

    # ------------------------------------------------------------------ properties
    num_demos = _axis_size("q", 0, "M, the number of demonstrations.")
    num_steps = _axis_size("q", 1, "N, the number of time steps.")
    dof = _axis_size("q", 2, "D, the number of joints.")
    task_dim = _axis_size("x_ee", 2, "P, the task-space dimension.")
    num_body_spheres = _axis_size("x_body", 2, "U, the number of body spheres.")
    dtype, device = _placement("q")

    @property
    def has_contexts(self) -> bool:
        return self.contexts is not None

    @property
    def context_dim(self) -> int | None:
        return None if self.contexts is None else self.contexts.shape[1]

    def __repr__(self) -> str:
        return (
            f"TrajectoryDistribution(M={self.num_demos}, N={self.num_steps}, D={self.dof}, P={self.task_dim}, "
            f"U={self.num_body_spheres}, S={self.context_dim}, h={self.bandwidth}, cov_floor={self.cov_floor}, "
            f"floor_method='{self.floor_method}')"
        )

    # ------------------------------------------------------------------ conditioning
    def _context(self, context: Any) -> Tensor:
        if self.contexts is None:
            raise ValueError("condition: the demonstrations have no contexts, so expected context=None, got a context")
        S = self.contexts.shape[1]
        s = torch.as_tensor(context).to(device=self.device, dtype=self.dtype)
        if s.ndim == 1:
            s = s[None]
        if s.ndim != 2 or s.shape[1] != S or s.shape[0] < 1:
            raise ValueError(f"condition: expected context (S,) or (B, S) with S={S}, got {tuple(torch.as_tensor(context).shape)}")
        if not torch.isfinite(s).all():
            raise ValueError("condition: expected a finite context, got NaN or inf")
        return s  # (B, S)

    def kernel_weights(self, context: Any = None) -> Tensor:
        """Normalised locality weights (B, M): softmax(-||s_i - s||^2 / h) (eq. 3 divided by sum w);
        uniform 1/M (B = 1) for ``context=None``."""
        if context is None:
            return torch.full((1, self.num_demos), 1.0 / self.num_demos, dtype=self.dtype, device=self.device)
        s = self._context(context)  # (B, S)
        d2 = ((self.contexts[None] - s[:, None]) ** 2).sum(-1)  # (B, M)
        return torch.softmax(-d2 / self.bandwidth, dim=-1)  # (B, M)

    def condition(self, context: Any = None) -> ConditionalDistribution:
        """Conditional Gaussians for ``context`` (B, S) or (S,) (B = 1), or the unconditioned ones for None."""
        w = self.kernel_weights(context)  # (B, M)
        conditioned = context is not None
        X_ee = self.x_ee[:, :, None, :]  # (M, N, 1, P)
        X_body = self.x_body  # (M, N, U, P)
        X_q = self.q[:, :, None, :]  # (M, N, 1, D)

        # weighted means (eq. 5) and centred samples
        def centred(X: Tensor) -> tuple[Tensor, Tensor]:
            mu = torch.einsum("bm,mngp->bngp", w, X)  # (B, N, G, P)
            return mu, X[None] - mu[:, None]  # (B, M, N, G, P)

        mu_ee, dX_ee = centred(X_ee)
        mu_body, dX_body = centred(X_body)
        mu_q, dX_q = centred(X_q)

        def cov(dX: Tensor) -> Tensor:  # eq. 6
            return _sym(torch.einsum("bm,bmngp,bmngr->bngpr", w, dX, dX))  # (B, N, G, P, P)

        cov_ee, cov_body = cov(dX_ee), cov(dX_body)

        if conditioned:
            s = self._context(context)  # (B, S)
            warn_outside_range(self.contexts, s)  # eq. 9 below extrapolates there
            S = s.shape[1]
            mu_s = w @ self.contexts  # (B, S), eq. 5
            dS = self.contexts[None] - mu_s[:, None]  # (B, M, S)
            cov_s = _sym(torch.einsum("bm,bms,bmr->bsr", w, dS, dS))  # (B, S, S), eq. 7
            eye = torch.eye(S, dtype=self.dtype, device=self.device)
            cov_s = cov_s + (self.context_ridge * self.ridge_scale) * eye
            L, info = torch.linalg.cholesky_ex(cov_s)
            if bool((info != 0).any()):
                prec_s = torch.linalg.pinv(cov_s, hermitian=True)  # (B, S, S)
            else:
                prec_s = _sym(torch.cholesky_inverse(L))  # (B, S, S)
            ds = s - mu_s  # (B, S)

            def cond(mu: Tensor, dX: Tensor, C: Tensor | None) -> tuple[Tensor, Tensor | None]:  # eqs. 8, 9
                C_xs = torch.einsum("bm,bmngp,bms->bngps", w, dX, dS)  # (B, N, G, P, S)
                A = torch.einsum("bngps,bsr->bngpr", C_xs, prec_s)  # (B, N, G, P, S) = Sigma_xs Sigma_s^-1
                mean = mu + torch.einsum("bngps,bs->bngp", A, ds)  # (B, N, G, P)
                if C is None:
                    return mean, None
                return mean, _sym(C - torch.einsum("bngps,bngrs->bngpr", A, C_xs))  # (B, N, G, P, P)

            mu_ee, cov_ee = cond(mu_ee, dX_ee, cov_ee)
            mu_body, cov_body = cond(mu_body, dX_body, cov_body)
            mu_q, _ = cond(mu_q, dX_q, None)
            s_out = s
        else:
            s_out = None

        cov_ee_raw = cov_ee[:, :, 0]  # (B, N, P, P)
        cov_body_raw = cov_body  # (B, N, U, P, P)
        cov_ee_reg = self.regularize(cov_ee_raw)
        cov_body_reg = self.regularize(cov_body_raw)
        L_ee = torch.linalg.cholesky(cov_ee_reg)  # (B, N, P, P)
        prec_ee = _sym(torch.cholesky_inverse(L_ee))  # (B, N, P, P)
        return ConditionalDistribution(
            mean_ee=mu_ee[:, :, 0],  # (B, N, P)
            cov_ee=cov_ee_reg,
            prec_ee=prec_ee,
            mean_body=mu_body,  # (B, N, U, P)
            cov_body=cov_body_reg,
            var_max_ee=torch.diagonal(cov_ee_reg, dim1=-2, dim2=-1).amax(-1),  # (B, N)
            var_max_body=torch.diagonal(cov_body_reg, dim1=-2, dim2=-1).amax(-1),  # (B, N, U)
            mean_q=mu_q[:, :, 0],  # (B, N, D)
            kernel_weights=w,
            cov_ee_raw=cov_ee_raw,
            cov_body_raw=cov_body_raw,
            context=s_out, robot=RobotSignature.of(self.robot),
        )

    def regularize(self, cov: Tensor) -> Tensor:
        """Apply the covariance floor to symmetric matrices (..., P, P) (see the class docstring)."""
        floor2 = self.cov_floor**2
        if self.floor_method == "add":
            return cov + floor2 * torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device)
        evals, evecs = torch.linalg.eigh(cov)  # (..., P), (..., P, P)
        need = evals.amin(-1) < floor2  # (...,)
        clipped = _sym((evecs * evals.clamp_min(floor2)[..., None, :]) @ evecs.transpose(-1, -2))
        return torch.where(need[..., None, None], clipped, cov)
