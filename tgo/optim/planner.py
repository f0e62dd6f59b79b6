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

import numbers
from typing import Sequence

import torch
from torch import Tensor

from tgo.linalg.banded import BandedCholesky
from tgo.scene.collision_check import collision_check
from tgo.optim.cost_term import CostTerm, TrajectoryKinematics, zero_ends
from tgo.optim.costs import DemonstrationCost, ManipulabilityCost, ObstacleCost, SmoothnessCost
from tgo.linalg.band_storage import add_bands
from tgo.optim.evaluation import Evaluation, check_term_shapes, check_term_values, compiled_or_none
from tgo.optim.metric import metric_band, metric_weights
from tgo.optim.plan_result import RUNNING, PlanResult, PlanStatus
from tgo.optim.planner_config import TERM_NAMES, CostScale, GradientSource, Method, PlannerConfig, Spread, Step, Weights
from tgo.optim.problem import Problem, check_guide_batch, check_guide_robot
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.optim.iterations import State, Steps
from tgo.core.trajectory import straight_line

__all__ = ["Planner", "PROBLEM_SETTINGS"]

# continuous settings that enter a problem's set-up (its margins and its metric), not the loop:
# ``Planner.plan(settings=...)`` takes per-problem values of these, so that problems with
# different margins or metrics are planned in one batched call (the tuner's candidates)
PROBLEM_SETTINGS = ("margin_scale", "min_margin", "chomp_margin", "k_w1", "k_w2", "metric_floor")


