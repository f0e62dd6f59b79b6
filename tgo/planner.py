"""The demonstration-guided trajectory optimizer (paper Sec. III-C) and its CHOMP baseline.

Two steps share one cost, one metric and one set of cost terms:

* ``step: lm`` (the default), a Levenberg–Marquardt step damped by the paper's metric: every
  cost term gives its value, gradient and a positive-semidefinite Gauss–Newton curvature H, and
  the step solves (H + μM) δ = −∇C with M = KᵀWK (eq. 28, W from eq. 29) for tgo and M = KᵀK for
  CHOMP. μ is adapted as a trust region (the step is accepted or rejected by the actual against
  the predicted decrease). As μ grows the step becomes eq. 30 with η = 1/μ, so the
  variance-weighted metric still decides where the trajectory may bend. H + μM is block
  tridiagonal (D×D blocks) and is solved by a batched block-banded Cholesky.
* ``step: covariant``, the paper's eq. 30, τ ← τ − η M⁻¹∇C, with a backtracking line search on η.
  M is banded (tridiagonal), factored once per problem, and every iteration reuses the factor.

Every plan ends with a status per problem (:class:`PlanStatus`): converged by the stated
criterion, stalled (no acceptable step), at the iteration cap, or backed off from non-finite
values.

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(60)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    scene = tgo.Scene.spheres(torch.tensor([[0.9, 0.6]]), torch.tensor([0.1]))
    result = tgo.Planner(robot, tgo.PlannerConfig(method="tgo")).plan(guide.mean_q, scene, guide)
    result.trajectory, result.status_names, result.collision_free, result.cost
"""

from __future__ import annotations

import dataclasses
import enum
import numbers
import types
from typing import NamedTuple, Sequence

import torch
from torch import Tensor

from .banded import BandedCholesky, BlockBandedCholesky, block_banded_matvec
from .costs import (
    CostTerm,
    DemonstrationCost,
    ManipulabilityCost,
    ObstacleCost,
    SmoothnessCost,
    TermEvaluation,
    TrajectoryKinematics,
    _zero_ends,
    add_bands,
)
from .robot import Robot
from .scene import Scene
from .trajectory import straight_line, time_step, upsample

__all__ = [
    "Method",
    "Step",
    "GradientSource",
    "SigmaStat",
    "PlanStatus",
    "CostScale",
    "Weights",
    "PlannerConfig",
    "PlanResult",
    "Evaluation",
    "Planner",
    "metric_weights",
    "collision_check",
    "TERM_NAMES",
]

TERM_NAMES = ("smooth", "obs", "demo", "man")  # the built-in terms, in the order of Weights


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


class Step(_Choice):
    LM = "lm"  # Levenberg–Marquardt: (H + μM)δ = −∇C, μ adapted as a trust region
    COVARIANT = "covariant"  # eq. 30: τ ← τ − η M⁻¹∇C with a backtracking line search on η


class GradientSource(_Choice):
    EXACT = "exact"  # analytic gradients of the discretized costs (what the step acceptance measures)
    FUNCTIONAL = "functional"  # the paper's functional gradients (eqs. 13, 17, 23, 25), null-space manipulability
    AUTOGRAD = "autograd"  # autograd of the discretized costs (equal to "exact"; for checking)


class SigmaStat(_Choice):
    """How σ^max(t) of eqs. 16 and 29 is read from a covariance Σ(t)."""

    STD = "std"  # sqrt of the largest diagonal element: a length, so ε·σ is a margin in metres
    VARIANCE = "variance"  # the largest diagonal element itself (m²), the literal reading of the paper


class CostScale(_Choice):
    """How the weights θ meet the terms (``PlannerConfig.cost_scale``)."""

    RAW = "raw"  # C = Σ θ_i c_i, the paper's eq. 10 (each term in its own units)
    # smoothness relative to the demonstrations' mean (or the straight line), the demonstration
    # term per task dimension: weights that carry over between robots, units and durations
    NORMALIZED = "normalized"


class PlanStatus(enum.IntEnum):
    """How a plan ended (``PlanResult.status`` holds these codes per problem)."""

    CONVERGED = 0  # the convergence criterion holds (see PlannerConfig: tolerance, gradient_tolerance)
    STALLED = 1  # no acceptable step: max_backtracks trials in a row rejected, or the damping hit max_damping
    MAX_ITERATIONS = 2  # still improving when the iteration budget ran out
    BACKED_OFF = 3  # stalled on non-finite values: every recent trial (or the initial gradient) was NaN or inf


RUNNING = -1  # internal status of a problem still optimizing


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


_COUNTS = {"iterations": 0, "subsamples": 1, "check_resolution": 1, "max_backtracks": 1, "trials_per_round": 1,
           "limit_iterations": 0}


