"""The optimizer's passes: the Levenberg–Marquardt trial and the covariant iteration with its
line search, the joint-limit correction and the convergence test they share, and the
per-problem state they update.

:class:`Steps` is the base class of :class:`tgo.Planner`: its methods read the planner's
``config`` and ``robot`` and evaluate through its ``_loop_evaluate``. A pass works on the
problems ``idx`` still running and writes their rows of the :class:`State`.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from tgo.linalg.banded import BandedCholesky
from tgo.linalg.block_banded import BlockBandedCholesky
from tgo.linalg.band_storage import block_banded_matvec
from tgo.linalg.band_storage import add_bands
from tgo.optim.plan_result import RUNNING, PlanStatus
from tgo.optim.planner_config import GradientSource
from tgo.optim.problem import Problem

__all__ = ["Steps", "State"]


class Steps:
    """The passes of the optimizer loop (see :meth:`tgo.Planner.plan`)."""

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

    def _tolerance_scale(self, C: Tensor) -> Tensor:
        """What the tolerances are relative to: max(|C|, ``cost_floor``) (B,)."""
        return C.abs().clamp_min(self.config.cost_floor)

    def _converged(self, C: Tensor, gm: Tensor, decrease: Tensor) -> Tensor:
        """The convergence criterion (see :class:`PlannerConfig`) for cost C, gᵀM⁻¹g and the
        last (actual or predicted) decrease."""
        cfg, scale = self.config, self._tolerance_scale(C)
        return (gm <= cfg.gradient_tolerance * scale) & (decrease <= cfg.tolerance * scale)

    # ------------------------------------------------------------------ the covariant step (eq. 30)
    def _iterate(self, problem: Problem, traj, C, vals, g, eta):
        """One covariant step with a backtracking line search for a batch of problems.
        Returns the new (traj, C, vals, g), which problems stepped, the accepted (or last
        tried) step sizes, which problems met a non-finite trial cost, which met one in every
        trial they made, the first-order decrease η·gᵀM⁻¹g predicted for the last trial of the
        problems that did not step, and the cost evaluations per problem.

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
        some_finite = torch.zeros_like(pending)  # a trial before the taken one (or any, if none is taken) was finite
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
            some_finite = some_finite.index_put((p,), some_finite[p] | (seen & finite).any(1))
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
        return new, stepped, trial, nonfinite, nonfinite & ~some_finite, predicted, evaluations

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


    def _covariant_pass(self, problem: Problem, s: "State", idx: Tensor) -> None:
        """One covariant iteration (eq. 30 with its line search) of the problems ``idx``."""
        cfg = self.config
        C0 = s.C[idx]
        new, stepped, trial, nonfinite, every_nonfinite, predicted, evaluations = self._iterate(
            problem, s.traj[idx], C0, s.vals[idx], s.g[idx], s.step[idx])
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
        status = torch.where(~stepped, torch.where(every_nonfinite, torch.full_like(status, PlanStatus.BACKED_OFF),
                                                   torch.full_like(status, PlanStatus.STALLED)), status)
        status = torch.where(stepped & (s.iterations[idx] >= cfg.iterations), torch.full_like(status, PlanStatus.MAX_ITERATIONS), status)
        status = torch.where(converged, torch.full_like(status, PlanStatus.CONVERGED), status)
        s.status = s.status.index_put((idx,), status)

    def _lm_pass(self, problem: Problem, s: "State", idx: Tensor) -> None:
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
        if bool(((decrease <= cfg.tolerance * self._tolerance_scale(C)) & torch.isinf(gm)).any()):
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
        # every trial of the current rejection streak non-finite (false once a finite one is rejected)
        streak_nonfinite = ~accept & nonfinite & ((rejected == 1) | s.rejected_nonfinite[idx])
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
class State:
    """The optimizer's per-problem state (B,...) between passes. ``step`` is μ (LM) or η
    (covariant); ``growth`` is the LM damping's next increase factor ν; ``rejected`` counts the
    LM trials rejected in a row and ``rejected_nonfinite`` says whether every one of them met a
    NaN or inf; ``backed_off`` whether any trial of the plan did."""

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

