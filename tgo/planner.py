"""The covariant trajectory optimizer (paper Sec. III-C) and its CHOMP baseline.

The update is eq. 30, τ ← τ − η M⁻¹ ∇C, with the metric M = KᵀWK (eq. 28, W from eq. 29)
for tgo and M = KᵀK for CHOMP. M is banded (tridiagonal) and is factored once per problem
with a batched banded Cholesky; every iteration reuses the factor.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(60)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    scene = tgo.Scene.spheres(torch.tensor([[0.9, 0.6]]), torch.tensor([0.1]))
    result = tgo.Planner(robot, tgo.PlannerConfig(method="tgo")).plan(guide.mean_q, scene, guide)
    result.trajectory, result.collision_free, result.cost
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Sequence

import torch
from torch import Tensor

from .banded import BandedCholesky
from .costs import (
    CostTerm,
    DemonstrationCost,
    ManipulabilityCost,
    ObstacleCost,
    SmoothnessCost,
    TrajectoryKinematics,
    _zero_ends,
)
from .robot import Robot
from .scene import Scene
from .trajectory import time_step, upsample

__all__ = [
    "Method",
    "GradientSource",
    "SigmaStat",
    "Weights",
    "PlannerConfig",
    "PlanResult",
    "Planner",
    "metric_weights",
    "collision_check",
    "TERM_NAMES",
]

TERM_NAMES = ("smooth", "obs", "demo", "man")


class _Choice(str, enum.Enum):
    @classmethod
    def resolve(cls, value):
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise ValueError(f"{cls.__name__}: unknown value '{value}', expected one of {[m.value for m in cls]}") from None


class Method(_Choice):
    TGO = "tgo"  # the paper's method: M = KᵀWK, demonstration term, variance-scaled margins
    CHOMP = "chomp"  # baseline: M = KᵀK, no demonstration or manipulability term, constant margin


class GradientSource(_Choice):
    ANALYTIC = "analytic"  # functional gradients (eqs. 13, 17, 23, 25)
    EXACT = "exact"  # analytic gradients of the discretized costs (eq. 17 replaced by its stencil adjoint)
    AUTOGRAD = "autograd"  # autograd of the discretized costs (manipulability still projected)


class SigmaStat(_Choice):
    """How σ^max(t) of eqs. 16 and 29 is read from a covariance Σ(t)."""

    STD = "std"  # sqrt of the largest diagonal element: a length, so ε·σ is a margin in metres
    VARIANCE = "variance"  # the largest diagonal element itself (m²), the literal reading of the paper


@dataclasses.dataclass
class Weights:
    """θ = [λ_smooth, λ_obs, λ_demo, λ_man] of eq. 10. The defaults are the planar experiments'
    (costs are integrals over t in [0, 1], lengths in metres)."""

    smooth: float = 1.0
    obs: float = 1000.0
    demo: float = 0.01
    man: float = 0.0

    def as_tensor(self, like: Tensor) -> Tensor:
        return like.new_tensor([self.smooth, self.obs, self.demo, self.man])

    @classmethod
    def from_sequence(cls, values: Sequence[float]) -> "Weights":
        values = list(values)
        if len(values) != 4:
            raise ValueError(f"weights: expected 4 values [smooth, obs, demo, man], got {len(values)}")
        return cls(*map(float, values))


@dataclasses.dataclass
class PlannerConfig:
    """Settings of one planner. Lengths in metres, time normalized to [0, 1].

    sigma: how σ^max is read from the covariances in eqs. 16 and 29 (:class:`SigmaStat`);
    margin_scale: ε of eq. 16 (tgo); min_margin: floor of every tgo margin (m);
    chomp_margin: CHOMP's constant margin (m); k_w1, k_w2: eq. 29; metric_normalize divides
    σ_e^max(t) by its maximum over the trajectory before eq. 29, and metric_floor bounds
    W/k_w1 from below, so W never underflows; step_size: initial η of eq. 30, adapted per
    problem by a backtracking (Armijo) line search along the covariant direction;
    subsamples: obstacle-cost samples per segment; check_resolution: samples per segment of
    the dense collision check; limit_iterations: covariant joint-limit corrections per step;
    trials_per_round: step sizes of the line search evaluated together in one batched call
    (η, η·backtrack, ...); the first one that passes the Armijo test is taken, exactly as the
    one-at-a-time search would, so only the speed changes (2 suits small batches, where a call
    costs about the same for one row or two; 1 suits large batches)."""

    method: str = "tgo"
    weights: Weights = dataclasses.field(default_factory=Weights)
    margin_scale: float = 1.0
    sigma: str = "std"
    min_margin: float = 0.03
    chomp_margin: float = 0.05
    k_w1: float = 1.0
    k_w2: float = 3.0
    metric_normalize: bool = True
    metric_floor: float = 0.01
    iterations: int = 200
    step_size: float = 1.0
    max_step_size: float = 1.0
    step_growth: float = 2.0
    backtrack: float = 0.5
    max_backtracks: int = 12
    armijo: float = 1e-4
    tolerance: float = 1e-6
    subsamples: int = 4
    check_resolution: int = 10
    gradient: str = "analytic"
    limit_iterations: int = 10
    trials_per_round: int = 1

    def __post_init__(self):
        self.method = Method.resolve(self.method)
        self.sigma = SigmaStat.resolve(self.sigma)
        self.gradient = GradientSource.resolve(self.gradient)
        if isinstance(self.weights, (list, tuple)):
            self.weights = Weights.from_sequence(self.weights)
        elif isinstance(self.weights, dict):
            self.weights = Weights(**self.weights)
        positive = ("min_margin", "chomp_margin", "k_w1", "step_size", "max_step_size")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"planner config: expected {name} > 0, got {getattr(self, name)}")
        for name in ("margin_scale", "k_w2", "tolerance", "armijo"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"planner config: expected {name} >= 0, got {getattr(self, name)}")
        if not 0 < self.metric_floor <= 1:
            raise ValueError(f"planner config: expected 0 < metric_floor <= 1, got {self.metric_floor}")
        if not 0 < self.backtrack < 1:
            raise ValueError(f"planner config: expected 0 < backtrack < 1, got {self.backtrack}")
        for name in ("iterations", "subsamples", "check_resolution", "max_backtracks", "trials_per_round"):
            if int(getattr(self, name)) < (0 if name == "iterations" else 1):
                raise ValueError(f"planner config: expected {name} >= 1, got {getattr(self, name)}")


@dataclasses.dataclass
class PlanResult:
    """Batched planner output. Histories are (B, T+1) with T = max iterations used; a problem
    that stopped earlier repeats its last value."""

    trajectory: Tensor  # (B, N, D)
    initial: Tensor  # (B, N, D)
    cost: Tensor  # (B, T+1) weighted total
    costs: dict[str, Tensor]  # term name -> (B, T+1), unweighted
    iterations: Tensor  # (B,) iterations used
    converged: Tensor  # (B,) stopped before the iteration budget
    collision_free: Tensor  # (B,) by the dense check
    min_clearance: Tensor  # (B,) metres, dense check (negative = penetration)
    within_limits: Tensor  # (B,)
    method: str = "tgo"
    history: Tensor | None = None  # (B, T+1, N, D) trajectories per iteration, if recorded
    # (B,) a trial step met a NaN or inf cost and was backed off: ``trajectory`` is then the
    # best finite one the optimizer reached (never NaN), not necessarily a converged one
    backed_off: Tensor | None = None

    def __getitem__(self, b: int) -> "PlanResult":
        pick = lambda t: None if t is None else t[b : b + 1]
        return PlanResult(
            pick(self.trajectory), pick(self.initial), pick(self.cost), {k: pick(v) for k, v in self.costs.items()},
            pick(self.iterations), pick(self.converged), pick(self.collision_free), pick(self.min_clearance),
            pick(self.within_limits), self.method, pick(self.history), pick(self.backed_off),
        )


def metric_weights(sigma_ee: Tensor, k_w1: float, k_w2: float, normalize: bool = True, floor: float = 0.01) -> Tensor:
    """Eq. 29, W_tt = k_w1·exp(−k_w2·σ_e^max(t)), per waypoint (B, N), from σ_e^max (B, N).

    With ``normalize`` σ is divided by its maximum over the trajectory, so k_w2 is unit-free
    and W spans [k_w1·e^(−k_w2), k_w1]; W is floored at k_w1·floor either way so the metric
    never turns singular."""
    s = sigma_ee
    if normalize:
        s = s / s.amax(dim=1, keepdim=True).clamp_min(1e-300)
    return (k_w1 * torch.exp(-k_w2 * s)).clamp_min(k_w1 * floor)


def metric_band(w_point: Tensor, num_waypoints: int) -> Tensor:
    """Band storage (B, 2, N-2) of M = KᵀWK/dt over the interior waypoints; the segment
    weights are the means of the per-waypoint W (B, N) at the segment's two ends."""
    dt = time_step(num_waypoints)
    w = 0.5 * (w_point[:, 1:] + w_point[:, :-1])  # (B, N-1) one weight per difference row of K
    band = w.new_zeros(w.shape[0], 2, num_waypoints - 2)
    band[:, 0] = (w[:, :-1] + w[:, 1:]) / dt
    band[:, 1, 1:] = -w[:, 1:-1] / dt
    return band


