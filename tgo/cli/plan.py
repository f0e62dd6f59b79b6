"""``tgo plan``: read and check every input, fit and condition the distribution, plan, and
write the outputs (staged in a temporary folder, then moved into ``--out``).

Example::

    tgo plan --robot planar3 --demos tgo/data/planar_demos.npz --obstacles ball.yaml --out runs/plan1
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tgo.cli.codes import EXIT_COLLISION, EXIT_OK
from tgo.cli.outputs import on_cpu, plan_metrics, seed_report, write_outputs
from tgo.cli.timing import check_timing_args, limits_from_args, min_duration, move_outputs, time_and_check, timing_line
from tgo.cli.settings import output_folder, robot_from_args, planner_config, set_threads, torch_device


def _log(args, message: str) -> None:
    if not args.quiet:
        print(f"tgo: {message}", file=sys.stderr)


def _endpoints(mean_q, robot, start, goal):
    """The conditional mean (1, N, D) shifted onto the given start and goal (either may be None),
    the offsets blended linearly in time (:func:`tgo.optim.multistart.demo_base`)."""
    from tgo.inputs import InputError
    from tgo.optim.multistart import demo_base

    ends = mean_q.clone()
    for name, value, row in (("start", start, 0), ("goal", goal, -1)):
        if value is not None:
            if len(value) != robot.dof:
                raise InputError(f"{name}: expected {robot.dof} joint values for robot '{robot.name}' {robot.joint_names}, got {len(value)}")
            ends[0, row] = ends.new_tensor(value)
    return demo_base(ends, mean_q)


def cmd_plan(args) -> int:
    from warnings import catch_warnings, filterwarnings

    import torch

    from tgo import inputs
    from tgo.demos.distribution import TrajectoryDistribution
    from tgo.inputs import InputError
    from tgo.optim.multistart import plan_multistart
    from tgo.optim.planner import Planner

    t0 = time.perf_counter()
    warnings: list[str] = []
    cfg = planner_config(args)  # --config and the planner flags, checked before any file is read
    if args.waypoints < 3:
        raise InputError(f"--waypoints: expected at least 3, got {args.waypoints}")
    if args.seeds < 1:
        raise InputError(f"--seeds: expected at least 1, got {args.seeds}")
    if args.seed_scale < 0:
        raise InputError(f"--seed-scale: expected >= 0 rad, got {args.seed_scale}")
    if args.smooth < 0:
        raise InputError(f"--smooth: expected >= 0 samples, got {args.smooth}")
    check_timing_args(args)
    device = torch_device(args.device)
    set_threads(args.threads)
    out = output_folder(args.out)

    # ---------------------------------------------------------------- inputs (all checked before any output)
    robot = robot_from_args(args)
    _log(args, f"robot '{robot.name}': {robot.dof} joints, {robot.num_body_spheres} body spheres, end effector "
               f"'{robot.end_effector_link}'")
    limits = limits_from_args(args, robot)
    trim = inputs.DEFAULT_TRIM_STILL if args.trim_still is None else args.trim_still
    demos = inputs.load_demonstrations(args.demos, robot, args.topic, args.split_gap, trim)
    if "read_as" in demos.metadata:
        _log(args, demos.metadata["read_as"])
    context, w = inputs.parse_context(args.context, demos)
    warnings += w
    obstacles = inputs.load_obstacles(robot, args.point_cloud, args.obstacles, args.voxel, args.units or "m")
    if args.units is None:
        inputs.check_obstacle_units(robot, obstacles, args.point_cloud, args.obstacles)
    warnings += obstacles.warnings
    for message in warnings:
        print(f"tgo plan: warning: {message}", file=sys.stderr)
    _log(args, f"{demos.num_demos} demonstrations ({min(demos.lengths)}-{max(demos.lengths)} samples), obstacles "
               f"{obstacles.count or 'none'}")
    lo, hi = robot.lower.numpy(), robot.upper.numpy()
    for q, name in zip(demos.trajectories, demos.names):
        if ((q < lo - 1e-6) | (q > hi + 1e-6)).any():
            j = int(np.flatnonzero(((q < lo - 1e-6) | (q > hi + 1e-6)).any(0))[0])
            message = (f"demonstration '{name}' leaves the limits of joint '{robot.joint_names[j]}' "
                       f"[{lo[j]:.4g}, {hi[j]:.4g}]; the plan is kept within them")
            print(f"tgo plan: warning: {message}", file=sys.stderr)
            warnings.append(message)

    # ---------------------------------------------------------------- the guide distribution
    _log(args, "aligning the demonstrations (DTW)" if args.align == "dtw" else "resampling the demonstrations")
    aligned = demos.align() if args.align == "dtw" else demos
    if args.smooth > 0:
        aligned = aligned.smooth(args.smooth)
    aligned = aligned.resample(args.waypoints)
    try:
        dist = TrajectoryDistribution(robot, aligned, bandwidth=args.bandwidth, cov_floor=args.cov_floor)
        with catch_warnings():  # an extrapolated context is among the warnings printed above, by the same rule
            filterwarnings("ignore", message="condition: context", category=UserWarning)
            cond = dist.condition(None if context is None else context[None])
    except ValueError as exc:
        raise InputError(str(exc)) from None
    init = _endpoints(cond.mean_q, robot, args.start, args.goal)
    for name, q in (("start", init[0, 0]), ("goal", init[0, -1])):
        src = "given" if getattr(args, name) is not None else "of the conditional mean"
        inputs.check_joint_limits(robot, q, f"{name} configuration ({src})")
        hits = inputs.collisions(robot, obstacles, q)
        if hits:
            raise InputError(f"{name} configuration ({src}) is in collision: " + "; ".join(hits))

    # ---------------------------------------------------------------- plan
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        # one tick per pass of the optimizer (an LM trial or a covariant iteration)
        bar = tqdm(desc=f"tgo plan ({cfg.method.value}, {cfg.step.value})", unit="pass", file=sys.stderr, leave=False)

    def progress(it, cost, active):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{float(cost.min()):.4g}")

    t_plan = time.perf_counter()
    try:
        planner = Planner(robot, cfg)
        on = dict(init=init.to(device), scene=obstacles.scene.to(device=device), guide=cond.to(device=device))
        if args.seeds == 1:
            result = planner.plan(on["init"], on["scene"], on["guide"], callback=progress)
        else:
            ms = plan_multistart(planner, on["init"], on["scene"], on["guide"], seeds=args.seeds, scale=args.seed_scale,
                                 generator=torch.Generator(device=device).manual_seed(args.random_seed), callback=progress)
            best = int(ms.best_seed[0])
            result = ms.all[ms.index(0, best)]
            result.initial = on["init"]  # the problem's initial trajectory (seed 0), not the perturbed seed
            seeds = seed_report(ms, best)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    plan_s = time.perf_counter() - t_plan
    result = on_cpu(result)

    # ---------------------------------------------------------------- timed, and checked again as timed
    if args.duration == "demos" and min_duration(args, demos) is None:
        warnings.append("--duration demos: the demonstrations carry no time stamps; timed as fast as the limits allow")
        print(f"tgo plan: warning: {warnings[-1]}", file=sys.stderr)
    timed, check = time_and_check(robot, result.trajectory[0].numpy(), obstacles.scene, limits, args.rate,
                                  min_duration(args, demos))

    # ---------------------------------------------------------------- outputs (staged, then moved)
    if args.seeds == 1:
        seeds = seed_report(None, 0, result)
    metrics = plan_metrics(args, robot, demos, context, obstacles, cfg, result, cond, warnings, plan_s,
                           time.perf_counter() - t0, timed, check)
    metrics["seeds"].update(seeds)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        written = write_outputs(stage, robot, aligned, cond, obstacles, result, metrics, timed)
        move_outputs(stage, out, written)
    finally:
        shutil.rmtree(stage, ignore_errors=True)

    waypoints_ok = bool(result.collision_free[0]) and bool(result.within_limits[0])
    ok = waypoints_ok and check.ok
    status = ("collision-free" if ok else "NOT collision-free" if not bool(result.collision_free[0])
              else "outside the joint limits" if not bool(result.within_limits[0]) else "NOT collision-free as timed"
              if not check.collision_free else "outside the limits as timed")
    clearance = metrics["min_clearance_m"]
    gap = "no obstacles" if clearance is None else f"min clearance {clearance * 1000:.1f} mm"
    ended = result.status_names[0]
    how = {"converged": "converged in", "stalled": "stalled after", "max_iterations": "stopped at the cap of",
           "backed_off": "backed off after"}[ended]
    print(f"tgo plan: {status}: {gap}, {how} {int(result.iterations[0])} iterations ({int(result.evaluations[0])} "
          f"evaluations), {plan_s:.2f} s; {timing_line(timed, check)}; wrote {', '.join(written)} to {out}")
    if waypoints_ok:  # the waypoints passed: what the timed trajectory between them met
        for problem in check.problems():
            print(f"tgo plan: {problem}, where the waypoints' check passes")
    if args.seeds > 1:
        rows = "; ".join(f"{r['seed']}: {r['status']}, cost {r['cost']:.6g}, "
                         f"{'collision-free' if r['collision_free'] else 'in collision'}"
                         + ("" if r["within_limits"] else ", outside the limits") for r in seeds["per_seed"])
        print(f"tgo plan: seed {seeds['kept']} of {args.seeds} kept ({seeds['rule']}); seeds {rows}")
    if not bool(result.collision_free[0]) and args.seeds == 1:
        print(f"tgo plan: hint: the plan ended ({ended}) in collision, in a local minimum of the cost or on its way to "
              "one; --seeds 4 starts from several initial trajectories and keeps the best collision-free one",
              file=sys.stderr)
    if bool(result.backed_off[0]):
        print("tgo plan: warning: the optimization met a NaN/inf cost and backed off its step; the trajectory is the "
              "best finite one reached", file=sys.stderr)
    return EXIT_OK if ok else EXIT_COLLISION