@dataclasses.dataclass
class PlannerConfig:
    """Settings of one planner. Lengths in metres, time normalized to [0, 1].

    Cost: ``weights`` θ of eq. 10; ``sigma``: how σ^max is read from the covariances in eqs. 16
    and 29 (:class:`SigmaStat`); ``margin_scale``: ε of eq. 16 (tgo); ``min_margin``: floor of
    every tgo margin (m); ``chomp_margin``: CHOMP's constant margin (m); ``subsamples``:
    obstacle-cost samples per segment; ``gradient``: :class:`GradientSource`.

    Cost scale (:class:`CostScale`): ``raw`` is eq. 10 as written, C = Σ θ_i c_i. ``normalized``
    divides, per problem and once per plan, the smoothness term by its value on the
    demonstrations' mean joint trajectory (without a guide: on the straight line between start
    and goal, ½‖q_goal − q_start‖²), and the demonstration term by P/2 (P task dimensions), so
    that a plan as smooth as the demonstrations' mean costs θ_smooth, and one that keeps one
    standard deviation from their mean all along costs θ_demo: the same weights then mean the same
    trade-off on any robot, in any joint units and for any number of joints. The obstacle and
    manipulability terms are in metres either way. ``PlanResult.cost`` is the total with the
    scaled weights; ``PlanResult.costs`` are the terms themselves.

    Metric: ``k_w1``, ``k_w2`` of eq. 29; ``metric_normalize`` divides σ_e^max(t) by its maximum
    over the trajectory before eq. 29, and ``metric_floor`` bounds W/k_w1 from below, so W
    never underflows.

    Step (:class:`Step`): ``step: lm`` starts from the damping μ = ``damping`` (1 is the
    covariant step η = 1 where the curvature vanishes), accepts a step when the actual decrease
    is at least ``accept_ratio`` times the predicted one, then lowers μ (by up to 3×, not below
    ``min_damping``), and raises it after a rejection (2×, 4×, 8×, ...). ``step: covariant`` starts from η =
    ``step_size``, backtracks by ``backtrack`` until the Armijo test (coefficient ``armijo``)
    passes, and grows η by ``step_growth`` (at most ``max_step_size``) after a success;
    ``trials_per_round`` of its step sizes are evaluated together in one batched call (the
    same plan as one at a time, only faster for small batches). With ``gradient: functional``
    the direction is not the gradient of the cost, so a step is accepted on any decrease of the
    cost (no sufficient-decrease test, which would compare against a slope the cost does not
    have). Joint limits: every candidate is corrected by CHOMP's covariant joint-limit
    projection (``limit_iterations`` rounds) and then clamped, so no returned waypoint leaves
    the limits; the acceptance test uses the step actually taken.

    Stopping: a problem is **converged** when the gradient is small in the step's metric A,
    ∇Cᵀ A⁻¹ ∇C ≤ ``gradient_tolerance``·|C| (components that push into an active joint limit
    left out), and the last step decreased the cost, or was predicted to, by at most
    ``tolerance``·|C|. A is M for the covariant step (a unit covariant step would lower the cost
    by less than that fraction, to first order) and H + ``min_damping``·M for the LM step (the
    Newton decrement: twice the decrease its model still promises; it stays meaningful at the
    kinks of a sphere-set distance, where the gradient itself never vanishes). A first-order
    criterion cannot tell a minimum from a saddle. A problem is **stalled** after
    ``max_backtracks`` rejected trials in a row (or μ above ``max_damping``) without
    convergence, **backed off** if those trials met NaN or inf, and at **max_iterations** after
    ``iterations`` accepted steps. ``check_resolution``: samples per segment of the dense collision check.

    Speed: ``compile: true`` runs the evaluation of the optimizer's loop (FK on the up-sampled
    trajectory, signed distances, every term, Jᵀg and the curvature) as one
    ``torch.compile(fullgraph=True)`` graph with dynamic shapes, compiled once per process and
    robot and reused by later plans (see :func:`compiled_evaluation`). The set-up evaluation
    of each plan stays eager (it checks user terms' values)."""

    method: str = "tgo"
    weights: Weights = dataclasses.field(default_factory=Weights)
    cost_scale: str = "raw"
    margin_scale: float = 1.0
    sigma: str = "std"
    min_margin: float = 0.03
    chomp_margin: float = 0.05
    k_w1: float = 1.0
    k_w2: float = 3.0
    metric_normalize: bool = True
    metric_floor: float = 0.01
    step: str = "lm"
    iterations: int = 200
    damping: float = 1.0
    min_damping: float = 1e-6
    max_damping: float = 1e10
    accept_ratio: float = 1e-4
    step_size: float = 1.0
    max_step_size: float = 1.0
    step_growth: float = 2.0
    backtrack: float = 0.5
    max_backtracks: int = 12
    armijo: float = 1e-4
    tolerance: float = 1e-6
    gradient_tolerance: float = 1e-4
    subsamples: int = 4
    check_resolution: int = 10
    gradient: str = "exact"
    limit_iterations: int = 10
    trials_per_round: int = 1
    compile: bool = False

    def __post_init__(self):
        self.method = Method.resolve(self.method)
        self.step = Step.resolve(self.step)
        self.sigma = SigmaStat.resolve(self.sigma)
        self.gradient = GradientSource.resolve(self.gradient)
        self.cost_scale = CostScale.resolve(self.cost_scale)
        if isinstance(self.weights, (list, tuple)):
            self.weights = Weights.from_sequence(self.weights)
        elif isinstance(self.weights, dict):
            self.weights = Weights(**self.weights)
        elif not isinstance(self.weights, Weights):
            raise ValueError(f"planner config: expected weights as Weights, 4 values or a dict, got {self.weights!r}")
        for name, low in _COUNTS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or float(value) != int(value):
                raise ValueError(f"planner config: expected {name} to be an integer, got {value!r}")
            if int(value) < low:
                raise ValueError(f"planner config: expected {name} >= {low}, got {value}")
            setattr(self, name, int(value))
        for name in ("min_margin", "chomp_margin", "k_w1", "step_size", "max_step_size", "damping", "min_damping", "max_damping"):
            if not _real(getattr(self, name)) > 0:
                raise ValueError(f"planner config: expected {name} > 0, got {getattr(self, name)}")
        for name in ("margin_scale", "k_w2", "tolerance", "gradient_tolerance", "armijo", "accept_ratio"):
            if not _real(getattr(self, name)) >= 0:
                raise ValueError(f"planner config: expected {name} >= 0, got {getattr(self, name)}")
        if not 0 < _real(self.metric_floor) <= 1:
            raise ValueError(f"planner config: expected 0 < metric_floor <= 1, got {self.metric_floor}")
        if not 0 < _real(self.backtrack) < 1:
            raise ValueError(f"planner config: expected 0 < backtrack < 1, got {self.backtrack}")
        if not _real(self.step_growth) >= 1:
            raise ValueError(f"planner config: expected step_growth >= 1, got {self.step_growth}")
        if not self.accept_ratio < 1:
            raise ValueError(f"planner config: expected accept_ratio < 1, got {self.accept_ratio}")
        if not isinstance(self.compile, bool):
            raise ValueError(f"planner config: expected compile to be true or false, got {self.compile!r}")


