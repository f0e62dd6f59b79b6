"""Several initial trajectories per problem, optimized together in one batched plan.

:func:`plan_multistart` expands a batch of B problems into B·S seeds (seed-major inside each
problem: row ``b·S + s`` of the expanded batch is seed ``s`` of problem ``b``), plans all of them
with one :meth:`tgo.Planner.plan` call and keeps, per problem, the best feasible seed.

The seeds are smooth perturbations of a base trajectory that vanish at the fixed start and goal:
white noise z over the interior waypoints mapped through the planner's own metric inverse,
δ = M⁻¹z (``planner.metric(...).solve``, the banded Cholesky the optimizer uses; for CHOMP or
without a guide M = KᵀK/dt, whose inverse is a discrete Green's function, so δ is twice-integrated
noise pinned to zero at both ends). Every (problem, seed, joint) column of δ is then scaled so its
largest magnitude is ``scale`` radians, and the perturbed trajectory is clamped into the joint
limits.

Example::

    import torch, tgo
    from tgo.optim.multistart import plan_multistart
    robot = tgo.Robot.builtin("planar3")
    planner = tgo.Planner(robot, tgo.PlannerConfig(method="chomp", iterations=100))
    init = torch.stack([torch.linspace(0.3, 1.8, 40), torch.full((40,), 0.6), torch.full((40,), 0.3)], -1)[None].double()
    scene = tgo.Scene.spheres(torch.tensor([[0.6, 0.9]], dtype=torch.float64), torch.tensor([0.15], dtype=torch.float64))
    res = plan_multistart(planner, init, scene, seeds=8, generator=torch.Generator().manual_seed(0))
    res.trajectory, res.feasible, res.best_seed          # (1, 40, 3), (1,), (1,)
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from tgo.optim.planner import Planner
from tgo.optim.plan_result import PlanResult
from tgo.optim.problem import take_guide, take_weights
from tgo.scene.scene import Scene

__all__ = ["MultiStartResult", "plan_multistart", "multistart_initial", "smooth_perturbations", "demo_base", "MODES"]

MODES = ("perturb", "demos")


@dataclasses.dataclass
class MultiStartResult:
    """The best seed per problem and the full batched result.

    ``feasible`` means collision free (dense check) and within the joint limits; ``cost`` is
    the chosen seed's final weighted total cost. ``all`` is the planner's result for the B·S
    expanded batch (row b·S + s = seed s of problem b; ``all.initial`` holds the seeds)."""

    trajectory: Tensor  # (B, N, D)
    best_seed: Tensor  # (B,) long
    feasible: Tensor  # (B,) bool
    num_feasible: Tensor  # (B,) long
    cost: Tensor  # (B,)
    all: PlanResult | None  # batch B·S (None when planned in rounds, see check_every)
    seeds: int
    iterations_run: int = 0

    def index(self, b: int, s: int) -> int:
        """Row of seed ``s`` of problem ``b`` in :attr:`all`."""
        return b * self.seeds + s


def smooth_perturbations(planner: Planner, base: Tensor, seeds: int, scale=0.3, guide=None,
                         generator: torch.Generator | None = None) -> Tensor:
    """Perturbations δ (B, S, N, D) of the base trajectories (B, N, D): δ[:, 0] = 0 and, for
    s ≥ 1, δ[:, s] = M⁻¹z with z ~ N(0, I) over the interior waypoints and M the planner's metric
    (:meth:`tgo.Planner.metric` with ``guide``), each (problem, seed, joint) column scaled to a
    largest magnitude of ``scale`` (radians; a float or a (D,) tensor). Rows 0 and N−1 are exactly
    zero. One banded solve for all seeds and joints; the noise is drawn on ``base``'s device and
    dtype (a ``generator`` must live on that device)."""
    B, N, D = base.shape
    S = int(seeds)
    delta = base.new_zeros(B, S, N, D)
    if S <= 1:
        return delta
    z = torch.randn(B, N - 2, (S - 1) * D, generator=generator, dtype=base.dtype, device=base.device)
    chol = planner.metric(guide, B, N, base)
    d = chol.solve(z).reshape(B, N - 2, S - 1, D).permute(0, 2, 1, 3)  # (B, S-1, n, D)
    peak = d.abs().amax(2, keepdim=True).clamp_min(torch.finfo(base.dtype).tiny)
    s = torch.as_tensor(scale, dtype=base.dtype, device=base.device)
    if s.ndim > 1 or (s.ndim == 1 and s.numel() not in (1, D)) or not torch.isfinite(s).all() or (s < 0).any():
        raise ValueError(f"multistart: expected scale >= 0 as a float or ({D},) tensor, got {scale!r}")
    delta[:, 1:, 1:-1] = d / peak * s
    return delta


def demo_base(init: Tensor, mean_q: Tensor) -> Tensor:
    """``mean_q`` (batch 1 or B, e.g. a guide's conditional mean) with a linear correction
    (1 − s)·(init₀ − mean₀) + s·(init_N − mean_N) over normalized time s, so rows 0 and N−1 are
    exactly ``init``'s (B, N, D)."""
    mean_q = mean_q.to(init)
    B, N, _ = init.shape
    if mean_q.shape[1:] != init.shape[1:] or mean_q.shape[0] not in (1, B):
        raise ValueError(f"multistart: expected guide.mean_q of shape (1 or {B}, {N}, {init.shape[2]}), got {tuple(mean_q.shape)}")
    mean_q = mean_q.expand(B, -1, -1)
    s = torch.linspace(0.0, 1.0, N, dtype=init.dtype, device=init.device)[None, :, None]
    base = mean_q + (1 - s) * (init[:, :1] - mean_q[:, :1]) + s * (init[:, -1:] - mean_q[:, -1:])
    base[:, 0], base[:, -1] = init[:, 0], init[:, -1]  # exact, not up to round-off
    return base


def multistart_initial(planner: Planner, init: Tensor, guide=None, seeds: int = 8, scale=0.3,
                       generator: torch.Generator | None = None, mode: str = "perturb") -> Tensor:
    """The B·S initial trajectories (B·S, N, D) of :func:`plan_multistart` (row b·S + s).

    ``mode="perturb"``: base = ``init``. ``mode="demos"``: base = ``guide.mean_q`` with a linear
    correction that moves its first and last rows onto ``init``'s start and goal (no change where
    they coincide). Seed 0 is the base itself; seeds 1..S−1 add :func:`smooth_perturbations`.

    About "demos": a :class:`tgo.ConditionalDistribution` holds task-space statistics only (end
    effector and body spheres: ``cov_ee``, ``var_max_ee``, ...) and the mean joint trajectory
    ``mean_q``; there is no joint-space covariance to scale the perturbations by. So "demos" is
    ``mean_q`` plus the same smooth perturbation, with one caveat that makes it follow the demo
    spread: the perturbation goes through the planner's metric, and for ``method="tgo"`` with a
    guide that metric is KᵀWK with W from eq. 29, small where the demos vary; M⁻¹z is therefore
    larger in the high-variance phases and stiffer where the demos agree. For CHOMP the
    perturbation's shape is the same as in "perturb"."""
    if mode not in MODES:
        raise ValueError(f"multistart: unknown mode '{mode}', expected one of {list(MODES)}")
    if not isinstance(init, Tensor) or init.ndim != 3:
        raise ValueError(f"multistart: expected an initial trajectory (B, N, D), got {getattr(init, 'shape', type(init).__name__)}")
    S = int(seeds)
    if S < 1:
        raise ValueError(f"multistart: expected seeds >= 1, got {seeds}")
    if mode == "demos" and guide is None:
        raise ValueError("multistart: mode 'demos' needs a guide distribution, got None")
    base = init if mode == "perturb" else demo_base(init, guide.mean_q)
    B, N, D = base.shape
    delta = smooth_perturbations(planner, base, S, scale, guide, generator)
    starts = base[:, None] + delta  # (B, S, N, D)
    lo, hi = planner.robot.limits(base)
    starts[:, 1:, 1:-1] = torch.maximum(torch.minimum(starts[:, 1:, 1:-1], hi), lo)  # seed 0 and the ends untouched
    return starts.reshape(B * S, N, D)


def _plan_in_rounds(planner: Planner, starts: Tensor, scene: Scene, guide, weights, B: int, S: int, every: int):
    """Plan the B·S seeds ``every`` iterations at a time; after each round a problem with a
    feasible seed (or whose seeds all converged) stops. Returns trajectories, final costs,
    feasible flags (all (B·S, ...)) and the iterations run."""
    cfg = dataclasses.replace(planner.config, iterations=int(every))
    sub = Planner(planner.robot, cfg)
    traj = starts.clone()
    cost = starts.new_full((B * S,), float("inf"))
    ok = torch.zeros(B * S, dtype=torch.bool, device=starts.device)
    converged = torch.zeros(B * S, dtype=torch.bool, device=starts.device)
    active = torch.ones(B, dtype=torch.bool, device=starts.device)
    problem = torch.arange(B, device=starts.device).repeat_interleave(S)  # problem of every row
    ran = 0
    while ran < planner.config.iterations and bool(active.any()):
        rows = active[problem].nonzero().squeeze(1)
        p = problem[rows]
        res = sub.plan(traj[rows], scene.take(p), take_guide(guide, p, B), take_weights(weights, p, B))
        traj[rows] = res.trajectory
        cost[rows] = res.cost[:, -1]
        ok[rows] = res.collision_free & res.within_limits
        converged[rows] = res.converged & (res.iterations < every)
        ran += int(every)
        done = ok.reshape(B, S).any(1) | converged.reshape(B, S).all(1)
        active = active & ~done
    return traj, cost, ok, ran


def plan_multistart(planner: Planner, init: Tensor, scene: Scene, guide=None, weights=None, seeds: int = 8,
                    scale=0.3, generator: torch.Generator | None = None, mode: str = "perturb",
                    check_every: int | None = None, callback=None) -> MultiStartResult:
    """Plan B problems from S initial trajectories each, in one batched :meth:`Planner.plan` call.

    init (B, N, D): the problems' initial trajectories (rows 0 and N−1 are the start and goal).
    scene: batch B or 1; guide: a ConditionalDistribution of batch B or 1 (or None); weights as
    for :meth:`Planner.plan` ((B, 4) is repeated per seed). seeds: S ≥ 1 (seed 0 is the
    unperturbed base, see :func:`multistart_initial` for ``mode`` and ``scale``).

    Per problem, the chosen seed is the feasible one (collision free by the dense check and within
    limits) with the lowest final cost; if no seed is feasible, the lowest-cost seed, reported with
    ``feasible = False``.

    check_every: plan anytime, ``check_every`` iterations at a time (up to the planner's
    ``iterations``); a problem stops as soon as one of its seeds is feasible (or all converged),
    so easy problems return early. ``all`` is then None and ``iterations_run`` says how many
    iterations the last active problem ran. callback: passed to :meth:`Planner.plan` (one-call
    mode only), e.g. for a progress bar."""
    starts = multistart_initial(planner, init, guide, seeds, scale, generator, mode)
    B, N, D = init.shape
    S = int(seeds)
    if scene.batch_size not in (1, B):
        raise ValueError(f"scene: expected a batch of 1 or {B} scenes, got {scene.batch_size}")
    if check_every is not None:
        if int(check_every) < 1:
            raise ValueError(f"multistart: expected check_every >= 1, got {check_every}")
        traj_all, final, ok, ran = _plan_in_rounds(planner, starts, scene, guide, weights, B, S, check_every)
        res = None
    else:
        p = torch.arange(B, device=init.device).repeat_interleave(S)  # problem of every row
        res = planner.plan(starts, scene.take(p), take_guide(guide, p, B), take_weights(weights, p, B),
                           callback=callback)
        traj_all, final, ok = res.trajectory, res.cost[:, -1], res.collision_free & res.within_limits
        ran = int(res.cost.shape[1] - 1)
    final = final.reshape(B, S)
    ok = ok.reshape(B, S)
    inf = torch.full_like(final, float("inf"))
    best_ok = torch.where(ok, final, inf).argmin(1)
    best_any = torch.where(torch.isnan(final), inf, final).argmin(1)
    any_ok = ok.any(1)
    best = torch.where(any_ok, best_ok, best_any)
    pick = torch.arange(B, device=best.device) * S + best
    return MultiStartResult(
        trajectory=traj_all[pick],
        best_seed=best,
        feasible=any_ok,
        num_feasible=ok.sum(1),
        cost=final.gather(1, best[:, None]).squeeze(1),
        all=res,
        seeds=S,
        iterations_run=ran,
    )