CHECK_CONFIGURATIONS = 1 << 15  # configurations per chunk of the dense collision check


def collision_check(robot: Robot, scene: Scene, traj: Tensor, resolution: int = 10) -> tuple[Tensor, Tensor]:
    """Dense check: body spheres at ``resolution`` samples per segment of the joint-space
    linear interpolation. Returns (collision_free (B,), min_clearance (B,) in metres)."""
    B, N = traj.shape[:2]
    per_problem = (N - 1) * resolution + 1
    step = max(1, CHECK_CONFIGURATIONS // per_problem)  # problems per chunk: bounds peak memory
    out = []
    with torch.no_grad():
        for i in range(0, B, step):  # a loop over chunks of problems, not over waypoints
            fine = upsample(traj[i : i + step], resolution)
            x = robot.kinematics(fine, validate=False).positions[:, :, 1:]  # (b, Nf, U, P)
            d, _ = (scene if scene.batch_size == 1 else scene.take(torch.arange(i, min(i + step, B), device=_scene_device(scene, traj)))).signed_distance(x)
            out.append((d - robot.radii(x)).flatten(1).amin(1))
    clearance = torch.cat(out)
    return clearance > 0, clearance


def _scene_device(scene: Scene, like: Tensor):
    for params in scene.primitives.values():
        return params["valid"].device
    return like.device


@dataclasses.dataclass
class Problem:
    """The per-problem data of a batch: cost terms, metric factor and weights (B, 4)."""

    terms: list
    chol: BandedCholesky
    weights: Tensor

    def take(self, idx: Tensor) -> "Problem":
        """The problems ``idx``: distinct and ascending, so that all of them means all of them
        in order (use :meth:`rows` for indices that repeat)."""
        if idx.numel() == self.weights.shape[0]:
            return self
        return self.rows(idx)

    def rows(self, idx: Tensor) -> "Problem":
        """The problems ``idx`` in that order, repeats allowed."""
        return Problem([t.take(idx) if t is not None else None for t in self.terms], self.chol.take(idx), self.weights[idx])


class Planner:
    """tgo or CHOMP, by ``config.method``, on one robot. :meth:`plan` takes a batch."""

    def __init__(self, robot: Robot, config: PlannerConfig | None = None):
        self.robot = robot
        self.config = config or PlannerConfig()

    # ------------------------------------------------------------------ problem set-up
    def _check_inputs(self, init: Tensor, guide) -> None:
        r = self.robot
        if not isinstance(init, Tensor) or init.ndim != 3 or init.shape[-1] != r.dof:
            shape = tuple(init.shape) if isinstance(init, Tensor) else type(init).__name__
            raise ValueError(f"initial trajectory: expected (B, N, {r.dof}) for robot '{r.name}', got {shape}")
        if init.shape[1] < 3:
            raise ValueError(f"initial trajectory: expected N >= 3 waypoints, got {init.shape[1]}")
        if not torch.isfinite(init).all():
            raise ValueError("initial trajectory: expected finite values, got NaN or inf")
        for name, q in (("start", init[:, 0]), ("goal", init[:, -1])):
            ok = r.within_limits(q, tol=1e-9)
            if not ok.all():
                b = int((~ok).nonzero()[0])
                lo, hi = r.limits(q)
                raise ValueError(
                    f"{name}: expected joint values within limits [{lo.tolist()}, {hi.tolist()}], "
                    f"got {q[b].tolist()} (problem {b})"
                )
        if guide is not None and guide.mean_ee.shape[1] != init.shape[1]:
            raise ValueError(
                f"guide: expected a distribution over {init.shape[1]} waypoints, got {guide.mean_ee.shape[1]}; "
                "resample the demonstrations to the trajectory's length"
            )

    def _margins(self, guide, like: Tensor) -> Tensor | float:
        cfg = self.config
        if cfg.method is Method.CHOMP or guide is None:
            return cfg.chomp_margin if cfg.method is Method.CHOMP else cfg.min_margin
        sigma = self._sigma(guide.var_max_body.to(like))  # (B, N, U)
        return (cfg.margin_scale * sigma).clamp_min(cfg.min_margin)

    def _sigma(self, var_max: Tensor) -> Tensor:
        return var_max if self.config.sigma is SigmaStat.VARIANCE else var_max.clamp_min(0).sqrt()

    def _weights(self, weights, B: int, like: Tensor) -> Tensor:
        if weights is None:
            weights = self.config.weights
        if isinstance(weights, Weights):
            w = weights.as_tensor(like)[None].expand(B, 4)
        else:
            w = torch.as_tensor(weights, dtype=like.dtype, device=like.device)
            if w.ndim == 1:
                w = w[None]
            if w.shape[-1] != 4 or w.shape[0] not in (1, B):
                raise ValueError(f"weights: expected (4,) or ({B}, 4) [smooth, obs, demo, man], got {tuple(w.shape)}")
            w = w.expand(B, 4)
        if not torch.isfinite(w).all() or (w < 0).any():
            raise ValueError(f"weights: expected finite non-negative values, got {w.tolist()}")
        if self.config.method is Method.CHOMP:
            w = w * w.new_tensor([1.0, 1.0, 0.0, 0.0])
        return w

    def build_terms(self, scene: Scene, guide, like: Tensor, weights: Tensor | None = None) -> list[CostTerm | None]:
        """The four cost terms in :data:`TERM_NAMES` order (None where a term does not apply, or
        where ``weights`` (B, 4) is zero for every problem)."""
        r, cfg = self.robot, self.config
        demo = None
        if guide is not None and cfg.method is Method.TGO:
            demo = DemonstrationCost(r, guide.mean_ee.to(like), guide.prec_ee.to(like), cfg.subsamples)
        obs = ObstacleCost(r, scene.to(device=like.device, dtype=like.dtype), self._margins(guide, like), cfg.subsamples,
                           gradient="exact" if cfg.gradient is GradientSource.EXACT else "functional")
        man_grad = "autograd" if cfg.gradient is GradientSource.AUTOGRAD else "analytic"
        man = ManipulabilityCost(r, man_grad) if cfg.method is Method.TGO else None
        terms = [SmoothnessCost(), obs, demo, man]
        if weights is not None:
            used = (weights > 0).any(0).tolist()
            terms = [t if u else None for t, u in zip(terms, used)]
        return terms

    def metric(self, guide, B: int, N: int, like: Tensor) -> BandedCholesky:
        """Factor of M over the interior waypoints: KᵀWK/dt (tgo) or KᵀK/dt (CHOMP)."""
        cfg = self.config
        if cfg.method is Method.TGO and guide is not None:
            w = metric_weights(self._sigma(guide.var_max_ee.to(like)), cfg.k_w1, cfg.k_w2, cfg.metric_normalize, cfg.metric_floor)
            w = w.expand(B, N)
        else:
            w = like.new_ones(B, N)
        return BandedCholesky(metric_band(w, N))

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, traj: Tensor, terms, weights: Tensor, grad: bool = True):
        """Weighted total (B,), unweighted terms (B, 4) and the gradient (B, N, D) (rows 0 and
        N-1 zero) of the cost at ``traj``, from one FK pass."""
        use_autograd = grad and self.config.gradient is GradientSource.AUTOGRAD
        active = [(i, t) for i, t in enumerate(terms) if t is not None]
        need_kin = any(t.needs_kinematics and not isinstance(t, ManipulabilityCost) for _, t in active)
        with torch.enable_grad() if use_autograd else torch.no_grad():
            q = traj.detach().requires_grad_(use_autograd)
            tk = TrajectoryKinematics.compute(self.robot if need_kin else None, q, self.config.subsamples)
            values = traj.new_zeros(traj.shape[0], 4)
            point_terms = []  # (λ (B,), task-space point gradients) of the terms that have them
            jg = torch.zeros_like(traj)
            autograd_total = 0.0
            for i, term in active:
                lam = weights[:, i]
                exact_grad = grad and not use_autograd
                if isinstance(term, ManipulabilityCost):
                    c, _, g = term.evaluate(tk, grad=grad)
                    if grad:
                        jg = jg + lam[:, None, None] * g
                else:
                    c, p, g = term.evaluate(tk, grad=exact_grad)
                    if use_autograd:
                        autograd_total = autograd_total + (lam * c).sum()
                    if p is not None:
                        point_terms.append((lam, p))
                    if g is not None:
                        jg = jg + lam[:, None, None] * g
                values[:, i] = c.detach()
            if use_autograd and torch.is_tensor(autograd_total):
                (ga,) = torch.autograd.grad(autograd_total, q)
                jg = jg + ga
        total = (values * weights).sum(1)
        if not grad:
            return total, values, None
        if len(point_terms) == 1:  # Jᵀ(λp) = λ·Jᵀp: the weight goes on the (B, N, D) result
            lam, p = point_terms[0]
            jg = jg + lam[:, None, None] * tk.joint_gradient(p)
        elif point_terms:
            jg = jg + tk.joint_gradient(sum(lam[:, None, None, None] * p for lam, p in point_terms))
        return total, values, _zero_ends(jg)

    def _project_limits(self, traj: Tensor, chol: BandedCholesky) -> Tensor:
        """CHOMP's covariant joint-limit correction: for every joint column, the violation
        vector v is smoothed through M⁻¹ and scaled to undo the largest violation exactly;
        repeated ``limit_iterations`` times, then a final clamp removes round-off residue."""
        lo, hi = self.robot.limits(traj)
        traj = traj.clone()
        inner = traj[:, 1:-1]
        for _ in range(self.config.limit_iterations):
            v = torch.maximum(torch.minimum(inner, hi), lo) - inner  # (B, n, D)
            if not bool(v.any()):
                break
            vt = chol.solve(v)
            k = v.abs().argmax(1, keepdim=True)  # (B, 1, D)
            vk = torch.gather(v, 1, k)
            vtk = torch.gather(vt, 1, k)
            scale = torch.where(vtk.abs() > 0, vk / torch.where(vtk == 0, torch.ones_like(vtk), vtk), torch.zeros_like(vk))
            inner = inner + scale.clamp_min(0) * vt
        traj[:, 1:-1] = torch.maximum(torch.minimum(inner, hi), lo)
        return traj

    # ------------------------------------------------------------------ the optimizer
    def _iterate(self, problem: "Problem", traj, C, vals, g, eta):
        """One covariant step with a backtracking line search for a batch of problems.
        Returns the new (traj, C, vals, g), which problems stepped, which are done, the
        accepted (or last tried) step sizes, and which problems met a non-finite trial cost
        (those trials are rejected like any other failed Armijo test: the step is halved).

        Each round evaluates ``trials_per_round`` consecutive step sizes of every problem still
        searching in one call; a problem takes the first (largest) that passes, and the trials
        after it count as never tried (they neither flag ``nonfinite`` nor change anything)."""
        cfg = self.config
        d = problem.chol.solve(g[:, 1:-1])  # (b, n, D)
        slope = (g[:, 1:-1] * d).sum((1, 2))  # (b,) ≥ 0 since M is SPD
        pending = torch.ones_like(C, dtype=torch.bool)
        nonfinite = torch.zeros_like(pending)
        new = [traj, C, vals, g]
        trial = eta.clone()
        tried = 0
        while tried < cfg.max_backtracks:
            L = min(cfg.trials_per_round, cfg.max_backtracks - tried)
            tried += L
            p = pending.nonzero().squeeze(1)  # evaluate only the problems still searching
            steps = [trial[p]]
            for _ in range(L - 1):  # η, η·backtrack, ... by repeated products, as one trial at a time
                steps.append(steps[-1] * cfg.backtrack)
            steps = torch.stack(steps, 1)  # (n, L)
            rows = p.repeat_interleave(L) if L > 1 else p  # problem-major: (p0, j0), (p0, j1), ...
            sub = problem.take(p) if L == 1 else problem.rows(rows)
            cand = traj[rows].clone()
            cand[:, 1:-1] = cand[:, 1:-1] - steps.reshape(-1)[:, None, None] * d[rows]
            cand = self._project_limits(cand, sub.chol)
            Cc, vc, gc = self.evaluate(cand, sub.terms, sub.weights)
            finite = (torch.isfinite(Cc) & torch.isfinite(gc).flatten(1).all(1)).reshape(-1, L)
            ok = finite & (Cc.reshape(-1, L) <= (C[p, None] - cfg.armijo * steps * slope[p, None]))
            first = torch.where(ok.any(1), ok.long().argmax(1), L)  # (n,) first passing trial, L if none
            seen = torch.arange(L, device=first.device)[None] < first[:, None]  # trials before the taken one
            nonfinite = nonfinite.index_put((p,), nonfinite[p] | (seen & ~finite).any(1))
            won = first < L
            acc, pick = p[won], (torch.arange(p.numel(), device=p.device) * L + first)[won]
            for k, value in enumerate((cand, Cc, vc, gc)):
                new[k] = new[k].index_put((acc,), value[pick])
            trial = trial.index_put((p,), torch.where(won, steps.gather(1, first.clamp_max(L - 1)[:, None]).squeeze(1),
                                                      steps[:, -1] * cfg.backtrack))
            pending = pending.index_put((acc,), torch.zeros_like(acc, dtype=torch.bool))
            if not bool(pending.any()):
                break
        stepped = ~pending
        rel = (C - new[1]) / C.abs().clamp_min(1e-12)
        done = pending | (rel < cfg.tolerance)
        return new, stepped, done, trial, nonfinite

    def plan(self, init: Tensor, scene: Scene, guide=None, weights=None, record: bool = False, callback=None) -> PlanResult:
        """Optimize a batch of trajectories.

        init (B, N, D): initial trajectories; rows 0 and N-1 are the fixed start and goal.
        scene: obstacles, batch B or 1. guide: a :class:`tgo.ConditionalDistribution` over the
        same N waypoints, batch B or 1 (required for the demonstration term and the tgo metric).
        weights: :class:`Weights`, (4,) or (B, 4). record: keep the trajectory of every
        iteration in ``result.history``. callback: called after every iteration as
        ``callback(iteration, cost (B,), active (B,))`` (e.g. to drive a progress bar).

        A trial step whose cost or gradient is NaN or inf is rejected and the step size backed
        off; ``result.backed_off`` flags those problems. The returned trajectories are always
        finite: they are the lowest-cost finite iterates."""
        cfg = self.config
        self._check_inputs(init, guide)
        B, N, _ = init.shape
        like = init
        if scene.batch_size not in (1, B):
            raise ValueError(f"scene: expected a batch of 1 or {B} scenes, got {scene.batch_size}")
        if scene.dim != self.robot.task_dim:
            raise ValueError(f"scene: expected {self.robot.task_dim}-D obstacles for robot '{self.robot.name}', got {scene.dim}-D")
        if guide is not None and guide.mean_ee.shape[0] not in (1, B):
            raise ValueError(f"guide: expected a batch of 1 or {B} distributions, got {guide.mean_ee.shape[0]}")
        lam = self._weights(weights, B, like)
        terms = self.build_terms(scene, guide, like, lam)
        chol = self.metric(guide, B, N, like)

        # Steps of one iteration, on the problems still active (converged ones drop out):
        #   1. covariant direction  d = M⁻¹ ∇C  (banded Cholesky, factored once above)
        #   2. backtracking line search on η: τ' = τ − η d, joint limits corrected covariantly,
        #      accepted when C(τ') ≤ C(τ) − c·η·∇Cᵀd (Armijo); η grows again after a success
        #   3. stop a problem when its relative decrease falls below the tolerance, or no step
        #      of the line search decreases its cost
        traj = self._project_limits(init, chol)
        C, vals, g = self.evaluate(traj, terms, lam)
        if not torch.isfinite(C).all():
            b = int((~torch.isfinite(C)).nonzero()[0])
            raise ValueError(f"initial trajectory: the cost is not finite (problem {b}: {vals[b].tolist()} for "
                             f"{list(TERM_NAMES)}); check the guide distribution and the scene")
        backed_off = ~torch.isfinite(g).flatten(1).all(1)  # a NaN gradient: no step can be taken
        g = torch.where(backed_off[:, None, None], torch.zeros_like(g), g)
        eta = like.new_full((B,), cfg.step_size)
        active = torch.ones(B, dtype=torch.bool, device=like.device)
        iters = torch.zeros(B, dtype=torch.long, device=like.device)
        hist_total, hist_terms = [C], [vals]
        hist_traj = [traj] if record else None
        for _ in range(cfg.iterations):
            idx = active.nonzero().squeeze(1)
            problem = Problem(terms, chol, lam).take(idx)
            new, stepped, done, trial, nonfinite = self._iterate(problem, traj[idx], C[idx], vals[idx], g[idx], eta[idx])
            backed_off = backed_off.index_put((idx,), backed_off[idx] | nonfinite)
            traj, C, vals, g = (t.index_put((idx,), v) for t, v in zip((traj, C, vals, g), new))
            eta = eta.index_put((idx,), torch.where(stepped, (trial * cfg.step_growth).clamp_max(cfg.max_step_size), eta[idx]))
            iters = iters.index_put((idx,), iters[idx] + stepped.long())
            active = active.index_put((idx,), ~done)
            hist_total.append(C)
            hist_terms.append(vals)
            if record:
                hist_traj.append(traj)
            if callback is not None:
                callback(len(hist_total) - 1, C, active)
            if not bool(active.any()):
                break

        free, clearance = collision_check(self.robot, scene.to(device=like.device, dtype=like.dtype), traj, cfg.check_resolution)
        terms_hist = torch.stack(hist_terms, 1)  # (B, T+1, 4)
        return PlanResult(
            trajectory=traj,
            initial=init,
            cost=torch.stack(hist_total, 1),
            costs={name: terms_hist[..., i] for i, name in enumerate(TERM_NAMES)},
            iterations=iters,
            converged=~active,
            collision_free=free,
            min_clearance=clearance,
            within_limits=self.robot.within_limits(traj).all(-1),
            method=cfg.method.value,
            history=torch.stack(hist_traj, 1) if record else None,
            backed_off=backed_off,
        )
