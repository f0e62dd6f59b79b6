"""What a plan returns: :class:`PlanResult`, a dataclass of batched tensors, and the status
codes of :class:`PlanStatus` that say how each problem's optimization ended.

Example::

    result = planner.plan(init, scene, guide)            # a batch of B problems
    result.trajectory, result.cost[:, -1]                 # (B, N, D), (B,) final weighted cost
    result.status_names, result.converged                 # ['converged', ...], (B,) bool
    result[0].term_costs["obs"]                                # problem 0's obstacle-term history (1, T+1)
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Sequence

import torch
from torch import Tensor

__all__ = ["PlanStatus", "PlanResult", "RUNNING"]


class PlanStatus(enum.IntEnum):
    """How a plan ended (``PlanResult.status`` holds these codes per problem)."""

    CONVERGED = 0  # the convergence criterion holds (see PlannerConfig: tolerance, gradient_tolerance)
    STALLED = 1  # no acceptable step: max_backtracks trials in a row rejected, or the damping hit max_damping
    MAX_ITERATIONS = 2  # still improving when the iteration budget ran out
    # stalled on non-finite values: every trial of the final rejection streak (LM trials rejected
    # in a row, or the last line search) was NaN or inf, or the initial gradient was
    BACKED_OFF = 3


RUNNING = -1  # internal status of a problem still optimizing


@dataclasses.dataclass
class PlanResult:
    """Batched planner output. Histories are (B, T+1) with T the passes of the loop (an
    iteration of the covariant step, or one trial of the LM step); a problem that stopped
    earlier repeats its last value."""

    trajectory: Tensor  # (B, N, D)
    initial: Tensor  # (B, N, D) what was optimized from: the given initial trajectory, limit-projected
    cost: Tensor  # (B, T+1) weighted total
    term_costs: dict[str, Tensor]  # term name -> (B, T+1), unweighted
    iterations: Tensor  # (B,) accepted steps
    status: Tensor  # (B,) PlanStatus codes
    collision_free: Tensor  # (B,) by the dense check
    min_clearance: Tensor  # (B,) metres, dense check (negative = penetration)
    within_limits: Tensor  # (B,)
    method: str = "tgo"
    history: Tensor | None = None  # (B, T+1, N, D) trajectories per pass, if recorded
    # (B,) a trial step met a NaN or inf cost or gradient and was backed off: ``trajectory`` is
    # then the best finite one the optimizer reached (never NaN). Whatever the status: a plan that
    # rejected a NaN trial and went on may still converge, stall or reach the iteration cap;
    # ``status`` is BACKED_OFF only where non-finite values alone stopped it
    backed_off: Tensor | None = None
    evaluations: Tensor | None = None  # (B,) cost evaluations, the initial one included
    weights: Tensor | None = None  # (B, T) the weight of every term of ``costs`` (0 where the method has no such term)
    # (B, T) the weights as given to ``plan`` (or the config's), before ``cost_scale``'s factors:
    # ``weights`` is these times the factors (the same for ``cost_scale: raw``)
    given_weights: Tensor | None = None

    @property
    def converged(self) -> Tensor:
        """(B,) bool: ended by the convergence criterion (never a stall or the iteration cap)."""
        return self.status == PlanStatus.CONVERGED

    def term_weights(self, b: int = 0, given: bool = False) -> dict[str, float]:
        """The weight of every term of ``costs`` in problem ``b`` (empty if unknown): the one the
        planner applied, or (``given``) the one given before ``cost_scale``'s factors."""
        w = self.given_weights if given else self.weights
        if w is None:
            return {}
        return {k: float(v) for k, v in zip(self.term_costs, w[b].tolist())}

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
            term_costs={k: torch.cat([pad(p.term_costs[k]) for p in parts], 0) for k in parts[0].term_costs},
            iterations=cat("iterations"), status=cat("status"), collision_free=cat("collision_free"),
            min_clearance=cat("min_clearance"), within_limits=cat("within_limits"), method=parts[0].method,
            history=cat("history", True), backed_off=cat("backed_off"), evaluations=cat("evaluations"),
            weights=cat("weights"), given_weights=cat("given_weights"),
        )

    def __getitem__(self, b: int) -> "PlanResult":
        pick = lambda t: None if t is None else t[b : b + 1]
        return PlanResult(
            pick(self.trajectory), pick(self.initial), pick(self.cost), {k: pick(v) for k, v in self.term_costs.items()},
            pick(self.iterations), pick(self.status), pick(self.collision_free), pick(self.min_clearance),
            pick(self.within_limits), self.method, pick(self.history), pick(self.backed_off), pick(self.evaluations),
            pick(self.weights), pick(self.given_weights),
        )