def _real(value) -> float:
    """A config number as a float (NaN for anything else, which fails every comparison)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return float("nan")
    return float(value)


@dataclasses.dataclass
class PlanResult:
    """Batched planner output. Histories are (B, T+1) with T the passes of the loop (an
    iteration of the covariant step, or one trial of the LM step); a problem that stopped
    earlier repeats its last value."""

    trajectory: Tensor  # (B, N, D)
    initial: Tensor  # (B, N, D) what was optimized from: the given initial trajectory, limit-projected
    cost: Tensor  # (B, T+1) weighted total
    costs: dict[str, Tensor]  # term name -> (B, T+1), unweighted
    iterations: Tensor  # (B,) accepted steps
    status: Tensor  # (B,) PlanStatus codes
    collision_free: Tensor  # (B,) by the dense check
    min_clearance: Tensor  # (B,) metres, dense check (negative = penetration)
    within_limits: Tensor  # (B,)
    method: str = "tgo"
    history: Tensor | None = None  # (B, T+1, N, D) trajectories per pass, if recorded
    # (B,) a trial step met a NaN or inf cost or gradient and was backed off: ``trajectory`` is
    # then the best finite one the optimizer reached (never NaN), not necessarily a converged one
    backed_off: Tensor | None = None
    evaluations: Tensor | None = None  # (B,) cost evaluations, the initial one included
    weights: Tensor | None = None  # (B, T) the weight of every term of ``costs`` (0 where the method has no such term)

    @property
    def converged(self) -> Tensor:
        """(B,) bool: ended by the convergence criterion (never a stall or the iteration cap)."""
        return self.status == PlanStatus.CONVERGED

    def term_weights(self, b: int = 0) -> dict[str, float]:
        """The weight of every term of ``costs`` in problem ``b`` (empty if unknown)."""
        if self.weights is None:
            return {}
        return {k: float(w) for k, w in zip(self.costs, self.weights[b].tolist())}

    @property
    def status_names(self) -> list[str]:
        """The status of every problem as a name: converged, stalled, max_iterations, backed_off."""
        return [PlanStatus(int(s)).name.lower() for s in self.status.tolist()]

    @classmethod
    def concat(cls, parts: Sequence["PlanResult"]) -> "PlanResult":
        """One result for the problems of several (in order); histories are padded by repeating
        their last value, and ``history`` is kept only if every part has one."""
        if len(parts) == 1:
            return parts[0]
        T = max(p.cost.shape[1] for p in parts)

        def pad(h):  # repeat the last value up to T columns
            return torch.cat([h, h[:, -1:].expand(h.shape[0], T - h.shape[1], *h.shape[2:])], 1) if h.shape[1] < T else h

        def cat(name, padded=False):
            values = [getattr(p, name) for p in parts]
            if any(v is None for v in values):
                return None
            return torch.cat([pad(v) if padded else v for v in values], 0)

        return cls(
            trajectory=cat("trajectory"), initial=cat("initial"), cost=cat("cost", True),
            costs={k: torch.cat([pad(p.costs[k]) for p in parts], 0) for k in parts[0].costs},
            iterations=cat("iterations"), status=cat("status"), collision_free=cat("collision_free"),
            min_clearance=cat("min_clearance"), within_limits=cat("within_limits"), method=parts[0].method,
            history=cat("history", True), backed_off=cat("backed_off"), evaluations=cat("evaluations"),
            weights=cat("weights"),
        )

    def __getitem__(self, b: int) -> "PlanResult":
        pick = lambda t: None if t is None else t[b : b + 1]
        return PlanResult(
            pick(self.trajectory), pick(self.initial), pick(self.cost), {k: pick(v) for k, v in self.costs.items()},
            pick(self.iterations), pick(self.status), pick(self.collision_free), pick(self.min_clearance),
            pick(self.within_limits), self.method, pick(self.history), pick(self.backed_off), pick(self.evaluations),
            pick(self.weights),
        )


class Evaluation(NamedTuple):
    """The weighted cost of a batch: total (B,), unweighted terms (B, T), gradient (B, N, D)
    (rows 0 and N−1 zero; None at order 0) and the Gauss–Newton curvature (B', b+1, N, D, D)
    (order 2; None where no term has one)."""

    total: Tensor
    values: Tensor
    gradient: Tensor | None
    curvature: Tensor | None


def metric_weights(sigma_ee: Tensor, k_w1: float, k_w2: float, normalize: bool = True, floor: float = 0.01) -> Tensor:
    """Eq. 29, W_tt = k_w1·exp(−k_w2·σ_e^max(t)), per waypoint (B, N), from σ_e^max (B, N).

    With ``normalize`` σ is divided by its maximum over the trajectory, so k_w2 is unit-free
    and W spans [k_w1·e^(−k_w2), k_w1]; W is floored at k_w1·floor either way so the metric
    never turns singular."""
    s = sigma_ee
    if normalize:
        s = s / s.amax(dim=1, keepdim=True).clamp_min(torch.finfo(s.dtype).tiny)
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
    """The per-problem data of a batch: cost terms, the metric (band (B, 2, n) over the interior
    waypoints and its factor) and the weights (B, T)."""

    terms: list
    chol: BandedCholesky
    band: Tensor
    weights: Tensor

    def take(self, idx: Tensor) -> "Problem":
        """The problems ``idx``: distinct and ascending, so that all of them means all of them
        in order (use :meth:`rows` for indices that repeat)."""
        if idx.numel() == self.weights.shape[0]:
            return self
        return self.rows(idx)

    def rows(self, idx: Tensor) -> "Problem":
        """The problems ``idx`` in that order, repeats allowed."""
        band = self.band[idx] if self.band.shape[0] > 1 else self.band
        return Problem([t.take(idx) if t is not None else None for t in self.terms], self.chol.take(idx), band,
                       self.weights[idx])


class Planner:
    """tgo or CHOMP, by ``config.method``, on one robot. :meth:`plan` takes a batch.

    ``terms``: cost terms of one's own (:class:`tgo.costs.CostTerm` protocol), added to the four
    built-in ones (:data:`TERM_NAMES`) with their own ``weight``; their names must be distinct."""

    def __init__(self, robot: Robot, config: PlannerConfig | None = None, terms: Sequence[CostTerm] = ()):
        robot.check_limits()  # plans stay within the joint limits: every joint needs them
        self.robot = robot
        self.config = config or PlannerConfig()
        self.extra_terms = list(terms)
        names = list(TERM_NAMES)
        for term in self.extra_terms:
            name = getattr(term, "name", None)
            if not callable(getattr(term, "evaluate", None)) or not isinstance(name, str):
                raise ValueError(f"cost term: expected an object with a str 'name' and an evaluate(tk, order) method "
                                 f"(tgo.costs.CostTerm), got {type(term).__name__}")
            if name in names:
                raise ValueError(f"cost term '{name}': the name is taken, expected one distinct from {names}")
            weight = getattr(term, "weight", None)
            if isinstance(weight, bool) or not isinstance(weight, numbers.Real) or not weight >= 0:
                raise ValueError(f"cost term '{name}': expected a finite weight >= 0, got {weight!r}")
            names.append(name)
        self.term_names = tuple(names)
        self._eager = False  # compile: true, but this planner's evaluation does not trace as one graph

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
        if guide is None and self.config.method is Method.TGO:
            raise ValueError("guide: method 'tgo' plans with the demonstrations' distribution, got none; pass "
                             "guide=TrajectoryDistribution(...).condition(...), or use method 'chomp'")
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

    def cost_scales(self, init: Tensor, guide=None) -> Tensor:
        """(B, T) factors applied to the weights by ``cost_scale`` (ones for ``raw``; see
        :class:`PlannerConfig`): 1/c_smooth of the demonstrations' mean (or of the straight line
        from ``init``'s start to its goal) for the smoothness term, 2/P for the demonstration term."""
        B, T = init.shape[0], len(self.term_names)
        scales = init.new_ones(B, T)
        if self.config.cost_scale is CostScale.RAW:
            return scales
        ref_traj = guide.mean_q.to(init) if guide is not None else straight_line(init[:, 0], init[:, -1], init.shape[1])
        ref = SmoothnessCost()(ref_traj).expand(B)
        # a task that does not move (start = goal, a still mean) keeps the raw smoothness weight
        smooth, demo = self.term_names.index("smooth"), self.term_names.index("demo")
        scales[:, smooth] = torch.where(ref > 1e-12, 1.0 / ref.clamp_min(1e-12), torch.ones_like(ref))
        scales[:, demo] = 2.0 / self.robot.task_dim
        return scales

    def _weights(self, weights, B: int, like: Tensor) -> Tensor:
        """(B, T) weights of every term: ``weights`` gives the four built-in ones ((4,), (B, 4),
        :class:`Weights`; the user terms keep their ``weight``) or all T of them ((T,), (B, T))."""
        T = len(self.term_names)
        if weights is None:
            weights = self.config.weights
        if isinstance(weights, Weights):
            w = weights.as_tensor(like)[None].expand(B, 4)
        else:
            w = torch.as_tensor(weights, dtype=like.dtype, device=like.device)
            if w.ndim == 1:
                w = w[None]
            if w.ndim != 2 or w.shape[-1] not in (4, T) or w.shape[0] not in (1, B):
                expected = f"(4,) or ({B}, 4) [smooth, obs, demo, man]" + (f", or ({T},) or ({B}, {T}) {list(self.term_names)}" if T > 4 else "")
                raise ValueError(f"weights: expected {expected}, got {tuple(w.shape)}")
            w = w.expand(B, w.shape[-1])
        if w.shape[-1] == 4 and T > 4:
            extra = like.new_tensor([float(t.weight) for t in self.extra_terms])
            w = torch.cat([w, extra[None].expand(B, -1)], 1)
        if not torch.isfinite(w).all() or (w < 0).any():
            raise ValueError(f"weights: expected finite non-negative values, got {w.tolist()}")
        if self.config.method is Method.CHOMP:
            keep = like.new_ones(T)
            keep[2:4] = 0  # CHOMP has no demonstration or manipulability term
            w = w * keep
        return w

    def build_terms(self, scene: Scene, guide, like: Tensor, weights: Tensor | None = None) -> list[CostTerm | None]:
        """The cost terms in :attr:`term_names` order: the four built-in ones, then the user's
        (None where a term does not apply, or where ``weights`` (B, T) is zero for every problem)."""
        r, cfg = self.robot, self.config
        demo = None
        if guide is not None and cfg.method is Method.TGO:
            demo = DemonstrationCost(r, guide.mean_ee.to(like), guide.prec_ee.to(like))
        obs = ObstacleCost(r, scene.to(device=like.device, dtype=like.dtype), self._margins(guide, like), cfg.subsamples,
                           gradient="functional" if cfg.gradient is GradientSource.FUNCTIONAL else "exact")
        man = ManipulabilityCost(r, project=cfg.gradient is GradientSource.FUNCTIONAL) if cfg.method is Method.TGO else None
        terms = [SmoothnessCost(), obs, demo, man, *self.extra_terms]
        if weights is not None:
            used = (weights > 0).any(0).tolist()
            terms = [t if u else None for t, u in zip(terms, used)]
        return terms

    def metric(self, guide, B: int, N: int, like: Tensor) -> BandedCholesky:
        """Factor of M over the interior waypoints: KᵀWK/dt (tgo) or KᵀK/dt (CHOMP)."""
        return BandedCholesky(self.metric_band(guide, B, N, like))

    def metric_band(self, guide, B: int, N: int, like: Tensor) -> Tensor:
        """M over the interior waypoints in band form (B, 2, N-2) (see :func:`metric_band`)."""
        cfg = self.config
        if cfg.method is Method.TGO and guide is not None:
            w = metric_weights(self._sigma(guide.var_max_ee.to(like)), cfg.k_w1, cfg.k_w2, cfg.metric_normalize, cfg.metric_floor)
            w = w.expand(B, N)
        else:
            w = like.new_ones(B, N)
        return metric_band(w, N)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, traj: Tensor, terms, weights: Tensor, order: int = 1, check: bool = False) -> Evaluation:
        """The weighted cost of ``traj`` (B, N, D) from one FK pass shared by every term: order 0
        the cost, 1 and its gradient, 2 and its Gauss–Newton curvature (see :class:`Evaluation`).
        The FK runs at the largest ``subsamples`` of the terms that need kinematics. Every
        term's output shapes are checked; ``check`` (the planner's set-up) also checks each
        user term's values (:func:`_check_values`), and every error names the term."""
        use_autograd = order >= 1 and self.config.gradient is GradientSource.AUTOGRAD
        active = [(i, t) for i, t in enumerate(terms) if t is not None]
        kinematic = [t for _, t in active if t.needs_kinematics]
        S = max([1] + [int(t.subsamples) for t in kinematic])
        B, N, D = traj.shape
        with torch.enable_grad() if use_autograd else torch.no_grad():
            q = traj.detach().requires_grad_(use_autograd)
            tk = TrajectoryKinematics.compute(self.robot if kinematic else None, q, S)
            values = [traj.new_zeros(B)] * len(terms)
            point_terms = []  # (λ (B,), task-space point gradients) of the terms that have them
            jg = torch.zeros_like(traj)
            curvature = None
            autograd_total = 0.0
            for i, term in active:
                lam = weights[:, i]
                ev = term.evaluate(tk, order)
                _check_shapes(term, ev, order, B, N, D, tk)
                if check and i >= len(TERM_NAMES):
                    _check_values(term, ev)
                values[i] = ev.cost.detach()
                if use_autograd:
                    autograd_total = autograd_total + (lam * ev.cost).sum()
                elif order >= 1:
                    if ev.point_gradient is not None:
                        point_terms.append((lam, ev.point_gradient))
                    if ev.joint_gradient is not None:
                        jg = jg + lam[:, None, None] * ev.joint_gradient
                if order >= 2 and ev.curvature is not None:
                    curvature = add_bands(curvature, lam[:, None, None, None, None] * ev.curvature.detach())
            if use_autograd and torch.is_tensor(autograd_total) and autograd_total.requires_grad:
                (ga,) = torch.autograd.grad(autograd_total, q)
                jg = jg + ga
        values = torch.stack(values, 1)
        total = (values * weights).sum(1)
        if order == 0:
            return Evaluation(total, values, None, None)
        if point_terms:  # one Jᵀ for all terms (the same operations whichever weights are zero)
            jg = jg + tk.joint_gradient(sum(lam[:, None, None, None] * p for lam, p in point_terms))
        return Evaluation(total, values, _zero_ends(jg), curvature)

    def _loop_evaluate(self, traj: Tensor, terms, weights: Tensor, order: int) -> Evaluation:
        """:meth:`evaluate` as the optimizer's loop calls it: compiled with ``compile: true``
        (eager where compilation is unavailable, see :func:`compiled_evaluation`)."""
        if self.config.compile and not self._eager:
            fn = compiled_evaluation(self, traj.device)
            if fn is not None:
                try:
                    return fn(self, traj, terms, weights, order)
                except torch._dynamo.exc.BackendCompilerFailed as e:  # e.g. no working C++ compiler
                    _COMPILE_FAILED.add(traj.device.type)
                    _warn_eager(f"compiling failed on {traj.device.type} ({_first_line(e)}); every planner of "
                                "this process plans eagerly there from now on")
                except torch._dynamo.exc.TorchDynamoException as e:  # a graph break, e.g. a user term's host sync
                    self._eager = True
                    _warn_eager(f"the evaluation does not trace as one graph ({_first_line(e)})")
        return self.evaluate(traj, terms, weights, order)

    # ------------------------------------------------------------------ shared pieces of the steps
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

    def _metric_gradient(self, problem: Problem, traj: Tensor, g: Tensor, H: Tensor | None = None) -> Tensor:
        """gᵀA⁻¹g (B,) of the gradient without the components that push into an active joint
        limit (a waypoint at its lower limit with g > 0, or at its upper limit with g < 0). A is
        the metric M for the covariant step; for the LM step it is the step's own metric
        H + μ_min·M (gᵀA⁻¹g is then twice the decrease its quadratic model promises: the Newton
        decrement, which stays meaningful where the cost has kinks, e.g. between the spheres of
        a point cloud, and the gradient itself never vanishes)."""
        lo, hi = self.robot.limits(traj)
        inner, gi = traj[:, 1:-1], g[:, 1:-1]
        blocked = ((inner <= lo) & (gi > 0)) | ((inner >= hi) & (gi < 0))
        gi = torch.where(blocked, torch.zeros_like(gi), gi)
        if H is None:
            return (gi * problem.chol.solve(gi)).sum((1, 2))
        eye = torch.eye(gi.shape[-1], dtype=gi.dtype, device=gi.device)
        damping = (self.config.min_damping * problem.band)[..., None, None] * eye
        chol = BlockBandedCholesky(add_bands(H[:, :, 1:-1], damping), check=False)
        gm = (gi * chol.solve(gi)).sum((1, 2))
        return torch.where(chol.ok & torch.isfinite(gm), gm, torch.full_like(gm, float("inf")))

    def _converged(self, C: Tensor, gm: Tensor, decrease: Tensor) -> Tensor:
        """The convergence criterion (see :class:`PlannerConfig`) for cost C, gᵀM⁻¹g and the
        last (actual or predicted) decrease."""
        cfg, scale = self.config, C.abs()
        return (gm <= cfg.gradient_tolerance * scale) & (decrease <= cfg.tolerance * scale)

    # ------------------------------------------------------------------ the covariant step (eq. 30)
    def _iterate(self, problem: "Problem", traj, C, vals, g, eta):
        """One covariant step with a backtracking line search for a batch of problems.
        Returns the new (traj, C, vals, g), which problems stepped, the accepted (or last
        tried) step sizes, which problems met a non-finite trial cost, the first-order
        decrease η·gᵀM⁻¹g predicted for the last trial of the problems that did not step, and
        the cost evaluations per problem.

        Each round evaluates ``trials_per_round`` consecutive step sizes of every problem still
        searching in one call; a problem takes the first (largest) that passes, and the trials
        after it count as never tried (they neither flag ``nonfinite`` nor change anything)."""
        cfg = self.config
        d = problem.chol.solve(g[:, 1:-1])  # (b, n, D)
        slope = (g[:, 1:-1] * d).sum((1, 2))  # (b,) ≥ 0 since M is SPD
        # the functional gradient is not the cost's gradient: accept on any decrease
        armijo = 0.0 if cfg.gradient is GradientSource.FUNCTIONAL else cfg.armijo
        pending = torch.ones_like(C, dtype=torch.bool)
        nonfinite = torch.zeros_like(pending)
        new = [traj, C, vals, g]
        trial = eta.clone()
        evaluations = torch.zeros_like(pending, dtype=torch.long)
        tried = 0
        while tried < cfg.max_backtracks:
            L = min(cfg.trials_per_round, cfg.max_backtracks - tried)
            tried += L
            p = pending.nonzero().squeeze(1)  # evaluate only the problems still searching
            evaluations = evaluations.index_put((p,), evaluations[p] + L)
            steps = [trial[p]]
            for _ in range(L - 1):  # η, η·backtrack, ... by repeated products, as one trial at a time
                steps.append(steps[-1] * cfg.backtrack)
            steps = torch.stack(steps, 1)  # (n, L)
            rows = p.repeat_interleave(L) if L > 1 else p  # problem-major: (p0, j0), (p0, j1), ...
            sub = problem.take(p) if L == 1 else problem.rows(rows)
            cand = traj[rows].clone()
            cand[:, 1:-1] = cand[:, 1:-1] - steps.reshape(-1)[:, None, None] * d[rows]
            cand = self._project_limits(cand, sub.chol)
            Cc, vc, gc, _ = self._loop_evaluate(cand, sub.terms, sub.weights, 1)
            finite = (torch.isfinite(Cc) & torch.isfinite(gc).flatten(1).all(1)).reshape(-1, L)
            bound = C[p, None] - armijo * steps * slope[p, None]
            ok = finite & (Cc.reshape(-1, L) < C[p, None]) & (Cc.reshape(-1, L) <= bound)  # a strict decrease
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
        predicted = trial / cfg.backtrack * slope  # the last trial's first-order decrease (failed searches)
        return new, stepped, trial, nonfinite, predicted, evaluations

    # ------------------------------------------------------------------ the LM step
    def _lm_trial(self, problem: Problem, traj: Tensor, g: Tensor, H: Tensor | None, mu: Tensor):
        """One damped Gauss–Newton trial per problem: δ from (H + μM) δ = −g over the interior
        waypoints, the joint-limit correction, and the decrease −gᵀδ − ½δᵀHδ that the model
        predicts for the step actually taken. Returns (candidate, predicted, solvable)."""
        D = traj.shape[-1]
        eye = torch.eye(D, dtype=traj.dtype, device=traj.device)
        damping = (mu[:, None, None] * problem.band)[..., None, None] * eye  # (b, 2, n, D, D)
        Hi = None if H is None else H[:, :, 1:-1]
        chol = BlockBandedCholesky(add_bands(Hi, damping), check=False)
        gi = g[:, 1:-1]
        delta = -chol.solve(gi)
        solvable = chol.ok & torch.isfinite(delta).flatten(1).all(1)
        delta = torch.where(solvable[:, None, None], delta, torch.zeros_like(delta))
        cand = traj.clone()
        cand[:, 1:-1] = cand[:, 1:-1] + delta
        cand = self._project_limits(cand, problem.chol)
        dp = cand[:, 1:-1] - traj[:, 1:-1]
        curv = 0.0 if Hi is None else 0.5 * (dp * block_banded_matvec(Hi.expand(dp.shape[0], *Hi.shape[1:]), dp)).sum((1, 2))
        predicted = -(gi * dp).sum((1, 2)) - curv
        return cand, predicted, solvable

    # ------------------------------------------------------------------ the optimizer
    def plan(self, init: Tensor, scene: Scene, guide=None, weights=None, record: bool = False, callback=None) -> PlanResult:
        """Optimize a batch of trajectories.

        init (B, N, D): initial trajectories; rows 0 and N-1 are the fixed start and goal.
        scene: obstacles, batch B or 1. guide: a :class:`tgo.ConditionalDistribution` over the
        same N waypoints, batch B or 1 (required by ``method: tgo``: the demonstration term, the
        variance-scaled margins and the metric come from it). weights: :class:`Weights`, (4,)
        or (B, 4) for the built-in terms, or (T,) / (B, T) for all of :attr:`term_names`.
        record: keep the trajectory of every pass in ``result.history``. callback: called after
        every pass as ``callback(pass, cost (B,), active (B,))`` (e.g. to drive a progress bar).

        A trial step whose cost or gradient is NaN or inf is rejected like any other failed
        trial; ``result.backed_off`` flags those problems. The returned trajectories are always
        finite: they are the lowest-cost finite iterates. ``result.status`` says how each plan
        ended (:class:`PlanStatus`)."""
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
        lam = self._weights(weights, B, like) * self.cost_scales(init, guide)
        terms = self.build_terms(scene, guide, like, lam)
        band = self.metric_band(guide, B, N, like)
        problem = Problem(terms, BandedCholesky(band), band, lam)
        lm = cfg.step is Step.LM
        order = 2 if lm else 1

        traj = start = self._project_limits(init, problem.chol)
        C, vals, g, H = self.evaluate(traj, terms, lam, order, check=True)
        if not torch.isfinite(C).all():
            b = int((~torch.isfinite(C)).nonzero()[0])
            raise ValueError(f"initial trajectory: the cost is not finite (problem {b}: {vals[b].tolist()} for "
                             f"{list(self.term_names)}); check the guide distribution and the scene")
        backed_off = ~torch.isfinite(g).flatten(1).all(1)  # a NaN gradient: no step can be taken
        g = torch.where(backed_off[:, None, None], torch.zeros_like(g), g)
        if H is not None:
            H = H.expand(B, *H.shape[1:]).clone()
            bad_h = ~torch.isfinite(H).flatten(1).all(1)
            backed_off = backed_off | bad_h
            H = torch.where(bad_h[:, None, None, None, None], torch.zeros_like(H), H)
        status = torch.full((B,), RUNNING, dtype=torch.long, device=like.device)
        status = torch.where(backed_off, torch.full_like(status, PlanStatus.BACKED_OFF), status)
        if cfg.iterations == 0:
            status = torch.where(status == RUNNING, torch.full_like(status, PlanStatus.MAX_ITERATIONS), status)
        gm = torch.full_like(C, float("inf")) if lm else self._metric_gradient(problem, traj, g)  # lm: when needed
        state = _State(traj, C, vals, g, H, gm, status, backed_off,
                       iterations=torch.zeros(B, dtype=torch.long, device=like.device),
                       evaluations=torch.ones(B, dtype=torch.long, device=like.device),
                       step=like.new_full((B,), cfg.damping if lm else cfg.step_size),
                       growth=like.new_full((B,), 2.0), rejected=torch.zeros(B, dtype=torch.long, device=like.device),
                       rejected_nonfinite=torch.zeros(B, dtype=torch.bool, device=like.device))
        # One pass per loop, on the problems still running (the others drop out of the batch):
        #   lm:        1. solve (H + μM)δ = −g (block-banded Cholesky)   2. correct τ + δ for the joint limits
        #              3. evaluate it (cost, gradient, curvature)        4. accept if actual/predicted > accept_ratio
        #              5. μ down after an acceptance, up after a rejection
        #   covariant: d = M⁻¹g, backtracking line search on τ − ηd (joint limits corrected), η grows after a success
        #   then:      converged (criterion), stalled/backed off (no acceptable trial), max_iterations (budget)
        hist_total, hist_terms = [C], [vals]
        hist_traj = [traj] if record else None
        passes = cfg.iterations * (cfg.max_backtracks + 1) if lm else cfg.iterations
        for _ in range(passes):
            active = state.status == RUNNING
            if not bool(active.any()):
                break
            idx = active.nonzero().squeeze(1)
            (self._lm_pass if lm else self._covariant_pass)(problem.take(idx), state, idx)
            hist_total.append(state.C)
            hist_terms.append(state.vals)
            if record:
                hist_traj.append(state.traj)
            if callback is not None:
                callback(len(hist_total) - 1, state.C, state.status == RUNNING)
        state.status = torch.where(state.status == RUNNING, torch.full_like(state.status, PlanStatus.MAX_ITERATIONS),
                                   state.status)

        traj = state.traj
        free, clearance = collision_check(self.robot, scene.to(device=like.device, dtype=like.dtype), traj, cfg.check_resolution)
        terms_hist = torch.stack(hist_terms, 1)  # (B, T+1, T)
        return PlanResult(
            trajectory=traj,
            initial=start,
            cost=torch.stack(hist_total, 1),
            costs={name: terms_hist[..., i] for i, name in enumerate(self.term_names)},
            iterations=state.iterations,
            status=state.status,
            collision_free=free,
            min_clearance=clearance,
            within_limits=self.robot.within_limits(traj).all(-1),
            method=cfg.method.value,
            history=torch.stack(hist_traj, 1) if record else None,
            backed_off=state.backed_off,
            evaluations=state.evaluations,
            weights=lam,
        )

    def _covariant_pass(self, problem: Problem, s: "_State", idx: Tensor) -> None:
        """One covariant iteration (eq. 30 with its line search) of the problems ``idx``."""
        cfg = self.config
        C0 = s.C[idx]
        new, stepped, trial, nonfinite, predicted, evaluations = self._iterate(problem, s.traj[idx], C0, s.vals[idx], s.g[idx], s.step[idx])
        traj, C, vals, g = new
        gm = self._metric_gradient(problem, traj, g)
        s.put(idx, traj=traj, C=C, vals=vals, g=g, gm=gm)
        s.backed_off = s.backed_off.index_put((idx,), s.backed_off[idx] | nonfinite)
        s.step = s.step.index_put((idx,), torch.where(stepped, (trial * cfg.step_growth).clamp_max(cfg.max_step_size), s.step[idx]))
        s.iterations = s.iterations.index_put((idx,), s.iterations[idx] + stepped.long())
        s.evaluations = s.evaluations.index_put((idx,), s.evaluations[idx] + evaluations)
        decrease = torch.where(stepped, C0 - C, predicted)
        converged = self._converged(C, gm, decrease)
        status = torch.full_like(idx, RUNNING)
        status = torch.where(~stepped, torch.where(nonfinite, torch.full_like(status, PlanStatus.BACKED_OFF),
                                                   torch.full_like(status, PlanStatus.STALLED)), status)
        status = torch.where(stepped & (s.iterations[idx] >= cfg.iterations), torch.full_like(status, PlanStatus.MAX_ITERATIONS), status)
        status = torch.where(converged, torch.full_like(status, PlanStatus.CONVERGED), status)
        s.status = s.status.index_put((idx,), status)

    def _lm_pass(self, problem: Problem, s: "_State", idx: Tensor) -> None:
        """One LM trial of the problems ``idx``: solve, evaluate, accept or reject, adapt μ."""
        cfg = self.config
        traj0, C0, g0, mu = s.traj[idx], s.C[idx], s.g[idx], s.step[idx]
        H0 = None if s.H is None else s.H[idx]
        cand, predicted, solvable = self._lm_trial(problem, traj0, g0, H0, mu)
        Cc, vc, gc, Hc = self._loop_evaluate(cand, problem.terms, problem.weights, 2)
        finite = torch.isfinite(Cc) & torch.isfinite(gc).flatten(1).all(1)
        if Hc is not None:
            Hc = Hc.expand(cand.shape[0], *Hc.shape[1:])
            finite = finite & torch.isfinite(Hc).flatten(1).all(1)
        actual = C0 - Cc
        ratio = actual / torch.where(predicted > 0, predicted, torch.ones_like(predicted))
        accept = solvable & finite & (predicted > 0) & (ratio > cfg.accept_ratio)
        a3 = accept[:, None, None]
        traj = torch.where(a3, cand, traj0)
        C = torch.where(accept, Cc, C0)
        vals = torch.where(accept[:, None], vc, s.vals[idx])
        g = torch.where(a3, gc, g0)
        if Hc is not None:
            H = torch.where(accept[:, None, None, None, None], Hc, H0)
            s.H = s.H.index_put((idx,), H)
        decrease = torch.where(accept, actual, torch.where(solvable, predicted.clamp_min(0), torch.full_like(predicted, float("inf"))))
        # the Newton decrement (a factorization of its own) is needed only where the decrease test
        # passes; it is computed then, for the new iterates, and +inf (unknown) stands in otherwise
        gm = torch.where(accept, torch.full_like(C, float("inf")), s.gm[idx])
        if bool(((decrease <= cfg.tolerance * C.abs()) & torch.isinf(gm)).any()):
            fresh = self._metric_gradient(problem, traj, g, s.H[idx] if s.H is not None else None)
            gm = torch.where(torch.isinf(gm), fresh, gm)
        s.put(idx, traj=traj, C=C, vals=vals, g=g, gm=gm)
        # Nielsen's damping update: down by up to 3x after a good step, up 2x, 4x, 8x, ... after rejections
        nu = s.growth[idx]
        shrink = torch.clamp_min(1 - (2 * ratio - 1) ** 3, 1.0 / 3.0)
        mu_new = torch.where(accept, (mu * shrink).clamp_min(cfg.min_damping), mu * nu)
        s.step = s.step.index_put((idx,), mu_new)
        s.growth = s.growth.index_put((idx,), torch.where(accept, torch.full_like(nu, 2.0), 2 * nu))
        nonfinite = ~finite & solvable
        s.backed_off = s.backed_off.index_put((idx,), s.backed_off[idx] | nonfinite)
        rejected = torch.where(accept, torch.zeros_like(idx), s.rejected[idx] + 1)
        streak_nonfinite = torch.where(accept, torch.zeros_like(nonfinite), s.rejected_nonfinite[idx] | nonfinite)
        s.rejected = s.rejected.index_put((idx,), rejected)
        s.rejected_nonfinite = s.rejected_nonfinite.index_put((idx,), streak_nonfinite)
        s.iterations = s.iterations.index_put((idx,), s.iterations[idx] + accept.long())
        s.evaluations = s.evaluations.index_put((idx,), s.evaluations[idx] + 1)
        converged = self._converged(C, gm, decrease)
        stalled = ~accept & ((rejected >= cfg.max_backtracks) | (mu_new > cfg.max_damping))
        status = torch.full_like(idx, RUNNING)
        status = torch.where(stalled, torch.where(streak_nonfinite, torch.full_like(status, PlanStatus.BACKED_OFF),
                                                  torch.full_like(status, PlanStatus.STALLED)), status)
        status = torch.where(accept & (s.iterations[idx] >= cfg.iterations), torch.full_like(status, PlanStatus.MAX_ITERATIONS), status)
        status = torch.where(converged, torch.full_like(status, PlanStatus.CONVERGED), status)
        s.status = s.status.index_put((idx,), status)