class Planner(Steps):
    """tgo or CHOMP, by ``config.method``, on one robot. :meth:`plan` takes a batch.

    ``terms``: cost terms of one's own (:class:`tgo.CostTerm` protocol), added to the four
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
                                 f"(tgo.CostTerm), got {type(term).__name__}")
            if name in names:
                raise ValueError(f"cost term '{name}': the name is taken, expected one distinct from {names}")
            weight = getattr(term, "weight", None)
            if isinstance(weight, bool) or not isinstance(weight, numbers.Real) or not weight >= 0:
                raise ValueError(f"cost term '{name}': expected a finite weight >= 0, got {weight!r}")
            names.append(name)
        self.term_names = tuple(names)
        self._traces = True  # False where compile: true, but this planner's evaluation does not trace as one graph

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
        check_guide_robot(guide, r)

    def _settings(self, settings, B: int, like: Tensor) -> dict:
        """Every problem setting (:data:`PROBLEM_SETTINGS`): the config's float, or per problem
        (B, 1) where ``settings`` gives one ((B,), (1,) or a number), checked as the config checks it."""
        out = {name: getattr(self.config, name) for name in PROBLEM_SETTINGS}
        if not settings:
            return out
        unknown = sorted(set(settings) - set(PROBLEM_SETTINGS))
        if unknown:
            raise ValueError(f"settings: unknown problem setting(s) {unknown}, expected some of {list(PROBLEM_SETTINGS)}")
        for name, value in settings.items():
            v = torch.as_tensor(value, dtype=like.dtype, device=like.device).reshape(-1)
            if v.numel() not in (1, B):
                raise ValueError(f"settings: expected {name} as a number or ({B},) per problem, got {tuple(v.shape)}")
            for x in {float(x) for x in v.tolist()}:  # the config's own check of every distinct value
                PlannerConfig(**{name: x})
            out[name] = v.expand(B)[:, None]
        return out

    def _margins(self, guide, like: Tensor, s: dict) -> Tensor | float:
        cfg = self.config
        if cfg.method is Method.CHOMP or guide is None:
            m = s["chomp_margin"] if cfg.method is Method.CHOMP else s["min_margin"]
            return m[..., None] if isinstance(m, Tensor) else m  # (B, 1, 1) per problem
        sigma = self._sigma(guide.var_max_body.to(like))  # (B, N, U)
        scale, floor = s["margin_scale"], s["min_margin"]
        scale = scale[..., None] if isinstance(scale, Tensor) else scale
        if isinstance(floor, Tensor):
            return torch.maximum(scale * sigma, floor[..., None])
        return (scale * sigma).clamp_min(floor)

    def _sigma(self, var_max: Tensor) -> Tensor:
        return var_max if self.config.spread is Spread.VARIANCE else var_max.clamp_min(0).sqrt()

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

    def term_weights(self, weights, B: int, like: Tensor) -> Tensor:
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

    def build_terms(self, scene: Scene, guide, like: Tensor, weights: Tensor | None = None,
                    settings=None) -> list[CostTerm | None]:
        """The cost terms in :attr:`term_names` order: the four built-in ones, then the user's
        (None where a term does not apply, or where ``weights`` (B, T) is zero for every problem).
        ``settings``: per-problem values of :data:`PROBLEM_SETTINGS` (see :meth:`plan`)."""
        r, cfg = self.robot, self.config
        s = self._settings(settings, like.shape[0], like)
        demo = None
        if guide is not None and cfg.method is Method.TGO:
            demo = DemonstrationCost(r, guide.mean_ee.to(like), guide.prec_ee.to(like))
        obs = ObstacleCost(r, scene.to(device=like.device, dtype=like.dtype), self._margins(guide, like, s), cfg.subsamples,
                           gradient="functional" if cfg.gradient is GradientSource.FUNCTIONAL else "exact")
        man = ManipulabilityCost(r, gradient="functional" if cfg.gradient is GradientSource.FUNCTIONAL else "exact") if cfg.method is Method.TGO else None
        terms = [SmoothnessCost(), obs, demo, man, *self.extra_terms]
        if weights is not None:
            used = (weights > 0).any(0).tolist()
            terms = [t if u else None for t, u in zip(terms, used)]
        return terms

    def metric(self, guide, B: int, N: int, like: Tensor, settings=None) -> BandedCholesky:
        """Factor of M over the interior waypoints: KᵀWK/dt (tgo) or KᵀK/dt (CHOMP)."""
        return BandedCholesky(self.metric_band(guide, B, N, like, settings))

    def metric_band(self, guide, B: int, N: int, like: Tensor, settings=None) -> Tensor:
        """M over the interior waypoints in band form (B, 2, N-2) (see :func:`tgo.optim.metric.metric_band`)."""
        cfg = self.config
        if cfg.method is Method.TGO and guide is not None:
            s = self._settings(settings, B, like)
            w = metric_weights(self._sigma(guide.var_max_ee.to(like)), s["k_w1"], s["k_w2"], cfg.metric_normalize,
                               s["metric_floor"])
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
        user term's values (:func:`tgo.optim.evaluation.check_term_values`), and every error names the term."""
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
                check_term_shapes(term, ev, order, B, N, D, tk)
                if check and i >= len(TERM_NAMES):
                    check_term_values(term, ev)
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
        return Evaluation(total, values, zero_ends(jg), curvature)

    def _loop_evaluate(self, traj: Tensor, terms, weights: Tensor, order: int) -> Evaluation:
        """:meth:`evaluate` as the optimizer's loop calls it: compiled with ``compile: true``
        (eager where compilation is unavailable, see :func:`tgo.optim.evaluation.compiled_evaluation`)."""
        if self.config.compile and self._traces:
            ev, self._traces = compiled_or_none(type(self).evaluate, self.compile_key(), self.robot, self, traj, terms,
                                                weights, order)
            if ev is not None:
                return ev
        return self.evaluate(traj, terms, weights, order)

    def compile_key(self) -> tuple:
        """What the compiled evaluation depends on besides the device: the robot (its kinematic
        layout is read as constants) and the settings that change the traced code."""
        cfg = self.config
        return (id(self.robot), cfg.subsamples, cfg.method, cfg.gradient)


    # ------------------------------------------------------------------ the optimizer
    def plan(self, init: Tensor, scene: Scene, guide=None, weights=None, record: bool = False, callback=None,
             settings=None) -> PlanResult:
        """Optimize a batch of trajectories.

        init (B, N, D): initial trajectories; rows 0 and N-1 are the fixed start and goal.
        scene: obstacles, batch B or 1. guide: a :class:`tgo.ConditionalDistribution` over the
        same N waypoints, batch B or 1 (required by ``method: tgo``: the demonstration term, the
        variance-scaled margins and the metric come from it). weights: :class:`Weights`, (4,)
        or (B, 4) for the built-in terms, or (T,) / (B, T) for all of :attr:`term_names`.
        settings: per-problem values of the problem settings (:data:`PROBLEM_SETTINGS`: the
        margins and the metric), a mapping of name to a number or a (B,) tensor, in place of the
        config's. record: keep the trajectory of every pass in ``result.history``. callback: called after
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
        check_guide_batch(guide, B)
        given = self.term_weights(weights, B, like)
        lam = given * self.cost_scales(init, guide)
        terms = self.build_terms(scene, guide, like, lam, settings)
        band = self.metric_band(guide, B, N, like, settings)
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
        state = State(traj, C, vals, g, H, gm, status, backed_off,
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
            term_costs={name: terms_hist[..., i] for i, name in enumerate(self.term_names)},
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
            given_weights=given,
        )
