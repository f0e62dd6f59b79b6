"""The planner's settings: :class:`PlannerConfig`, the weights θ of its cost and its string modes.

Every field is checked where the config is built (:mod:`tgo.core.checked_fields`); the command line, the YAML
files of ``tgo plan --config`` and the Hydra experiment schemas all build one, so a bad value
fails with the same message wherever it comes from.

Example::

    import tgo
    cfg = tgo.PlannerConfig(method="chomp", step="covariant", iterations=100, weights=[1.0, 500.0, 0.0, 0.0])
    cfg.method, cfg.weights.obs          # Method.CHOMP, 500.0
    tgo.PlannerConfig(step_size=-1.0)    # ValueError: planner config: expected step_size > 0, got -1.0
    PlannerConfig.from_mapping({"iterations": 50, "learning_rate": 0.1})  # ValueError: unknown setting
"""

from __future__ import annotations

import dataclasses
import enum
import numbers
from typing import Mapping, Sequence

from torch import Tensor

from tgo.core.checked_fields import check_fields, choice, count, flag, number

__all__ = ["TERM_NAMES", "Method", "Step", "GradientSource", "Spread", "CostScale", "Weights", "PlannerConfig",
           "check_combinations"]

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


class Spread(_Choice):
    """How σ^max(t) of eqs. 16 and 29 is read from a covariance Σ(t)."""

    STD = "std"  # sqrt of the largest diagonal element: a length, so ε·σ is a margin in metres
    VARIANCE = "variance"  # the largest diagonal element itself (m²), the literal reading of the paper


class CostScale(_Choice):
    """How the weights θ meet the terms (``PlannerConfig.cost_scale``)."""

    RAW = "raw"  # C = Σ θ_i c_i, the paper's eq. 10 (each term in its own units)
    # smoothness relative to the demonstrations' mean (or the straight line), the demonstration
    # term per task dimension: weights that carry over between robots, units and durations
    NORMALIZED = "normalized"


@dataclasses.dataclass
class Weights:
    """θ = [λ_smooth, λ_obs, λ_demo, λ_man] of eq. 10, each a finite number >= 0 (checked where
    they are built). The defaults are the planar experiments' (costs are integrals over t in
    [0, 1], lengths in metres)."""

    smooth: float = number(1.0, ge=0)
    obs: float = number(1000.0, ge=0)
    demo: float = number(0.01, ge=0)
    man: float = number(0.0, ge=0)

    def __post_init__(self):
        check_fields(self, "weights")

    def as_tensor(self, like: Tensor) -> Tensor:
        return like.new_tensor([self.smooth, self.obs, self.demo, self.man])

    @classmethod
    def from_sequence(cls, values: Sequence[float]) -> "Weights":
        values = list(values)
        if len(values) != 4:
            raise ValueError(f"weights: expected 4 values [smooth, obs, demo, man], got {len(values)}")
        return cls(*map(float, values))

    @classmethod
    def from_mapping(cls, values: Mapping) -> "Weights":
        """Weights from a mapping of some of smooth, obs, demo, man (the others keep their defaults)."""
        unknown = sorted(set(map(str, values)) - set(TERM_NAMES))
        if unknown:
            raise ValueError(f"weights: unknown term(s) {unknown}, expected {', '.join(TERM_NAMES)}")
        return cls(**values)


