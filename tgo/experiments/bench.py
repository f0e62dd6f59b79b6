"""The speed benchmarks behind ``scripts/bench.py``.

Every item is measured in one process and one run, and :func:`run` returns one JSON-able dict
with a key per item (units in the key names):

* ``single_plan``: one Panda plan (N waypoints, a fixed number of iterations of the step
  ``step``, all body spheres, ``obstacles`` obstacle spheres): median wall time over ``repeats``;
* ``batched``: the same plan for B problems at once (each with its own obstacles), for every B
  in ``batch_sizes``: waypoint-iterations per second;
* ``pk_ratio``: the same batched plan (B = ``pk_batch``) on the plain pytorch-kinematics path
  (:class:`PkPathRobot`: pk's FK, and pk's ``SerialChain.jacobian`` per body link, which
  recomputes FK, with Jᵀg formed from the materialized per-point Jacobians), as a time ratio;
  also the bare kernel ratio (FK + Jᵀg);
* ``banded_solve``: the planner's banded Cholesky (factor + solve) against a dense solve of the
  same metric, at N = ``banded_n`` and B = ``banded_batch``, with the largest relative difference;
* ``block_banded_solve``: the block-banded Cholesky (block cyclic reduction, factor + solve) of
  normal equations shaped like a second-order step's (``block_banded_n`` waypoints of
  ``block_banded_dof`` joints, block tridiagonal) against dense solves, for every B in
  ``block_banded_batch_sizes``;
* ``kernel_overhead``: the bare kinematics kernel (one FK pass and one Jᵀg over the same
  fine samples) against the time of one planner iteration, for B = ``pk_batch``;
* ``memory``: peak RSS of a fresh process that plans the largest batch, and of this process;
* ``convergence``: time to a converged plan, the LM step against the covariant step on the
  experiments' own problems (:func:`bench_convergence`);
* ``bookshelf``: the MotionBenchMaker bookshelf problems (see :mod:`tgo.benchmarks`).

Timings use ``torch.set_num_threads(threads)``; a quick mode shrinks repeats and sizes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import Tensor

import pytorch_kinematics as pk

from ..banded import BandedCholesky, BlockBandedCholesky, banded_to_dense, block_banded_to_dense
from ..planner import Planner, PlannerConfig, Weights, metric_band
from ..robot import KinematicState, Robot
from ..scene import Scene
from ..trajectory import upsample

__all__ = ["PkPathRobot", "panda_problems", "timeit", "run"]


def timeit(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """Wall times (s) of ``repeats`` calls of ``fn`` after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def _sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


# ---------------------------------------------------------------------------------------------
# the plain pytorch-kinematics path (the baseline of pk_ratio)


class _PkState(KinematicState):
    """A :class:`KinematicState` whose Jᵀg uses pk's per-link ``SerialChain.jacobian``."""

    q: Tensor | None = None

    def vjp(self, point_grads: Tensor) -> Tensor:
        robot: PkPathRobot = self.robot
        q = self.q
        Bf = q.shape[0]
        g = point_grads.reshape(Bf, -1, point_grads.shape[-1])  # (Bf, K, P)
        axes = list(robot.task_axes)
        out = q.new_zeros(Bf, robot.dof)
        pw = self.points_world.transpose(0, 1)  # (Bf, K, 3)
        for link, (serial, cols, points) in robot._serials(q).items():
            J6, T = serial.jacobian(q[:, cols], ret_eef_pose=True)  # FK again, (Bf, 6, d), (Bf, 4, 4)
            r = pw[:, points] - T[:, None, :3, 3]  # (Bf, k, 3) lever from the link origin
            Jv, Jw = J6[:, None, :3], J6[:, None, 3:]  # (Bf, 1, 3, d)
            Jp = Jv + torch.linalg.cross(Jw, r[..., None].expand_as(Jw.expand(-1, len(points), -1, -1)), dim=2)
            Jp = Jp[:, :, axes]  # (Bf, k, P, d): one materialized Jacobian per point
            out[:, cols] += torch.einsum("bkp,bkpd->bd", g[:, points], Jp)
        return out.reshape(*self.batch_shape, -1)


class PkPathRobot(Robot):
    """``robot`` on the plain pytorch-kinematics path: FK by ``chain.forward_kinematics_tensor``
    (float32-parsed constants) and Jacobians by one ``SerialChain`` per body link. For
    benchmarks only; it plans like ``robot`` up to pk's 1e-8 m constant error."""

    def __init__(self, robot: Robot):
        self.__dict__.update(robot.__dict__)
        self._cache = {}
        self._pk_cache: dict = {}
        self._point_links = [robot.end_effector_link, *robot.body.links]

    def _pk(self, like: Tensor):
        key = (like.device, like.dtype)
        if key not in self._pk_cache:
            chain = pk.build_chain_from_urdf(self._urdf).to(dtype=like.dtype, device=like.device)
            base = pk.build_chain_from_urdf(self._urdf)  # SerialChain needs pk's default float32 chain
            serials = {}
            names = self.joint_names
            for link in dict.fromkeys(self._point_links):
                serial = pk.SerialChain(base, link).to(dtype=like.dtype, device=like.device)
                cols = [names.index(j) for j in serial.get_joint_parameter_names()]
                points = [k for k, l in enumerate(self._point_links) if l == link]
                serials[link] = (serial, torch.tensor(cols, device=like.device), torch.tensor(points, device=like.device))
            self._pk_cache[key] = (chain, serials)
        return self._pk_cache[key]

    def _serials(self, like: Tensor) -> dict:
        return self._pk(like)[1]

    def kinematics(self, q: Tensor, validate: bool = True) -> KinematicState:
        if validate:
            self.check_configuration(q)
        c = self._consts(q)
        chain = self._pk(q)[0]
        qf = q.reshape(-1, self.dof)
        T = chain.forward_kinematics_tensor(qf, analytical_grad=False)  # (F, Bf, 4, 4)
        Tp = T[c["point_frame_idx"]]
        pw = (Tp[..., :3, :3] @ c["point_offsets"][:, None, :, None]).squeeze(-1) + Tp[..., :3, 3]
        Td = T[c["dof_frame_idx"]]
        z = (Td[..., :3, :3] @ c["axes"][:, None, :, None]).squeeze(-1)
        pos = pw[..., c["task_axes"]].transpose(0, 1)
        st = _PkState(pos.reshape(*q.shape[:-1], *pos.shape[1:]), z, Td[..., :3, 3], pw, self, q.shape[:-1])
        st.q = qf
        return st


