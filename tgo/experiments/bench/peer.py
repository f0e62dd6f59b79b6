"""PyRoki as a peer planner on tgo's planar benchmark (optional extra ``peer``).

:func:`plan_planar_pyroki` poses the planar 3-link problem of :mod:`tgo.experiments.planar`
(scene ``early`` or ``late``) to PyRoki and solves it with jaxls' Levenberg–Marquardt solver,
then judges the result with tgo's own dense collision check
(:func:`tgo.scene.collision_check`, 10 samples per segment) and smoothness metric
(:func:`tgo.optim.plan_quality.smoothness`, Σ‖q̈‖²). Both planners see the same problem:

* the same arm: PyRoki's kinematics come from tgo's ``planar3.urdf``;
* the same body: PyRoki's sphere collision model
  (``pyroki.collision.RobotCollision.from_sphere_decomposition``) is built from tgo's 28 body
  spheres (links, offsets, radii), see :func:`pyroki_model`;
* the same obstacle: the circle of tgo's :class:`tgo.Scene` as a PyRoki sphere in the z = 0
  plane (the arm moves in x-y, so 3-D distances are the planar ones);
* the same N = 60 waypoints, start, goal and initial trajectory: the demo mean that tgo's
  planners start from (``build_problems``' ``init``).

The PyRoki problem follows PyRoki's trajectory-optimization example: one joint variable per
(interior) waypoint, an acceleration cost, a world-collision cost between the body spheres and the obstacle
with PyRoki's smooth ``colldist_from_sdf`` activation, and joint limits, all as jaxls
least-squares costs (every term is a residual r, the solver minimises Σ‖r‖²):

* **start and goal fixed**: only the N − 2 interior waypoints are jaxls variables; the start and
  goal enter the residuals next to them as constants, so they are held exactly (no constraint,
  no augmented Lagrangian: the solve is plain Levenberg–Marquardt);
* **acceleration** (weight ``smooth`` = 1): r_t = w·(q_{t+1} − 2q_t + q_{t−1})/dt² for
  t = 1 … N−2 with dt = 1/(N−1), the same second differences as tgo's metric, so at w = 1 this
  cost *is* Σ‖q̈‖² (PyRoki's stock ``five_point_acceleration_cost`` uses a 5-point stencil
  and needs two variables past each end, so a 3-point residual of the same form is used);
* **collision** (weight ``collision`` = 1000, margin 0.05 m, tgo's CHOMP margin):
  PyRoki's ``world_collision_cost`` at every interior waypoint, plus residuals of the same form
  (``RobotCollision.compute_world_collision_distance`` → ``colldist_from_sdf``, negated) at the
  ``subsamples`` − 1 = 3 joint-space interpolants a = 1/4, 1/2, 3/4 of every segment, so the
  obstacle is seen at 4 samples per segment as in tgo's own planar plans (PyRoki's stock cost
  only samples waypoints; PyRoki's swept capsules, ``get_swept_capsules``, are not used). The activation is PyRoki's:
  r = d − m/2 in penetration, −(d − m)²/(2m) inside the margin, 0 beyond it, with d the
  distance between sphere surfaces (as in tgo);
* **joint limits** (weight ``limits`` = 100): PyRoki's ``limit_cost`` at every interior
  waypoint (soft, as in the example's cost form).

Weights: w = 1 makes the acceleration cost equal tgo's metric; the collision weight 1000 makes
the plans of both scenes collision-free under tgo's dense check with a clearance comparable to
that of tgo's own plans (on scene ``early``, 100 leaves the plan in collision, 300 clears the
obstacle by about 1 cm, 1000 by about 3 cm; larger weights trade smoothness for clearance).

Solver: jaxls' Levenberg–Marquardt with its ``TrustRegionConfig()`` and ``TerminationConfig``
(``max_iterations``), in one of :data:`PEER_VARIANTS`: ``defaults`` as PyRoki's trajectory
example runs it (JAX's float32, jaxls' default conjugate-gradient solver), ``dense_cholesky`` (as
its IK examples), ``float64`` (x64 on, conjugate gradient: jaxls' dense Cholesky fails under
float64, its index arrays mixing int32 and int64). ``compute_world_collision_distance`` takes one
configuration at a time, so the sub-sample residuals map it over the interpolants (``jax.vmap``).

Timings: ``compile_s`` is the first solve (JIT tracing and compilation plus one solve),
``solve_s`` the median of ``repeats`` further solves of the same analysed problem from the same
initial values, each ended by ``block_until_ready``; ``setup_s`` is building the PyRoki model and
analysing the problem. ``iterations`` is jaxls' own count (``SolveSummary.iterations``), which
counts every Levenberg–Marquardt trial step, accepted or rejected; ``converged`` is true when
one of jaxls' termination criteria (cost, gradient, parameter) stopped the solve, and
``termination`` says which.

Example::

    from tgo.experiments.bench.peer import plan_in_subprocess, pyroki_available
    if pyroki_available():                                      # pip install -e '.[peer]'
        result = plan_in_subprocess("early", "defaults")       # PyRoki's own float32 and solver
        result["collision_free"], result["smoothness"], result["solve_s"], result["compile_s"]

This module imports without the extra (``almond-pyroki``, ``almond-jaxls``, ``jax``).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import statistics
import time
from typing import Any

import numpy as np
import torch

__all__ = ["PEER_PACKAGES", "DEFAULT_WEIGHTS", "pyroki_available", "PyrokiPlanar", "pyroki_model",
           "pyroki_body_centers", "obstacle_geometry", "build_pyroki_problem", "plan_planar_pyroki", "plan_in_subprocess",
           "PEER_VARIANTS"]

# Python modules the peer planner needs (pip packages: almond-pyroki, almond-jaxls, jax).
PEER_PACKAGES = ("jax", "jaxls", "pyroki", "yourdfpy")
DEFAULT_WEIGHTS = {"smooth": 1.0, "collision": 1000.0, "limits": 100.0}
PRECISIONS = ("float32", "float64")
# PyRoki as it is run: its trajectory-optimization example leaves JAX at float32 and jaxls at its
# default linear solver (conjugate gradient); its IK examples ask for the dense Cholesky solve.
# Each variant runs in a process of its own (JAX's precision is process-wide).
PEER_VARIANTS = {
    "defaults": {"precision": "float32", "linear_solver": "conjugate_gradient"},
    "dense_cholesky": {"precision": "float32", "linear_solver": "dense_cholesky"},
    "float64": {"precision": "float64", "linear_solver": "conjugate_gradient"},
}
TERMINATION_NAMES = ("cost", "gradient", "parameter")


def pyroki_available() -> bool:
    """Whether the optional ``peer`` extra (PyRoki, jaxls, JAX) is installed."""
    return all(importlib.util.find_spec(name) is not None for name in PEER_PACKAGES)


def _jax(precision: str | None = None):
    """JAX, imported on first use; ``precision`` "float64" switches ``jax_enable_x64`` on and
    "float32" off, for the whole process (None: as the last call set it, float64 at first)."""
    if not pyroki_available():
        raise ImportError("the PyRoki peer planner needs the 'peer' extra: pip install 'tgo[peer]'")
    import jax

    precision = _PRECISION[0] if precision is None else precision
    if precision not in PRECISIONS:
        raise ValueError(f"pyroki peer: precision: expected one of {PRECISIONS}, got {precision!r}")
    _PRECISION[0] = precision
    jax.config.update("jax_enable_x64", precision == "float64")
    return jax


_PRECISION = ["float64"]  # JAX's precision in this process, as the peer last set it


def _quiet():
    """Silence PyRoki's and jaxls' info logging (loguru)."""
    from loguru import logger

    for name in ("pyroki", "jaxls"):
        logger.disable(name)


@dataclasses.dataclass
class PyrokiPlanar:
    """A tgo robot as PyRoki sees it: ``robot`` (``pyroki.Robot``), ``collision``
    (``pyroki.collision.RobotCollision`` of tgo's body spheres) and ``sphere_index`` (U,):
    PyRoki's geometry index of tgo's body sphere u (PyRoki groups spheres by its link order)."""

    robot: Any
    collision: Any
    sphere_index: np.ndarray
    task_axes: tuple[int, ...]


def pyroki_model(robot) -> PyrokiPlanar:
    """PyRoki's kinematics and sphere collision model of a :class:`tgo.Robot`: the same URDF and
    exactly tgo's body spheres (link, offset in the link frame, radius)."""
    _jax()
    _quiet()
    import pyroki as pk
    import yourdfpy

    urdf = yourdfpy.URDF.load(io.StringIO(robot.urdf))
    pk_robot = pk.Robot.from_urdf(urdf)
    link_names = list(pk_robot.links.names)
    body = robot.body
    decomposition: dict[str, dict[str, list]] = {}
    for link, offset, radius in zip(body.links, body.offsets, body.radii):
        if link not in link_names:
            raise ValueError(f"pyroki model: link '{link}' of robot '{robot.name}' is not among PyRoki's links {link_names}")
        entry = decomposition.setdefault(link, {"centers": [], "radii": []})
        entry["centers"].append([float(v) for v in offset])
        entry["radii"].append(float(radius))
    collision = pk.collision.RobotCollision.from_sphere_decomposition(decomposition, urdf)
    # from_sphere_decomposition stacks the spheres link by link in PyRoki's link order, each
    # link's spheres in the order given.
    start, first = 0, {}
    for link in link_names:
        first[link] = start
        start += len(decomposition.get(link, {"centers": []})["centers"])
    seen: dict[str, int] = {}
    index = []
    for link in body.links:
        index.append(first[link] + seen.get(link, 0))
        seen[link] = seen.get(link, 0) + 1
    return PyrokiPlanar(pk_robot, collision, np.asarray(index, dtype=np.int64), tuple(robot.task_axes))


def pyroki_body_centers(model: PyrokiPlanar, q) -> np.ndarray:
    """World centres (..., U, P) of the body spheres at configurations ``q`` (..., D), in tgo's
    sphere order and task axes, from PyRoki's forward kinematics and collision model."""
    jax = _jax()
    jnp = jax.numpy
    geom = model.collision.at_config(model.robot, jnp.asarray(np.asarray(q, dtype=np.float64)))
    centres = np.asarray(geom.pose.translation())  # (..., G, 3)
    return centres[..., model.sphere_index, :][..., list(model.task_axes)]


def obstacle_geometry(scene, problem: int = 0):
    """The spheres (circles in 2-D) of a :class:`tgo.Scene` problem as a batch of PyRoki
    ``Sphere`` geometries (K,), planar centres put at z = 0."""
    jax = _jax()
    jnp = jax.numpy
    import pyroki as pk

    if set(scene.primitives) != {"sphere"}:
        raise ValueError(f"pyroki peer: expected a scene of spheres only, got {sorted(scene.primitives)}")
    sph = scene.primitives["sphere"]
    valid = sph["valid"][problem].cpu().numpy()
    centres = sph["centers"][problem].detach().cpu().double().numpy()[valid]
    radii = sph["radii"][problem].detach().cpu().double().numpy()[valid]
    full = np.zeros((len(radii), 3))
    full[:, : centres.shape[1]] = centres
    return pk.collision.Sphere.from_center_and_radius(jnp.asarray(full), jnp.asarray(radii))


def build_pyroki_problem(model: PyrokiPlanar, init: np.ndarray, obstacles, weights: dict | None = None,
                         margin: float = 0.05, subsamples: int = 4):
    """The jaxls problem for one initial trajectory ``init`` (N, D) whose first and last
    waypoints are the fixed start and goal. Returns (analysed problem, interior waypoint
    variables, initial values). See the module docstring for the residuals."""
    jax = _jax()
    jnp = jax.numpy
    import jaxls
    import pyroki as pk

    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    init = np.asarray(init, dtype=np.float64)  # jnp.asarray keeps JAX's own precision
    N, D = init.shape
    if N < 4:
        raise ValueError(f"pyroki peer: expected at least 4 waypoints, got {N}")
    if subsamples < 1:
        raise ValueError(f"pyroki peer: expected subsamples >= 1, got {subsamples}")
    dt = 1.0 / (N - 1)
    start, goal = jnp.asarray(init[0]), jnp.asarray(init[-1])
    Var = model.robot.joint_var_cls
    ids = lambda *a: jnp.arange(*a, dtype=jnp.int32)  # jaxls index arrays stay int32 under x64

    def value(vals, x):  # a waypoint: a jaxls variable, or a fixed configuration
        return vals[x] if isinstance(x, jaxls.Var) else x

    @jaxls.Cost.factory(name="acceleration")
    def acceleration(vals, prev, cur, nxt, dt, weight):
        q_prev, q_cur, q_next = value(vals, prev), value(vals, cur), value(vals, nxt)
        return ((q_next - 2.0 * q_cur + q_prev) / dt**2 * weight).flatten()

    @jaxls.Cost.factory(name="segment_collision")
    def segment_collision(vals, robot, coll, a, b, world, alphas, margin, weight):
        qa, qb = value(vals, a), value(vals, b)
        q = qa[None] * (1.0 - alphas[:, None]) + qb[None] * alphas[:, None]  # (S-1, D)
        # one configuration at a time: compute_world_collision_distance takes unbatched ones
        dist = jax.vmap(lambda qs: coll.compute_world_collision_distance(robot, qs, world))(q)  # (S-1, U, K)
        return -(pk.collision.colldist_from_sdf(dist, margin) * weight).flatten()

    batch = lambda tree: jax.tree.map(lambda x: jnp.asarray(x)[None], tree)  # a cost batch axis of 1
    robot_b, coll_b, world_b = batch(model.robot), batch(model.collision), batch(obstacles)
    interior = Var(ids(1, N - 1))
    costs = [
        # accelerations at t = 2 … N-3 (three variables), t = 1 (start fixed), t = N-2 (goal fixed)
        acceleration(Var(ids(1, N - 3)), Var(ids(2, N - 2)), Var(ids(3, N - 1)), dt, w["smooth"]),
        acceleration(start[None], Var(ids(1, 2)), Var(ids(2, 3)), dt, w["smooth"]),
        acceleration(Var(ids(N - 3, N - 2)), Var(ids(N - 2, N - 1)), goal[None], dt, w["smooth"]),
        pk.costs.world_collision_cost(robot_b, coll_b, interior, world_b, margin, w["collision"]),
        pk.costs.limit_cost(robot_b, interior, w["limits"]),
    ]
    if subsamples > 1:
        alphas = jnp.arange(1, subsamples) / subsamples  # JAX's float dtype: float32 unless x64 is on
        seg = lambda a, b: segment_collision(robot_b, coll_b, a, b, world_b, alphas[None], margin, w["collision"])
        costs += [
            seg(start[None], Var(ids(1, 2))),  # segment 0: from the fixed start
            seg(Var(ids(1, N - 2)), Var(ids(2, N - 1))),  # segments 1 … N-3
            seg(Var(ids(N - 2, N - 1)), goal[None]),  # segment N-2: to the fixed goal
        ]
    problem = jaxls.LeastSquaresProblem(costs=costs, variables=[interior]).analyze()
    initial = jaxls.VarValues.make([interior.with_value(jnp.asarray(init[1:-1]))])
    return problem, interior, initial


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for dist in ("almond-pyroki", "almond-jaxls", "jax", "jaxlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def plan_planar_pyroki(scene: str = "early", max_iterations: int = 100, repeats: int = 3, *,
                       weights: dict | None = None, margin: float = 0.05, subsamples: int = 4,
                       linear_solver: str = "conjugate_gradient", check_resolution: int = 10,
                       precision: str = "float64") -> dict:
    """Solve tgo's planar problem ``scene`` (``early`` or ``late``) with PyRoki/jaxls
    Levenberg–Marquardt from tgo's initial trajectory, and judge the plan with tgo's metrics.

    Returns a JSON-able dict: ``iterations``, ``converged``, ``termination``, ``compile_s``,
    ``solve_s`` (median of ``repeats`` solves after compilation), ``solve_times_s``,
    ``setup_s``, ``collision_free`` and ``min_clearance`` (tgo's dense check at
    ``check_resolution`` samples per segment), ``smoothness`` (Σ‖q̈‖²), ``within_limits``,
    the initial trajectory's smoothness and clearance, the costs, ``trajectory`` (N × D), the
    ``settings`` used, the ``dtype`` and package ``versions``. ``precision`` sets JAX's for the
    whole process (see :data:`PEER_VARIANTS` and :func:`plan_in_subprocess`)."""
    if scene not in ("early", "late"):
        raise ValueError(f"pyroki peer: expected scene 'early' or 'late', got '{scene}'")
    if max_iterations < 1 or repeats < 1:
        raise ValueError(f"pyroki peer: expected max_iterations >= 1 and repeats >= 1, got {max_iterations}, {repeats}")
    jax = _jax(precision)
    jnp = jax.numpy
    import jaxls
    import pyroki  # noqa: F401  (imported before the set-up is timed)

    from tgo.optim.plan_quality import smoothness
    from tgo.scene.collision_check import collision_check
    from tgo.robot.robot import Robot
    from tgo.experiments.config import PlanarConfig, compose
    from tgo.experiments.planar import build_problems

    cfg = compose(PlanarConfig, "planar", {"scene": scene})
    robot = Robot.builtin(cfg.robot.name)
    dtype = torch.float64
    _, _, _, tgo_scene, scene_info, init = build_problems(cfg, robot, dtype, torch.device("cpu"))
    init_np = init[0].detach().cpu().numpy()

    t0 = time.perf_counter()
    model = pyroki_model(robot)
    obstacles = obstacle_geometry(tgo_scene)
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    problem, interior, initial = build_pyroki_problem(model, init_np, obstacles, w, margin, subsamples)
    setup_s = time.perf_counter() - t0

    termination = jaxls.TerminationConfig(max_iterations=int(max_iterations))
    trust_region = jaxls.TrustRegionConfig()

    def solve():
        vals, summary = problem.solve(initial, linear_solver=linear_solver, trust_region=trust_region,
                                      termination=termination, verbose=False, return_summary=True)
        out = vals[interior]
        jax.block_until_ready((out, summary))
        return out, summary

    t0 = time.perf_counter()
    interior_q, summary = solve()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        interior_q, summary = solve()
        times.append(time.perf_counter() - t0)

    traj_np = np.concatenate([init_np[:1], np.asarray(interior_q, dtype=np.float64), init_np[-1:]], 0)
    traj = torch.as_tensor(traj_np, dtype=torch.float64)[None]  # (1, N, D)
    free, clearance = collision_check(robot, tgo_scene, traj, resolution=check_resolution)
    free0, clearance0 = collision_check(robot, tgo_scene, init, resolution=check_resolution)
    iterations = int(summary.iterations)
    criteria = [bool(c) for c in np.asarray(summary.termination_criteria)]
    deltas = [float(v) for v in np.asarray(summary.termination_deltas)]
    history = np.asarray(summary.cost_history)
    reason = [n for n, c in zip(TERMINATION_NAMES, criteria) if c]
    if not reason:
        reason = ["max_iterations"] if iterations >= max_iterations else ["stopped"]
    return {
        "planner": "pyroki",
        "scene": scene,
        "obstacles": scene_info,
        "waypoints": int(traj.shape[1]),
        "dof": int(traj.shape[2]),
        "dtype": str(jnp.asarray(interior_q).dtype),
        "iterations": iterations,
        "converged": bool(any(criteria)),
        "termination": {
            "reason": reason,
            "criteria": dict(zip(TERMINATION_NAMES, criteria)),
            "deltas": dict(zip(TERMINATION_NAMES, deltas)),
        },
        "compile_s": compile_s,
        "solve_s": statistics.median(times),
        "solve_times_s": times,
        "setup_s": setup_s,
        "collision_free": bool(free[0]),
        "min_clearance": float(clearance[0]),
        "smoothness": float(smoothness(traj)[0]),
        "within_limits": bool(robot.within_limits(traj).all()),
        "initial": {"collision_free": bool(free0[0]), "min_clearance": float(clearance0[0]),
                    "smoothness": float(smoothness(init)[0])},
        "cost_initial": float(history[0]),
        "cost_final": float(history[min(iterations, len(history) - 1)]),
        "start_goal_error": float(np.abs(traj_np[[0, -1]] - init_np[[0, -1]]).max()),
        "trajectory": traj_np.tolist(),
        "settings": {
            "max_iterations": int(max_iterations),
            "repeats": int(repeats),
            "weights": w,
            "margin": float(margin),
            "subsamples": int(subsamples),
            "check_resolution": int(check_resolution),
            "linear_solver": linear_solver,
            "precision": precision,
            "trust_region": {k: float(getattr(trust_region, k)) for k in
                             ("lambda_initial", "lambda_factor", "lambda_min", "lambda_max", "step_quality_min")},
            "termination": {k: float(getattr(termination, k)) for k in
                            ("cost_tolerance", "gradient_tolerance", "gradient_tolerance_start_step", "parameter_tolerance")},
            "start_goal": "fixed (only the interior waypoints are variables)",
        },
        "versions": _versions(),
    }


def plan_in_subprocess(scene: str, variant: str = "defaults", timeout_s: float = 900.0, **options) -> dict:
    """:func:`plan_planar_pyroki` of ``scene`` with the settings of :data:`PEER_VARIANTS`
    ``variant`` (and ``options``), in a fresh Python process, so that each variant gets JAX's
    precision and its own JIT compile; returns its dict (without the trajectory)."""
    import json
    import subprocess
    import sys

    if variant not in PEER_VARIANTS:
        raise ValueError(f"pyroki peer: variant: expected one of {sorted(PEER_VARIANTS)}, got {variant!r}")
    kwargs = {**PEER_VARIANTS[variant], **options}
    code = ("import json, sys; from tgo.experiments.bench.peer import plan_planar_pyroki; "
            "r = plan_planar_pyroki(*json.loads(sys.argv[1]), **json.loads(sys.argv[2])); r.pop('trajectory'); "
            "print('PEER ' + json.dumps(r))")
    done = subprocess.run([sys.executable, "-c", code, json.dumps([scene]), json.dumps(kwargs)], capture_output=True,
                          text=True, timeout=timeout_s)
    lines = [l for l in done.stdout.splitlines() if l.startswith("PEER ")]
    if done.returncode != 0 or not lines:
        tail = " ".join((done.stderr or done.stdout).split()[-40:])
        raise RuntimeError(f"pyroki peer ({scene}, {variant}) failed with exit {done.returncode}: {tail}")
    return {"variant": variant, **json.loads(lines[-1][len("PEER "):])}