@dataclasses.dataclass
class _State:
    """The optimizer's per-problem state (B,...) between passes. ``step`` is μ (LM) or η
    (covariant); ``growth`` is the LM damping's next increase factor ν."""

    traj: Tensor
    C: Tensor
    vals: Tensor
    g: Tensor
    H: Tensor | None
    gm: Tensor
    status: Tensor
    backed_off: Tensor
    iterations: Tensor
    evaluations: Tensor
    step: Tensor
    growth: Tensor
    rejected: Tensor
    rejected_nonfinite: Tensor

    def put(self, idx: Tensor, **values: Tensor) -> None:
        for name, value in values.items():
            setattr(self, name, getattr(self, name).index_put((idx,), value))


# ---------------------------------------------------------------------- the compiled evaluation
_COMPILED: dict = {}  # (device type, robot id, settings) -> (robot, compiled evaluation)
_COMPILE_FAILED: set = set()  # device types where compiling failed: eager from then on


def _evaluate(planner: "Planner", traj: Tensor, terms, weights: Tensor, order: int) -> Evaluation:
    return planner.evaluate(traj, terms, weights, order)


def compiled_evaluation(planner: "Planner", device: torch.device | str):
    """``planner.evaluate`` under ``torch.compile(fullgraph=True)``, shared by every planner of
    the process with the same robot, device type and kinematic settings (None after a failed
    compilation on that device type). Call it as ``fn(planner, traj, terms, weights, order)``.

    One graph covers the whole evaluation, so there are no host synchronizations inside it and
    no graph breaks (``fullgraph``: a break is an error, not a silent split). The first call
    compiles for its shapes; a second batch size recompiles once with a dynamic batch, which
    then serves every later size (the shrinking batch of running problems, other batches),
    and dynamo's guards recompile for another term set, dtype or evaluation order. Each robot
    gets a compiled function of its own (its own code object, so dynamo's per-function state is
    its own): the robot's kinematic layout (frame indices, levels) is read as constants and must
    not turn into symbolic values because another robot used the same function.

    On CPU the C++ code is generated without SIMD (``cpp.simdlen = 1``): the innermost
    dimensions are 2-3 task coordinates or D joints, which vector lanes of 4-8 doubles waste
    (the planar evaluation ran about 2× slower vectorized). On CUDA the graph is captured as a CUDA
    graph (``mode="reduce-overhead"``), and its outputs are copied out, because the next replay
    reuses their memory."""
    kind = torch.device(device).type
    if kind in _COMPILE_FAILED:
        return None
    cfg = planner.config
    key = (kind, id(planner.robot), cfg.subsamples, cfg.method, cfg.gradient)
    if key not in _COMPILED:
        code = _evaluate.__code__.replace(co_name=f"_evaluate_{len(_COMPILED)}")
        fresh = types.FunctionType(code, _evaluate.__globals__, code.co_name)
        if kind == "cuda":
            fn = torch.compile(fresh, fullgraph=True, mode="reduce-overhead")

            def run(*args, _fn=fn):
                torch.compiler.cudagraph_mark_step_begin()
                out = _fn(*args)
                return Evaluation(*(None if t is None else t.clone() for t in out))

            _COMPILED[key] = (planner.robot, run)  # the robot is kept alive with its key
        else:
            options = {"cpp.simdlen": 1} if kind == "cpu" else None
            _COMPILED[key] = (planner.robot, torch.compile(fresh, fullgraph=True, options=options))
    return _COMPILED[key][1]


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return f"{type(error).__name__}: {text.splitlines()[0][:300] if text else ''}"