# ---------------------------------------------------------------------------------------------
# problems


def panda_problems(robot: Robot, B: int, N: int, num_obstacles: int, seed: int = 0, dtype=torch.float64,
                   device="cpu") -> tuple[Tensor, Scene]:
    """B straight-line Panda trajectories (B, N, 7) between seeded random configurations, and per
    problem ``num_obstacles`` spheres (r = 4-8 cm) scattered within 15 cm of the arm's path."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.lower, robot.upper
    span = hi - lo
    q0 = lo + span * (0.35 + 0.3 * torch.rand(B, robot.dof, generator=g, dtype=torch.float64))
    q1 = lo + span * (0.35 + 0.3 * torch.rand(B, robot.dof, generator=g, dtype=torch.float64))
    s = torch.linspace(0, 1, N, dtype=torch.float64)[None, :, None]
    init = q0[:, None] + (q1 - q0)[:, None] * s
    pts = robot.kinematics(init).positions[:, :, 1:]  # (B, N, U, 3) body points along the path
    flat = pts.reshape(B, -1, 3)
    pick = torch.randint(0, flat.shape[1], (B, num_obstacles), generator=g)
    centers = torch.gather(flat, 1, pick[..., None].expand(-1, -1, 3))
    centers = centers + 0.15 * (2 * torch.rand(B, num_obstacles, 3, generator=g, dtype=torch.float64) - 1)
    radii = 0.04 + 0.04 * torch.rand(B, num_obstacles, generator=g, dtype=torch.float64)
    scene = Scene.spheres(centers.to(dtype=dtype, device=device), radii.to(dtype=dtype, device=device))
    return init.to(dtype=dtype, device=device), scene


def _planner(cfg, robot: Robot, iterations: int | None = None, trials: int | None = None) -> Planner:
    return Planner(robot, PlannerConfig(
        method=cfg.method, step=cfg.step, weights=Weights(*cfg.weights), iterations=int(iterations or cfg.iterations),
        tolerance=0.0,
        step_size=cfg.step_size, max_backtracks=cfg.max_backtracks, subsamples=cfg.subsamples,
        gradient=cfg.gradient, trials_per_round=int(trials or cfg.get("batched_trials_per_round", 1)),
    ))


# ---------------------------------------------------------------------------------------------
# the items


def _plan_timing(planner: Planner, init: Tensor, scene: Scene, repeats: int, device) -> dict:
    res = {}

    def once():
        res["r"] = planner.plan(init, scene)
        _sync(device)

    times = timeit(once, repeats)
    r = res["r"]
    B, N, _ = init.shape
    iters = float(r.cost.shape[1] - 1)  # iterations the batch ran (problems stop at the cap)
    med = statistics.median(times)
    return {
        "B": B, "N": N, "iterations": iters, "median_ms": 1e3 * med, "min_ms": 1e3 * min(times),
        "repeats": repeats, "ms_per_iteration": 1e3 * med / max(iters, 1.0),
        "waypoint_iters_per_s": B * N * iters / med,
        "collision_free_fraction": float(r.collision_free.double().mean()),
    }


def _kernel(robot: Robot, q: Tensor) -> Callable[[], Tensor]:
    """One FK pass and one Jᵀg over the configurations q (..., D)."""
    g = None

    def run():
        nonlocal g
        st = robot.kinematics(q, validate=False)
        if g is None:
            g = torch.ones_like(st.positions)
        return st.vjp(g)

    return run


def bench_banded(n: int, B: int, D: int, repeats: int, dtype, device) -> dict:
    """The planner's metric solve M⁻¹G (M = KᵀWK/dt over n interior waypoints, G with D columns):
    the banded Cholesky (factored once per plan, then one scan solve per iteration) against dense
    ``torch.linalg.solve`` (one matrix at a time: the batched CPU call can hang, pytorch#142815)
    and against a dense batched Cholesky (factor + ``cholesky_solve``)."""
    gen = torch.Generator().manual_seed(0)
    w = (0.01 + torch.rand(B, n + 2, generator=gen, dtype=torch.float64)).to(dtype=dtype, device=device)
    band = metric_band(w, n + 2)  # the planner's own metric (KᵀWK/dt over the n interior waypoints)
    rhs = torch.randn(B, n, D, generator=gen, dtype=torch.float64).to(dtype=dtype, device=device)
    dense_M = banded_to_dense(band)  # (B, n, n)
    out: dict = {}

    def factor():
        out["chol"] = BandedCholesky(band)
        _sync(device)

    def solve():
        out["x"] = out["chol"].solve(rhs)
        _sync(device)

    def dense_lu():
        out["y"] = torch.stack([torch.linalg.solve(dense_M[b], rhs[b]) for b in range(B)])
        _sync(device)

    def dense_chol():
        out["z"] = torch.cholesky_solve(rhs, torch.linalg.cholesky(dense_M))
        _sync(device)

    t_factor = statistics.median(timeit(factor, repeats))
    t_solve = statistics.median(timeit(solve, repeats))
    t_lu = statistics.median(timeit(dense_lu, max(1, repeats // 2)))
    t_chol = statistics.median(timeit(dense_chol, repeats))

    def rel(a, b):
        return float(((a - b).norm() / b.norm()).item())

    return {
        "N": n, "B": B, "columns": D,
        "banded_factor_ms": 1e3 * t_factor, "banded_solve_ms": 1e3 * t_solve,
        "dense_linalg_solve_ms": 1e3 * t_lu, "dense_cholesky_ms": 1e3 * t_chol,
        "speedup_solve_vs_linalg_solve": t_lu / t_solve,
        "speedup_factor_and_solve_vs_linalg_solve": t_lu / (t_factor + t_solve),
        "speedup_solve_vs_dense_cholesky": t_chol / t_solve,
        "max_rel_diff_vs_linalg_solve": rel(out["x"], out["y"]),
        "max_rel_diff_vs_dense_cholesky": rel(out["x"], out["z"]),
        "banded_rel_residual": rel(dense_M @ out["x"], rhs),
    }


def bench_block_banded(n: int, D: int, batch_sizes, repeats: int, dtype, device) -> dict:
    """Block-tridiagonal SPD systems shaped like a trajectory optimizer's normal equations (n
    waypoints of D joints: a first-difference stencil ⊗ I/dt plus random PSD terms coupling
    neighbouring waypoints, one right-hand side), solved by the block-banded Cholesky (factor +
    solve, ``check=False``) against a dense ``torch.linalg.cholesky`` + ``torch.cholesky_solve``
    and ``torch.linalg.solve`` (one matrix at a time, pytorch#142815) on the same matrices; per B
    the median times, the speed-ups and the largest relative difference to the dense solves."""
    out: dict = {}
    for B in batch_sizes:
        gen = torch.Generator().manual_seed(B)
        dt = 1.0 / (n + 1)
        eye = torch.eye(D, dtype=torch.float64)
        V = 0.3 * torch.randn(B, n, 2, D, 3, generator=gen, dtype=torch.float64)  # per waypoint pair (i, i-1)
        band = torch.zeros(B, 2, n, D, D, dtype=torch.float64)  # (B, b+1, n, D, D), b = 1
        band[:, 0] = 2 / dt * eye + V[:, :, 0] @ V[:, :, 0].mT
        band[:, 0, :-1] += V[:, 1:, 1] @ V[:, 1:, 1].mT
        band[:, 1, 1:] = -1 / dt * eye + V[:, 1:, 0] @ V[:, 1:, 1].mT
        band = band.to(dtype=dtype, device=device)
        rhs = torch.randn(B, n, D, generator=gen, dtype=torch.float64).to(dtype=dtype, device=device)
        dense = block_banded_to_dense(band)  # (B, nD, nD)
        flat = rhs.reshape(B, n * D, 1)
        res: dict = {}

        def factor():
            res["chol"] = BlockBandedCholesky(band, check=False)
            _sync(device)

        def solve():
            res["x"] = res["chol"].solve(rhs)
            _sync(device)

        def factor_solve():
            res["x"] = BlockBandedCholesky(band, check=False).solve(rhs)
            _sync(device)

        def dense_chol():
            res["z"] = torch.cholesky_solve(flat, torch.linalg.cholesky(dense)).reshape(B, n, D)
            _sync(device)

        def dense_lu():
            res["y"] = torch.stack([torch.linalg.solve(dense[b], flat[b]) for b in range(B)]).reshape(B, n, D)
            _sync(device)

        t_factor = statistics.median(timeit(factor, repeats))
        t_solve = statistics.median(timeit(solve, repeats))
        t_block = statistics.median(timeit(factor_solve, repeats))
        t_chol = statistics.median(timeit(dense_chol, repeats))
        t_lu = statistics.median(timeit(dense_lu, max(1, repeats // 2)))

        def rel(a, b):  # largest over the batch of ‖a - b‖ / ‖b‖
            return float(((a - b).flatten(1).norm(dim=1) / b.flatten(1).norm(dim=1)).max())

        out[f"B{B}"] = {
            "B": B, "N": n, "dof": D,
            "block_factor_solve_ms": 1e3 * t_block, "block_factor_ms": 1e3 * t_factor, "block_solve_ms": 1e3 * t_solve,
            "dense_cholesky_ms": 1e3 * t_chol, "dense_linalg_solve_ms": 1e3 * t_lu,
            "speedup_vs_dense_cholesky": t_chol / t_block, "speedup_vs_linalg_solve": t_lu / t_block,
            "max_rel_diff_vs_dense_cholesky": rel(res["x"], res["z"]),
            "max_rel_diff_vs_linalg_solve": rel(res["x"], res["y"]),
            "all_spd": bool(res["chol"].ok.all()),
        }
    return out


def _peak_rss_mb() -> float:
    """Peak resident memory of this process [MB]: the high-water mark of its own address space
    (``VmHWM`` on Linux). ``ru_maxrss`` is not used where ``VmHWM`` exists, because it survives
    ``exec`` and so reports the parent's peak in a freshly spawned interpreter."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB, macOS: bytes


def memory_subprocess(B: int, cfg) -> dict:
    """Peak RSS of a fresh interpreter that plans B Panda problems once."""
    code = (
        "import json,torch,sys\n"
        "from omegaconf import OmegaConf\n"
        "from tgo.experiments import bench\n"
        f"cfg=OmegaConf.create(json.loads({json.dumps(json.dumps(_plain(cfg)))}))\n"
        f"torch.set_num_threads({int(cfg.threads)})\n"
        "import tgo\n"
        "robot=tgo.Robot.builtin('panda')\n"
        f"init,scene=bench.panda_problems(robot,{B},cfg.waypoints,cfg.obstacles,dtype=getattr(torch,cfg.dtype),device=cfg.device)\n"
        "base=bench._peak_rss_mb()\n"
        "bench._planner(cfg,robot,cfg.batched_iterations).plan(init,scene)\n"
        "print(json.dumps({'before_plan_mb':base,'peak_rss_mb':bench._peak_rss_mb()}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        return {"B": B, "error": proc.stderr[-2000:]}
    return {"B": B, **json.loads(proc.stdout.strip().splitlines()[-1])}


def _plain(cfg) -> dict:
    from omegaconf import DictConfig, OmegaConf

    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)
    return dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else dict(cfg)


def _timed_plan(planner: Planner, init: Tensor, scene: Scene, guide, device) -> tuple:
    """One plan and the wall time (s) at every pass of its loop (a callback timestamps them)."""
    stamps = []
    t0 = time.perf_counter()

    def tick(i, cost, active):
        _sync(device)
        stamps.append(time.perf_counter() - t0)

    r = planner.plan(init, scene, guide, callback=tick)
    _sync(device)
    return r, [0.0] + stamps, time.perf_counter() - t0


def convergence_cases(names, dtype, device) -> dict:
    """The problems of the convergence item, by name: the planar experiment's ``early`` and
    ``late`` scenes (one problem each) and ``random`` (its 100 scenes in one batch), and the
    Panda experiment's ``mid`` scene, each with the experiment's own planner settings."""
    from . import disentangle, planar
    from .config import PlanarConfig, compose
    from .disentangle_config import DisentangleConfig

    out = {}
    for name in names:
        if name.startswith("planar_"):
            cfg = compose(PlanarConfig, "planar", {"scene": name.split("_", 1)[1]})
            robot = Robot.builtin(cfg.robot.name)
            _, _, guide, scene, _, init = planar.build_problems(cfg, robot, dtype, device)
        elif name.startswith("panda_"):
            cfg = compose(DisentangleConfig, "disentangle", {"panda_scene": name.split("_", 1)[1]})
            robot = Robot.builtin("panda", finger_opening=cfg.finger_opening)
            g, _, scenes, init = disentangle.build_problems(cfg, robot, dtype, device)
            guide, scene = g.cond.to(device=device), scenes[0].scene.to(device=device, dtype=dtype)
        else:
            raise ValueError(f"bench: unknown convergence case '{name}', expected planar_<scene> or panda_<scene>")
        out[name] = (cfg, robot, guide, scene, init)
    return out


def bench_convergence(cases: dict, methods, covariant_iterations: int, repeats: int, device) -> dict:
    """Time to a converged plan: the LM step against the paper's covariant step (eq. 30) on the
    same problems, with the same cost, settings and stopping criterion. For each case and
    method: median wall time of the LM plan over ``repeats``, one covariant plan with a budget
    of ``covariant_iterations``, their statuses, iterations, evaluations and final costs, the
    speed-up (covariant time / LM time), the final-cost ratio, and the time the covariant step
    took to come within 1 % of the LM plan's final cost (None if it never did)."""
    from .config import planner_config

    results: dict = {}
    for name, (cfg, robot, guide, scene, init) in cases.items():
        for method in methods:
            base = planner_config(cfg, method)
            row = {"B": int(init.shape[0]), "N": int(init.shape[1]), "dof": int(init.shape[2])}
            lm_times = []
            for _ in range(repeats):
                lm, _, wall = _timed_plan(Planner(robot, dataclasses.replace(base, step="lm")), init, scene, guide, device)
                lm_times.append(wall)
            cov, stamps, cov_wall = _timed_plan(Planner(robot, dataclasses.replace(base, step="covariant", iterations=covariant_iterations)),
                                                init, scene, guide, device)
            c_lm, c_cov = lm.cost[:, -1].double(), cov.cost.double()  # (B,), (B, T+1)
            within = (c_cov.sum(0) <= 1.01 * c_lm.sum()).nonzero()  # the batch's total cost, pass by pass
            reach = float(stamps[int(within[0])]) if within.numel() else None
            for step, r, t in (("lm", lm, statistics.median(lm_times)), ("covariant", cov, cov_wall)):
                names = r.status_names
                row[step] = {
                    "time_s": t, "status_counts": {s: names.count(s) for s in sorted(set(names))},
                    "iterations_median": float(r.iterations.double().median()), "iterations_max": int(r.iterations.max()),
                    "evaluations_median": float(r.evaluations.double().median()),
                    "final_cost_sum": float(r.cost[:, -1].double().sum()),
                    "collision_free_fraction": float(r.collision_free.double().mean()),
                }
            row["lm"]["repeats"] = repeats
            row["covariant"]["budget_iterations"] = covariant_iterations
            row["speedup"] = cov_wall / row["lm"]["time_s"]
            row["final_cost_ratio_covariant_over_lm"] = row["covariant"]["final_cost_sum"] / row["lm"]["final_cost_sum"]
            row["covariant_time_to_within_1pct_of_lm_s"] = reach
            row["speedup_to_within_1pct"] = None if reach is None else reach / row["lm"]["time_s"]
            results[f"{name}_{method}"] = row
    return results


def evaluation_cases(specs, dtype, device) -> dict:
    """The problems of the evaluation item: ``planar_B<B>_N<N>`` (the planar experiment's demos
    resampled to N waypoints, the demo mean perturbed per problem, one 0.1 m circle per problem
    on the mean path, tgo with its 4 sub-samples) and ``panda_B<B>_N<N>`` (the throughput
    items' Panda problems: every body sphere, ``obstacles`` spheres each, CHOMP, 1 sub-sample)."""
    from . import planar
    from .config import PlanarConfig, compose, planner_config

    out = {}
    for spec in specs:
        kind, B, N = str(spec["robot"]), int(spec["B"]), int(spec["N"])
        g = torch.Generator().manual_seed(B * 1000 + N)
        if kind == "planar":
            cfg = compose(PlanarConfig, "planar", overrides={"waypoints": N})
            robot = Robot.builtin("planar3")
            _, _, guide = planar.load_guide(cfg, robot, dtype, device)
            mean = guide.mean_ee[0]
            phase = torch.randint(N // 5, N - N // 5, (B,), generator=g)
            scene = Scene.spheres(mean[phase][:, None], torch.full((B, 1), 0.1, dtype=dtype, device=device))
            init = guide.mean_q.expand(B, -1, -1).clone()
            noise = 0.05 * torch.randn(B, N - 2, robot.dof, generator=g, dtype=dtype).to(device)
            init[:, 1:-1] += noise
            planner = Planner(robot, planner_config(cfg, "tgo"))
        elif kind == "panda":
            robot = Robot.builtin("panda")
            init, scene = panda_problems(robot, B, N, int(spec.get("obstacles", 20)), seed=B, dtype=dtype, device=device)
            guide = None
            planner = Planner(robot, PlannerConfig(method="chomp", weights=[1.0, 1000.0, 0.0, 0.0], subsamples=1))
        else:
            raise ValueError(f"bench: unknown evaluation robot '{kind}', expected planar or panda")
        out[f"{kind}_B{B}_N{N}"] = (planner, init, scene, guide)
    return out


def bench_evaluation(cases: dict, order: int, repeats: int, device) -> dict:
    """One cost evaluation of the optimizer's loop (cost, gradient and, for order 2, the LM
    curvature), eager and compiled (``compile: true``: one graph), against two floors on the
    same data: the bare kernel (one FK pass and one Jᵀg over the fine samples) and a bare
    streaming pass (one read and one write of a tensor as large as the fine body points'
    positions and gradients together). The compiled evaluation is shared by all cases, so the
    first case pays the compile, and a later one only where dynamo recompiles (a change from
    B = 1 to a batch, another robot); ``first_call_s`` is each case's first compiled call."""
    from ..costs import TrajectoryKinematics
    from ..planner import compiled_evaluation

    results: dict = {}
    for name, (planner, init, scene, guide) in cases.items():
        fn = compiled_evaluation(planner, device)
        if fn is None:
            results[name] = {"skipped": "compiling failed on this device (see the warning)"}
            continue
        B = init.shape[0]
        lam = planner._weights(None, B, init)
        terms = planner.build_terms(scene, guide, init, lam)
        S = planner.config.subsamples

        def eager():
            out = planner.evaluate(init, terms, lam, order)
            _sync(device)
            return out

        def compiled():
            out = fn(planner, init, terms, lam, order)
            _sync(device)
            return out

        fine = TrajectoryKinematics.compute(planner.robot, init, S).state
        points = fine.positions
        src = torch.ones(2 * points.numel(), dtype=init.dtype, device=init.device)
        dst = torch.empty_like(src)

        def stream():
            torch.add(src, 1.0, out=dst)
            _sync(device)

        q_fine = upsample(init, S)
        reps = repeats if B <= 64 else max(3, repeats // 3)
        row = {"B": int(B), "N": int(init.shape[1]), "dof": int(init.shape[2]), "subsamples": int(S),
               "fine_points": int(points.shape[1] * points.shape[2]), "order": order}
        row["eager_ms"] = 1e3 * statistics.median(timeit(eager, reps))
        t = time.perf_counter()
        got = compiled()
        row["first_call_s"] = time.perf_counter() - t
        ref = eager()
        row["max_rel_diff"] = max(float((a - b).abs().max() / b.abs().max().clamp_min(1e-300))
                                  for a, b in zip(got, ref) if b is not None)
        row["compiled_ms"] = 1e3 * statistics.median(timeit(compiled, reps))
        row["kernel_ms"] = 1e3 * statistics.median(timeit(_kernel(planner.robot, q_fine), reps))
        row["stream_ms"] = 1e3 * statistics.median(timeit(stream, reps))
        row["stream_mb"] = 2 * src.numel() * src.element_size() / 2**20
        row["compiled_over_eager"] = row["compiled_ms"] / row["eager_ms"]
        row["eager_over_kernel"] = row["eager_ms"] / row["kernel_ms"]
        row["compiled_over_kernel"] = row["compiled_ms"] / row["kernel_ms"]
        row["eager_over_stream"] = row["eager_ms"] / row["stream_ms"]
        row["compiled_over_stream"] = row["compiled_ms"] / row["stream_ms"]
        results[name] = row
    return results


def bench_broad_phase(spec, repeats: int, dtype, device) -> dict:
    """One order-2 evaluation of a Panda CHOMP problem (B = 1) against large point clouds, with
    the scene's plain search (every body point against every obstacle sphere) and with the grid
    of :mod:`tgo.broadphase`: a floor scan around the robot (``table`` m, voxel ``voxel``), and the CLI
    example's two clouds (can and box), where the grid declines (too compact to save work)."""
    from .. import broadphase
    from ..pointcloud import load_point_cloud

    robot = Robot.builtin("panda")
    init, _ = panda_problems(robot, 1, int(spec.waypoints), 0, dtype=dtype, device=device)
    planner = Planner(robot, PlannerConfig(method="chomp", weights=[1.0, 1000.0, 0.0, 0.0], subsamples=int(spec.subsamples)))
    lam = planner._weights(None, 1, init)
    (lx, ly), v = spec.table, float(spec.voxel)
    grid = torch.stack(torch.meshgrid(torch.arange(-lx / 2, lx / 2, v), torch.arange(-ly / 2, ly / 2, v), indexing="ij"), -1).reshape(-1, 2)
    table = torch.cat([grid, torch.zeros(len(grid), 1)], 1).to(dtype)
    data = Path(__file__).resolve().parents[1] / "data"
    clouds = [torch.as_tensor(load_point_cloud(data / f), dtype=dtype) for f in spec.clouds]
    scenes = {"table": Scene.from_points(table, v), "cli_clouds": Scene.from_points(torch.cat(clouds), 0.02)}
    out = {}
    for name, scene in scenes.items():
        scene = scene.to(device=device, dtype=dtype)
        row = {"obstacle_spheres": int(scene.primitives["sphere"]["valid"].shape[1])}
        for mode in ("plain", "grid"):
            with contextlib.nullcontext() if mode == "grid" else broadphase.plain_search():
                terms = planner.build_terms(scene, None, init, lam)
            sph = terms[1].scene.primitives["sphere"]
            if mode == "grid":
                row["grid_used"] = "cell_slots" in sph
                row["cell_capacity"] = int(sph["cell_slots"].shape[1]) if row["grid_used"] else None
            value = planner.evaluate(init, terms, lam, 2)
            row[f"{mode}_cost"] = float(value[0].sum())
            row[f"{mode}_ms"] = 1e3 * statistics.median(timeit(lambda: (planner.evaluate(init, terms, lam, 2), _sync(device)), repeats))
        row["grid_over_plain"] = row["grid_ms"] / row["plain_ms"]
        out[name] = row
    return out


def bench_ur5_example(repeats: int) -> dict:
    """The README's UR5 example through ``tgo plan`` with its defaults (the UR5 mesh URDF of
    example-robot-data, fitted spheres, five CSV demonstrations, a box point cloud, a YAML table
    and ball): ``plan_time_s`` from ``metrics.json`` per run (the optimizer alone), the median, and
    the plan's status, clearance and deviation from the demonstrations per third of the motion."""
    import io
    import tempfile

    from .. import cli
    from ..robot import find_example_robot_data

    data = Path(__file__).resolve().parents[1] / "data" / "ur5_example"
    urdf = find_example_robot_data() / "robots" / "ur_description" / "urdf" / "ur5_robot.urdf"
    times, metrics = [], None
    for _ in range(max(1, repeats)):
        with tempfile.TemporaryDirectory(prefix="tgo-bench-ur5-") as tmp:
            argv = ["plan", "--robot", str(urdf), "--ee-link", "tool0", "--demos", *sorted(map(str, data.glob("demo_*.csv"))),
                    "--obstacles", str(data / "scene.yaml"), "--point-cloud", str(data / "box.ply"),
                    "--out", str(Path(tmp) / "run"), "--quiet"]
            with contextlib.redirect_stdout(io.StringIO()):
                code = cli.main(argv)
            if code != cli.EXIT_OK:
                return {"exit_code": code}
            metrics = json.loads((Path(tmp) / "run" / "metrics.json").read_text())
            times.append(metrics["plan_time_s"])
    return {"plan_time_s": times, "plan_time_median_s": statistics.median(times), "status": metrics["status"],
            "iterations": metrics["iterations"], "collision_free": metrics["collision_free"],
            "min_clearance_m": metrics["min_clearance_m"], "body_spheres": metrics["robot"]["body_spheres"],
            "ee_deviation_from_mean_m": metrics["ee_deviation_from_mean_m"]}


def bench_compiled_plans(cases: dict, repeats: int, device) -> dict:
    """Whole LM plans, eager against ``compile: true`` (after a first, compiling plan), with
    the same statuses and iterations: waypoint-iterations/s of both, and the ratio of the
    batched compiled throughput to the eager B = 1 plan's."""
    results: dict = {}
    for name, (planner, init, scene, guide) in cases.items():
        comp = Planner(planner.robot, dataclasses.replace(planner.config, compile=True))
        t = time.perf_counter()
        comp.plan(init, scene, guide)
        first = time.perf_counter() - t
        row = {"B": int(init.shape[0]), "N": int(init.shape[1]), "first_compiled_plan_s": first}
        for label, p in (("eager", planner), ("compiled", comp)):
            times, res = [], None
            for _ in range(repeats if init.shape[0] <= 64 else 1):
                _sync(device)
                t = time.perf_counter()
                res = p.plan(init, scene, guide)
                _sync(device)
                times.append(time.perf_counter() - t)
            wall = statistics.median(times)
            its = float(res.iterations.double().sum())
            evals = float(res.evaluations.double().sum())
            row[label] = {"time_s": wall, "iterations_sum": its, "evaluations_sum": evals,
                          "status_counts": {s: res.status_names.count(s) for s in sorted(set(res.status_names))},
                          "waypoint_iters_per_s": its * init.shape[1] / wall}
        row["speedup"] = row["eager"]["time_s"] / row["compiled"]["time_s"]
        results[name] = row
    return results


def bench_peer(convergence: dict, cases) -> dict:
    """PyRoki (Levenberg–Marquardt in JAX, :mod:`tgo.experiments.peer`) on the planar Fig. 2
    scenes, beside tgo's and CHOMP's LM plans of the convergence item of the same run, all
    judged by tgo's dense check. Skipped (with the reason) where the ``peer`` extra is not
    installed."""
    from . import peer

    if not peer.pyroki_available():
        return {"skipped": "PyRoki is not installed (pip install -e '.[peer]')"}
    out: dict = {}
    for case in cases:
        if case not in ("planar_early", "planar_late"):
            continue
        row = {"pyroki": peer.plan_planar_pyroki(case.split("_", 1)[1])}
        for method in ("tgo", "chomp"):
            lm = convergence.get(f"{case}_{method}", {}).get("lm")
            if lm:
                row[f"{method}_lm_time_s"] = lm["time_s"]
                row[f"{method}_over_pyroki_time"] = lm["time_s"] / row["pyroki"]["solve_s"]
        out[case] = row
    return out


def run(cfg, progress: Callable[[str], None] = print) -> dict:
    """All items of the benchmark for the composed config ``cfg`` (see ``conf/bench.yaml``)."""
    torch.set_num_threads(int(cfg.threads))
    dtype = getattr(torch, cfg.dtype)
    device = cfg.device
    quick = bool(cfg.quick)
    repeats = int(cfg.quick_repeats if quick else cfg.repeats)
    sizes = list(cfg.quick_batch_sizes if quick else cfg.batch_sizes)
    pk_batch = int(cfg.quick_pk_batch if quick else cfg.pk_batch)
    robot = Robot.builtin("panda")
    robot.compile_kinematics = bool(cfg.compile)
    planner = _planner(cfg, robot, trials=int(cfg.trials_per_round))
    out: dict = {"settings": {**_plain(cfg), "torch": torch.__version__, "body_spheres": robot.num_body_points,
                              "device_name": torch.cuda.get_device_name() if torch.device(device).type == "cuda" else "cpu"}}
    t0 = time.perf_counter()
    only = list(cfg.get("only") or [])
    if only:  # the items that stand alone, by themselves (the others share problems and results)
        alone = {
            "banded_solve": lambda: bench_banded(int(cfg.banded_n), int(cfg.quick_banded_batch if quick else cfg.banded_batch),
                                                 robot.dof, repeats, dtype, device),
            "broad_phase": lambda: bench_broad_phase(cfg.broad_phase, repeats, dtype, device),
            "ur5_example": lambda: bench_ur5_example(max(1, repeats // 3)),
        }
        unknown = sorted(set(only) - set(alone))
        if unknown:
            raise ValueError(f"bench: only= takes some of {sorted(alone)}, got {unknown}")
        for item in only:
            progress(item)
            out[item] = alone[item]()
        out["total_s"] = time.perf_counter() - t0
        return out

    progress("single_plan")
    init, scene = panda_problems(robot, 1, cfg.waypoints, cfg.obstacles, dtype=dtype, device=device)
    out["single_plan"] = _plan_timing(planner, init, scene, max(repeats, 3 if quick else 10), device)
    out["single_plan"]["trials_per_round"] = int(cfg.trials_per_round)
    if int(cfg.trials_per_round) != 1:  # the same plan with one line-search trial per call
        seq = _plan_timing(_planner(cfg, robot, trials=1), init, scene, max(repeats, 3 if quick else 10), device)
        out["single_plan"]["one_trial_per_call_median_ms"] = seq["median_ms"]

    progress("batched")
    out["batched"] = {}
    batched = _planner(cfg, robot, cfg.batched_iterations)
    for B in sizes:
        init, scene = panda_problems(robot, B, cfg.waypoints, cfg.obstacles, seed=B, dtype=dtype, device=device)
        out["batched"][f"B{B}"] = _plan_timing(batched, init, scene, repeats if B <= 64 else max(1, repeats // 3), device)

    progress("pk_ratio")
    init, scene = panda_problems(robot, pk_batch, cfg.waypoints, cfg.obstacles, seed=pk_batch, dtype=dtype, device=device)
    pk_robot = PkPathRobot(robot)
    ours = _plan_timing(batched, init, scene, max(1, repeats // 2), device)
    theirs = _plan_timing(_planner(cfg, pk_robot, cfg.batched_iterations), init, scene, max(1, repeats // 2), device)
    fine = init.repeat_interleave(cfg.subsamples, 1)[:, : (cfg.waypoints - 1) * cfg.subsamples + 1]
    k_ours = statistics.median(timeit(_kernel(robot, fine), repeats))
    k_pk = statistics.median(timeit(_kernel(pk_robot, fine), max(1, repeats // 2)))
    out["pk_ratio"] = {
        "B": pk_batch, "tgo_median_ms": ours["median_ms"], "pk_median_ms": theirs["median_ms"],
        "plan_speedup": theirs["median_ms"] / ours["median_ms"],
        "kernel_tgo_ms": 1e3 * k_ours, "kernel_pk_ms": 1e3 * k_pk, "kernel_speedup": k_pk / k_ours,
    }

    progress("kernel_overhead")
    evals = _evaluations_per_iteration(batched, init, scene)
    out["kernel_overhead"] = {
        "B": pk_batch, "fine_samples": int(fine.shape[0] * fine.shape[1]), "kernel_ms": 1e3 * k_ours,
        "iteration_ms": ours["ms_per_iteration"], "overhead": ours["ms_per_iteration"] / (1e3 * k_ours),
        "evaluations_per_iteration": evals,
        "overhead_per_evaluation": ours["ms_per_iteration"] / (1e3 * k_ours) / max(evals, 1.0),
    }

    progress("banded_solve")
    out["banded_solve"] = bench_banded(int(cfg.banded_n), int(cfg.quick_banded_batch if quick else cfg.banded_batch),
                                       robot.dof, repeats, dtype, device)

    progress("block_banded_solve")
    block_sizes = cfg.quick_block_banded_batch_sizes if quick else cfg.block_banded_batch_sizes
    out["block_banded_solve"] = bench_block_banded(int(cfg.block_banded_n), int(cfg.block_banded_dof),
                                                   [int(B) for B in block_sizes], repeats, dtype, device)

    progress("evaluation")
    ev = cfg.evaluation
    ev_cases = evaluation_cases(list(ev.quick_cases if quick else ev.cases), dtype, device)
    out["evaluation"] = bench_evaluation(ev_cases, int(ev.order), repeats, device)
    plan_cases = {k: ev_cases[k] for k in (ev.quick_plan_cases if quick else ev.plan_cases)}
    out["compiled_plans"] = bench_compiled_plans(plan_cases, max(3, repeats // 3), device)
    single = [r for r in out["compiled_plans"].values() if r["B"] == 1]
    if single:
        base = single[0]["eager"]["waypoint_iters_per_s"]
        for r in out["compiled_plans"].values():
            r["compiled_over_eager_B1_throughput"] = r["compiled"]["waypoint_iters_per_s"] / base
            r["eager_over_eager_B1_throughput"] = r["eager"]["waypoint_iters_per_s"] / base

    progress("broad_phase")
    out["broad_phase"] = bench_broad_phase(cfg.broad_phase, repeats, dtype, device)

    progress("ur5_example")
    out["ur5_example"] = bench_ur5_example(max(1, repeats // 3))

    progress("memory")
    big = max(sizes)
    # before the convergence item: a child's peak RSS starts from this process's (it is inherited at fork)
    out["memory"] = {"largest_batch": memory_subprocess(big, cfg), "this_process_peak_rss_mb": _peak_rss_mb()}

    progress("convergence")
    conv = cfg.convergence
    cases = convergence_cases(list(conv.quick_cases if quick else conv.cases), dtype, device)
    out["convergence"] = bench_convergence(cases, list(conv.methods),
                                           int(conv.quick_covariant_iterations if quick else conv.covariant_iterations),
                                           int(conv.repeats), device)

    if cfg.peer:
        progress("peer")
        out["peer"] = bench_peer(out["convergence"], list(conv.quick_cases if quick else conv.cases))

    progress("bookshelf")
    out["bookshelf"] = bookshelf(cfg, robot, dtype, device, quick)
    out["total_s"] = time.perf_counter() - t0
    return out


def _evaluations_per_iteration(planner: Planner, init: Tensor, scene: Scene) -> float:
    """Cost evaluations per iteration (the line search's tries), counted on one plan."""
    count = {"n": 0}
    orig = planner.evaluate

    def counting(*a, **k):
        count["n"] += 1
        return orig(*a, **k)

    planner.evaluate = counting
    try:
        r = planner.plan(init, scene)
    finally:
        del planner.evaluate
    return (count["n"] - 1) / max(r.cost.shape[1] - 1, 1)


def bookshelf(cfg, robot: Robot, dtype, device, quick: bool) -> dict:
    """Success and time per MotionBenchMaker problem: CHOMP (there are no demonstrations to guide
    tgo), from a straight line, with one seed (a plain plan) and with ``seeds`` seeds planned anytime
    (feasibility checked every ``check_every`` iterations). ``goal_first`` plans to
    ``goal_ik[0]``, ``goal_clearest`` to the goal_ik with the largest body-sphere clearance."""
    from ..benchmarks import clamp_to_limits, clearest_goal, load_motionbenchmaker, straight_line, without_immobile_spheres
    from ..multistart import plan_multistart

    robot = without_immobile_spheres(robot)  # spheres on joint 1's axis sit inside the robot stand
    path = Path(cfg.bookshelf) if cfg.bookshelf else None
    if path is None:
        from .. import data_path

        path = data_path("motionbenchmaker/bookshelf_small_panda.yaml")
    problems = load_motionbenchmaker(path)
    bs = cfg.bookshelf_planner
    results: dict = {"settings": {**_plain(bs), "body_spheres": robot.num_body_points, "file": str(path)}}
    goals = {}
    for prob in problems:
        i, clearance = clearest_goal(prob, robot)
        g0 = robot.kinematics(prob.goal_ik[:1].to(robot.lower), validate=False).positions[:, 1:]
        d0, _ = prob.scene.to(dtype=g0.dtype).signed_distance(g0[None])
        goals[prob.name] = {"first": (0, float((d0[0] - robot.radii(g0)).min())), "clearest": (i, clearance)}
    for method in ("chomp",):  # no demonstrations for these problems, so no tgo
        iterations = int(cfg.quick_bookshelf_iterations if quick else bs.iterations)
        pcfg = PlannerConfig(method=method, step=bs.step, weights=Weights(*bs.weights), iterations=iterations,
                             step_size=bs.step_size, max_backtracks=bs.max_backtracks, subsamples=bs.subsamples,
                             tolerance=bs.tolerance, gradient=bs.gradient)
        planner = Planner(robot, pcfg)
        for goal in (("clearest",) if quick else ("first", "clearest")):
            for seeds in (1, int(bs.seeds)):
                rows = []
                for prob in problems:
                    gi, clearance = goals[prob.name][goal]
                    goal_q = clamp_to_limits(prob.goal_ik[gi], robot)
                    init = straight_line(prob.start, goal_q, bs.waypoints).to(dtype=dtype, device=device)
                    scene = prob.scene.to(dtype=dtype, device=device)
                    t = time.perf_counter()
                    if seeds == 1:
                        r = planner.plan(init, scene)
                        ok, iters = bool((r.collision_free & r.within_limits).item()), int(r.iterations.item())
                    else:
                        gen = torch.Generator().manual_seed(1)
                        m = plan_multistart(planner, init, scene, seeds=seeds, scale=bs.seed_scale, generator=gen,
                                            check_every=bs.check_every)
                        ok, iters = bool(m.feasible.item()), m.iterations_run
                    _sync(device)
                    rows.append({"problem": prob.name, "goal_index": gi, "goal_clearance_m": clearance, "success": ok,
                                 "time_s": time.perf_counter() - t, "iterations": iters})
                results[f"{method}_goal_{goal}_seeds{seeds}"] = {
                    "solved": sum(r["success"] for r in rows), "of": len(rows),
                    "solved_under_1s": sum(r["success"] and r["time_s"] < 1.0 for r in rows),
                    "median_s": statistics.median(r["time_s"] for r in rows), "problems": rows,
                }
    return results


def summary(result: dict) -> str:
    """A few lines with the headline numbers of a :func:`run` result."""
    lines = []
    u = result.get("ur5_example")
    if u and "plan_time_median_s" in u:
        lines.append(f"ur5 example: plan {u['plan_time_median_s']:.2f} s median of {len(u['plan_time_s'])}, {u['status']} "
                     f"in {u['iterations']} iterations, collision-free {u['collision_free']}")
    for k, v in result.get("broad_phase", {}).items():
        lines.append(f"broad phase {k} ({v['obstacle_spheres']} spheres): plain {v['plain_ms']:.1f} ms, grid "
                     f"{v['grid_ms']:.1f} ms ({v['grid_over_plain']:.2f}x, grid used: {v['grid_used']})")
    if "single_plan" in result:
        sp = result["single_plan"]
        lines.append(f"single plan: {sp['median_ms']:.1f} ms median ({sp['ms_per_iteration']:.2f} ms/iteration, "
                     f"{sp.get('trials_per_round', 1)} line-search trials per call"
                     + (f"; {sp['one_trial_per_call_median_ms']:.1f} ms with 1)" if "one_trial_per_call_median_ms" in sp else ")"))
        for k, v in result["batched"].items():
            lines.append(f"batched {k}: {v['waypoint_iters_per_s']:.0f} waypoint-iterations/s ({v['median_ms']:.0f} ms)")
        p = result["pk_ratio"]
        lines.append(f"vs pytorch-kinematics path at B={p['B']}: plan {p['plan_speedup']:.2f}x, kernel {p['kernel_speedup']:.2f}x")
        k = result["kernel_overhead"]
        lines.append(f"kernel overhead: {k['overhead']:.2f}x per iteration ({k['evaluations_per_iteration']:.2f} evaluations/iteration)")
    if "banded_solve" in result:
        b = result["banded_solve"]
        lines.append(f"banded solve: {b['speedup_solve_vs_linalg_solve']:.1f}x vs torch.linalg.solve "
                     f"({b['speedup_factor_and_solve_vs_linalg_solve']:.1f}x with the factorization), "
                     f"rel diff {b['max_rel_diff_vs_linalg_solve']:.1e}")
    for k, v in result.get("block_banded_solve", {}).items():
        lines.append(f"block-banded solve {k}: {v['speedup_vs_dense_cholesky']:.1f}x vs dense Cholesky, "
                     f"{v['speedup_vs_linalg_solve']:.1f}x vs torch.linalg.solve (factor + solve "
                     f"{v['block_factor_solve_ms']:.2f} ms), rel diff {v['max_rel_diff_vs_linalg_solve']:.1e}")
    for k, v in result.get("convergence", {}).items():
        lines.append(f"convergence {k}: lm {v['lm']['time_s']:.2f} s ({v['lm']['iterations_median']:.0f} it, "
                     f"{v['lm']['status_counts']}), covariant {v['covariant']['time_s']:.2f} s "
                     f"({v['covariant']['iterations_median']:.0f} it, {v['covariant']['status_counts']}): "
                     f"{v['speedup']:.1f}x, cost ratio {v['final_cost_ratio_covariant_over_lm']:.5f}")
    for k, v in result.get("evaluation", {}).items():
        if "skipped" in v:
            lines.append(f"evaluation {k}: {v['skipped']}")
            continue
        lines.append(f"evaluation {k}: eager {v['eager_ms']:.2f} ms, compiled {v['compiled_ms']:.2f} ms "
                     f"({v['compiled_over_eager']:.2f}x; first call {v['first_call_s']:.1f} s), kernel {v['kernel_ms']:.2f} ms, "
                     f"stream {v['stream_ms']:.3f} ms: compiled/kernel {v['compiled_over_kernel']:.1f}, "
                     f"compiled/stream {v['compiled_over_stream']:.1f}")
    for k, v in result.get("compiled_plans", {}).items():
        lines.append(f"compiled plan {k}: eager {v['eager']['time_s']:.3f} s, compiled {v['compiled']['time_s']:.3f} s "
                     f"({v['speedup']:.2f}x; first {v['first_compiled_plan_s']:.1f} s), "
                     f"{v['compiled']['waypoint_iters_per_s']:.0f} waypoint-iterations/s")
    for k, v in result.get("peer", {}).items():
        if isinstance(v, dict):
            r = v["pyroki"]
            lines.append(f"peer {k}: PyRoki {r['iterations']} it, {r['solve_s']:.3f} s (compile {r['compile_s']:.1f} s), "
                         f"collision-free {r['collision_free']}; tgo/PyRoki time {v.get('tgo_over_pyroki_time', float('nan')):.3f}")
        else:
            lines.append(f"peer: {v}")
    if "memory" in result:
        m = result["memory"]["largest_batch"]
        lines.append(f"memory: B={m['B']} peak RSS {m.get('peak_rss_mb', float('nan')):.0f} MB")
    for k, v in result.get("bookshelf", {}).items():
        if k == "settings":
            continue
        lines.append(f"bookshelf {k}: {v['solved']}/{v['of']} solved, {v['solved_under_1s']} under 1 s, median {v['median_s']:.2f} s")
    return "\n".join(lines)