@dataclasses.dataclass
class PlannerConfig:
    """Settings of one planner. Lengths in metres, time normalized to [0, 1].

    Cost: ``weights`` θ of eq. 10; ``spread``: how σ^max is read from the covariances in eqs. 16
    and 29 (:class:`Spread`); ``margin_scale``: ε of eq. 16 (tgo); ``min_margin``: floor of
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
    scaled weights; ``PlanResult.term_costs`` are the terms themselves.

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
    same plan as one at a time, only faster for small batches). ``gradient: functional`` goes
    with ``step: covariant`` only (the LM step's model and its tests need the cost's gradient, so
    a config with ``step: lm`` refuses it): its direction is not the gradient of the cost, so a
    step is accepted on any decrease of the cost (no sufficient-decrease test, which would
    compare against a slope the cost does not have). ``min_damping`` <= ``damping`` <=
    ``max_damping`` and ``step_size`` <= ``max_step_size``.
    Joint limits: every candidate is corrected by CHOMP's covariant joint-limit
    projection (``limit_iterations`` rounds) and then clamped, so no returned waypoint leaves
    the limits; the acceptance test uses the step actually taken.

    Stopping: a problem is **converged** when the gradient is small in the step's metric A,
    ∇Cᵀ A⁻¹ ∇C ≤ ``gradient_tolerance``·S (components that push into an active joint limit
    left out), and the last step decreased the cost, or was predicted to, by at most
    ``tolerance``·S, with S = max(|C|, ``cost_floor``): relative to the cost, but never to less
    than ``cost_floor`` (in the units of C, those of the weighted terms), so that a cost whose
    terms cancel near its minimum (a negative manipulability term, or a term of one's own) still
    converges. Its default, 1e-6, lies far below the costs of the shipped experiments (|C| stays
    above 0.01 in all of them), where it changes nothing. A is M for the covariant step (a
    unit covariant step would lower the cost by less than that fraction, to first order) and H + ``min_damping``·M for the LM step (the
    Newton decrement: twice the decrease its model still promises; it stays meaningful at the
    kinks of a sphere-set distance, where the gradient itself never vanishes). A first-order
    criterion cannot tell a minimum from a saddle. A problem is **stalled** after
    ``max_backtracks`` rejected trials in a row (or μ above ``max_damping``) without
    convergence, **backed off** if every one of those trials met NaN or inf (a stall where some
    were finite is stalled; ``PlanResult.backed_off`` flags any plan that met one), and at
    **max_iterations** after ``iterations`` accepted steps. ``check_resolution``: samples per
    segment of the dense collision check.

    Speed: ``compile: true`` runs the evaluation of the optimizer's loop (FK on the up-sampled
    trajectory, signed distances, every term, Jᵀg and the curvature) as one
    ``torch.compile(fullgraph=True)`` graph with dynamic shapes, compiled once per process and
    robot and reused by later plans (see :func:`compiled_evaluation`). The set-up evaluation
    of each plan stays eager (it checks user terms' values)."""


    method: str = choice("tgo", Method)
    weights: Weights = dataclasses.field(default_factory=Weights)
    cost_scale: str = choice("raw", CostScale)
    margin_scale: float = number(1.0, ge=0)
    spread: str = choice("std", Spread)
    min_margin: float = number(0.03, gt=0)
    chomp_margin: float = number(0.05, gt=0)
    k_w1: float = number(1.0, gt=0)
    k_w2: float = number(3.0, ge=0)
    metric_normalize: bool = flag(True)
    metric_floor: float = number(0.01, gt=0, le=1)
    step: str = choice("lm", Step)
    iterations: int = count(200)
    damping: float = number(1.0, gt=0)
    min_damping: float = number(1e-6, gt=0)
    max_damping: float = number(1e10, gt=0)
    accept_ratio: float = number(1e-4, ge=0, lt=1)
    step_size: float = number(1.0, gt=0)
    max_step_size: float = number(1.0, gt=0)
    step_growth: float = number(2.0, ge=1)
    backtrack: float = number(0.5, gt=0, lt=1)
    max_backtracks: int = count(12, low=1)
    armijo: float = number(1e-4, ge=0)
    tolerance: float = number(1e-6, ge=0)
    gradient_tolerance: float = number(1e-4, ge=0)
    cost_floor: float = number(1e-6, ge=0)
    subsamples: int = count(4, low=1)
    check_resolution: int = count(10, low=1)
    gradient: str = choice("exact", GradientSource)
    limit_iterations: int = count(10)
    trials_per_round: int = count(1, low=1)
    compile: bool = flag(False)

    def __post_init__(self):
        self.weights = _weights(self.weights)
        check_fields(self, "planner config")
        check_combinations(self, "planner config")

    def to_mapping(self, changed_only: bool = False) -> dict:
        """The settings as plain values (modes as their strings, weights as a mapping), which
        :meth:`from_mapping` reads back exactly. ``changed_only``: the method, cost scale and
        weights, and only those other settings that differ from their defaults."""
        ref = PlannerConfig() if changed_only else None
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if ref is not None and f.name not in ("method", "cost_scale", "weights") and v == getattr(ref, f.name):
                continue
            out[f.name] = ({k: float(x) for k, x in dataclasses.asdict(v).items()} if isinstance(v, Weights)
                           else v.value if isinstance(v, enum.Enum) else v)
        return out

    def to_yaml(self, header: str = "", changed_only: bool = True) -> str:
        """:meth:`to_mapping` as the YAML that ``tgo plan --config`` reads (floats written so that
        they read back exactly), below ``header`` as comment lines."""
        import yaml

        lines = [f"# {line}".rstrip() for line in header.splitlines()]
        body = yaml.safe_dump(self.to_mapping(changed_only), sort_keys=False, default_flow_style=None)
        return "\n".join(lines + [body]).rstrip() + "\n"

    @classmethod
    def from_mapping(cls, values: Mapping) -> "PlannerConfig":
        """A config from a mapping of field names (e.g. a YAML file's); an unknown name raises."""
        names = [f.name for f in dataclasses.fields(cls)]
        for key in values:
            if key not in names:
                raise ValueError(f"planner config: unknown setting '{key}', expected one of {sorted(names)}")
        return cls(**values)