def _warn_eager(reason: str) -> None:
    import warnings

    warnings.warn(f"planner: compile: true fell back to eager evaluation: {reason}", RuntimeWarning, stacklevel=4)


def _check_shapes(term, ev, order: int, B: int, N: int, D: int, tk: TrajectoryKinematics) -> None:
    """A term's :class:`TermEvaluation` against the shapes the planner expects (no data is read)."""
    name = getattr(term, "name", type(term).__name__)
    if not isinstance(ev, TermEvaluation):
        raise ValueError(f"cost term '{name}': expected evaluate() to return a TermEvaluation, got {type(ev).__name__}")

    def fail(what, expected, got):
        raise ValueError(f"cost term '{name}': expected {what} of shape {expected}, got {got}")

    if not isinstance(ev.cost, Tensor) or tuple(ev.cost.shape) != (B,):
        fail("a cost", (B,), tuple(ev.cost.shape) if isinstance(ev.cost, Tensor) else type(ev.cost).__name__)
    if order >= 1:
        if ev.point_gradient is not None:
            if tk.state is None:
                raise ValueError(f"cost term '{name}': returned a point gradient but needs_kinematics is False")
            expected = tuple(tk.state.positions.shape)
            got = tuple(ev.point_gradient.shape)
            if got[1:] != expected[1:] or got[0] not in (1, B):
                fail("a point gradient", expected, got)
        if ev.joint_gradient is not None and tuple(ev.joint_gradient.shape) != (B, N, D):
            fail("a joint gradient", (B, N, D), tuple(ev.joint_gradient.shape))
    if order >= 2 and ev.curvature is not None:
        got = tuple(ev.curvature.shape)
        if len(got) != 5 or got[2:] != (N, D, D) or got[0] not in (1, B) or got[1] < 1:
            fail("a curvature", f"(B, b+1, {N}, {D}, {D}) with B in (1, {B})", got)