def check_combinations(cfg, what: str) -> None:
    """The settings that constrain one another, on ``cfg``: a :class:`PlannerConfig` or a Hydra
    schema with some of its fields (each rule applies where all of its fields are present), after
    its fields' own checks. Raises ``ValueError("what: ...")``."""
    def has(*names):
        return all(hasattr(cfg, name) for name in names)

    if (has("step", "gradient") and Step.resolve(cfg.step) is Step.LM
            and GradientSource.resolve(cfg.gradient) is GradientSource.FUNCTIONAL):
        raise ValueError(f"{what}: step 'lm' with gradient 'functional': the LM step's model, its acceptance test and "
                         "its convergence test need the gradient of the cost, and the functional gradient (eqs. 17, 25) "
                         "is not one; the paper's functional gradient belongs to the covariant step (eq. 30): use step "
                         "'covariant' with gradient 'functional', or step 'lm' with gradient 'exact'")
    if has("min_damping", "damping", "max_damping") and not cfg.min_damping <= cfg.damping <= cfg.max_damping:
        raise ValueError(f"{what}: expected min_damping <= damping <= max_damping, got "
                         f"{cfg.min_damping:g}, {cfg.damping:g}, {cfg.max_damping:g}")
    if has("step_size", "max_step_size") and not cfg.step_size <= cfg.max_step_size:
        raise ValueError(f"{what}: expected step_size <= max_step_size, got {cfg.step_size:g} > {cfg.max_step_size:g}")


def _weights(value) -> Weights:
    """``PlannerConfig.weights`` as given (Weights, 4 numbers or a mapping of them) as Weights."""
    if isinstance(value, Weights):
        try:  # checked again: a Weights' fields may have been set after it was built
            check_fields(value, "weights")
        except ValueError as exc:
            raise ValueError(f"planner config: {exc}") from None
        return value
    items = list(value.values()) if isinstance(value, Mapping) else value if isinstance(value, (list, tuple)) else None
    if items is None or not all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in items):
        raise ValueError(f"planner config: expected weights as Weights, 4 numbers or a mapping of them, got {value!r}")
    try:
        return Weights.from_mapping(value) if isinstance(value, Mapping) else Weights.from_sequence(value)
    except ValueError as exc:
        raise ValueError(f"planner config: {exc}") from None