def _check_values(term, ev: TermEvaluation) -> None:
    """A user term at the initial trajectory: a finite cost and gradients, and a finite
    curvature with symmetric blocks that is positive semidefinite (a Cholesky factorization of
    the curvature over the interior waypoints, shifted by 1e-9 of its largest diagonal entry,
    must succeed). Raises ValueError naming the term."""
    name = term.name
    for what, t in (("cost", ev.cost), ("point gradient", ev.point_gradient), ("joint gradient", ev.joint_gradient)):
        if t is not None and not bool(torch.isfinite(t).all()):
            b = int((~torch.isfinite(t)).flatten(1).any(1).nonzero()[0]) if t.ndim > 1 else int((~torch.isfinite(t)).nonzero()[0])
            raise ValueError(f"cost term '{name}': expected a finite {what} at the initial trajectory, got NaN or inf (problem {b})")
    H = ev.curvature
    if H is None:
        return
    if not bool(torch.isfinite(H).all()):
        raise ValueError(f"cost term '{name}': expected a finite curvature at the initial trajectory, got NaN or inf")
    H = H[:, :, 1:-1]
    diag = H[:, 0]
    scale = diag.diagonal(dim1=-2, dim2=-1).abs().amax().clamp_min(torch.finfo(H.dtype).tiny)
    asym = (diag - diag.transpose(-1, -2)).abs().amax()
    if asym > 1e-9 * scale:
        raise ValueError(f"cost term '{name}': expected symmetric diagonal curvature blocks, got an asymmetry of "
                         f"{float(asym):.3g} (largest diagonal entry {float(scale):.3g})")
    shifted = H.clone()
    shifted[:, 0] = diag + 1e-9 * scale * torch.eye(H.shape[-1], dtype=H.dtype, device=H.device)
    ok = BlockBandedCholesky(shifted, check=False).ok
    if not bool(ok.all()):
        b = int((~ok.reshape(-1)).nonzero()[0])
        raise ValueError(f"cost term '{name}': expected a positive-semidefinite curvature, got an indefinite one at "
                         f"the initial trajectory (problem {b}); return a Gauss–Newton curvature JᵀJ, or None")
