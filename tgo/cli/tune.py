"""``tgo tune``: tune the planner's weights and margins from obstacle-avoiding demonstrations.

It takes ``tgo plan``'s robot, guide demonstrations and planner flags, and a listing of avoiding
demonstrations with their scenes (:func:`tgo.inputs.load_avoiding`), checks all of them before
anything is written, tunes by CMA-ES on the training demonstrations (:func:`tgo.tuning.tuner.tune`),
and evaluates the result, and ``tgo plan``'s default, on the held-out ones (or by k-fold
cross-validation when the listing gives no split). Into ``--out`` it writes ``tuned.yaml``
(what ``tgo plan --config`` reads), ``metrics.json``, ``plans.npz`` (every demonstration with
its tuned and default plans), ``convergence.png``, ``tuning.rrd`` and, during the run,
``checkpoint.json``, which a rerun with the same inputs resumes from.

Example::

    tgo tune --robot panda --demos tgo/data/panda_demos.npz --smooth 3 \\
             --avoiding tgo/data/panda_tuning/avoiding.yaml --out runs/panda_tune
    tgo plan --robot panda --demos tgo/data/panda_demos.npz --smooth 3 --context 0.5 0.02 0.015 \\
             --obstacles scene.yaml --config runs/panda_tune/tuned.yaml --out runs/panda_tuned
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from tgo.cli.codes import EXIT_OK
from tgo.cli.settings import output_folder, robot_from_args, default_planner_config, planner_config, set_threads, torch_device

OUTPUT_FILES = ("tuned.yaml", "metrics.json", "plans.npz", "convergence.png", "tuning.rrd")


def _log(args, message: str) -> None:
    if not args.quiet:
        print(f"tgo: {message}", file=sys.stderr)


def _check_flags(args) -> None:
    from tgo.inputs import InputError

    for name in ("popsize", "generations", "seed", "max_problems"):
        v = getattr(args, name)
        low = 2 if name == "popsize" else 1
        if v is not None and v < low:
            raise InputError(f"--{name.replace('_', '-')}: expected an integer >= {low}, got {v}")
    if args.widen is not None and args.widen < 0:
        raise InputError(f"--widen: expected an integer >= 0, got {args.widen}")
    if args.folds < 2:
        raise InputError(f"--folds: expected at least 2, got {args.folds}")
    if args.grid and args.grid < 2:
        raise InputError(f"--grid: expected 0 (none) or at least 2 values per parameter, got {args.grid}")
    if args.waypoints < 3:
        raise InputError(f"--waypoints: expected at least 3, got {args.waypoints}")
    if args.smooth < 0:
        raise InputError(f"--smooth: expected >= 0 samples, got {args.smooth}")
    if not args.collision_weight >= 0:
        raise InputError(f"--collision-weight: expected >= 0, got {args.collision_weight}")
    tol = args.penetration_tolerance
    if tol is not None and not (math.isfinite(tol) and tol >= 0):
        raise InputError(f"--penetration-tolerance: expected >= 0 m, got {tol}")


def _folds(n: int, k: int) -> list[list[int]]:
    """k interleaved folds of n demonstrations (fold j: every k-th from j)."""
    k = min(k, n)
    return [list(range(j, n, k)) for j in range(k)]


def _tuned_config(base, values: dict):
    from tgo.optim.planner_config import TERM_NAMES, Weights

    weights = Weights(**{n: float(values[n]) for n in TERM_NAMES})
    return dataclasses.replace(base, weights=weights, **{k: float(v) for k, v in values.items() if k not in TERM_NAMES})


def cmd_tune(args) -> int:
    import torch

    from tgo import inputs
    from tgo.demos.distribution import TrajectoryDistribution
    from tgo.inputs import InputError
    from tgo.inputs.avoiding import DEFAULT_PENETRATION_TOLERANCE
    from tgo.tuning.tuner import tune
    from tgo.tuning.objective import Objective
    from tgo.tuning.report import grid_search, report_lines, sensitivity
    from tgo.tuning.checkpoint import CHECKPOINT_VERSION
    from tgo.tuning.space import SearchSpace
    from tgo.cli.search import search_config

    t0 = time.perf_counter()
    _check_flags(args)
    base = planner_config(args)  # --config and the planner flags; without them, tgo plan's defaults
    default = default_planner_config()
    tcfg = search_config(args.search, base, {"popsize": args.popsize, "generations": args.generations,
                                             "seed": args.seed, "widen": args.widen})
    device = torch_device(args.device)
    set_threads(args.threads)
    out = output_folder(args.out)

    # ---------------------------------------------------------------- inputs (all checked before any output)
    robot = robot_from_args(args)
    trim = inputs.DEFAULT_TRIM_STILL if args.trim_still is None else args.trim_still
    demos = inputs.load_demonstrations(args.demos, robot, args.topic, args.split_gap, trim)
    tol = DEFAULT_PENETRATION_TOLERANCE if args.penetration_tolerance is None else args.penetration_tolerance
    avoiding = inputs.load_avoiding(args.avoiding, robot, demos.context_dim, args.voxel, args.units, tol,
                                    require_heldout=not args.no_heldout)
    M = len(avoiding)
    has_split = avoiding[0].split is not None
    if not has_split and not args.no_heldout and M < 2:
        raise InputError(f"avoiding demonstrations: {args.avoiding}: cross-validation needs at least 2 demonstrations, "
                         "got 1; add demonstrations or pass --no-heldout")
    warnings = [w for a in avoiding for w in a.obstacles.warnings]
    _log(args, f"robot '{robot.name}': {robot.dof} joints, {robot.num_body_spheres} body spheres; {demos.num_demos} guide "
               f"demonstrations; {M} avoiding demonstrations from {args.avoiding}")
    aligned = demos.align() if args.align == "dtw" else demos
    if args.smooth > 0:
        aligned = aligned.smooth(args.smooth)
    aligned = aligned.resample(args.waypoints)
    contexts = None if demos.context_dim is None else np.stack([a.context for a in avoiding])
    try:  # the guide as tgo plan builds it, conditioned on each avoiding demonstration's context
        dist = TrajectoryDistribution(robot, aligned, bandwidth=args.bandwidth, cov_floor=args.cov_floor)
        full = Objective.from_demonstrations(robot, base, dist, [a.q for a in avoiding],
                                             [a.obstacles.scene for a in avoiding], contexts, space=args.space,
                                             max_problems=args.max_problems, device=device,
                                             collision_weight=args.collision_weight)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    for message in warnings:
        print(f"tgo tune: warning: {message}", file=sys.stderr)

    # ---------------------------------------------------------------- tuning (checkpoints in --out)
    names = [a.name for a in avoiding]
    if has_split:
        train = [i for i, a in enumerate(avoiding) if a.split == "train"]
        heldout = [i for i, a in enumerate(avoiding) if a.split == "heldout"]
        folds = []
    else:
        train, heldout = list(range(M)), []
        folds = [] if args.no_heldout else _folds(M, args.folds)
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    try:
        fold_results = []
        for j, fold in enumerate(folds):  # cross-validation: tune without the fold, evaluate on it
            rest = [i for i in range(M) if i not in fold]
            _log(args, f"cross-validation fold {j + 1} of {len(folds)}: tuning on {len(rest)}, holding out {[names[i] for i in fold]}")
            r = tune(full.subset(rest), tcfg, checkpoint=out / f"checkpoint_fold{j}.json", progress=progress,
                     label=f"fold {j + 1}/{len(folds)}")
            fold_results.append((fold, r))
        _log(args, f"tuning on {len(train)} demonstrations: {tcfg.space.describe()}")
        result = tune(full.subset(train), tcfg, checkpoint=out / "checkpoint.json", progress=progress, label="CMA-ES")
    except ValueError as exc:  # a checkpoint written for other inputs
        if "checkpoint" in str(exc):
            raise InputError(f"--out: {exc}") from None
        raise

    # ---------------------------------------------------------------- evaluation
    tuned = _tuned_config(base, result.values_best)
    ev_tuned = full.with_config(tuned).evaluate(tuned.weights.as_tensor(full.demos)[None].cpu().numpy())
    ev_default = full.with_config(default).evaluate(default.weights.as_tensor(full.demos)[None].cpu().numpy())

    def part(ev, rows):
        return float(ev.per_demo[0, rows].sum()) if rows else None

    heldout_L = part(ev_tuned, heldout)
    cv = None
    if folds:
        per = np.full(M, np.nan)
        for fold, r in fold_results:
            cfg_k = _tuned_config(base, r.values_best)
            ev_k = full.subset(fold).with_config(cfg_k).evaluate(cfg_k.weights.as_tensor(full.demos)[None].cpu().numpy())
            per[fold] = ev_k.per_demo[0]
        heldout_L = float(per.sum())
        cv = {"folds": [[names[i] for i in f] for f in folds], "heldout_L_per_demo": per.tolist(),
              "values_best": [r.values_best for _, r in fold_results],
              "on_bound": [r.on_bound for _, r in fold_results]}
    heldout_rows = heldout if heldout else (list(range(M)) if folds else [])
    report = sensitivity(full.subset(train).with_config(base), SearchSpace.from_dict(result.space),
                         result.values_best)
    grid = None
    if args.grid:
        if not heldout_rows:
            raise InputError("--grid: needs held-out demonstrations (a split, or cross-validation)")
        grid = grid_search(full.subset(heldout_rows).with_config(base), SearchSpace.from_dict(result.space),
                           args.grid).to_dict()

    metrics = {
        "tuned": result.values_best,
        "default": {**{n: float(v) for n, v in dataclasses.asdict(default.weights).items()},
                    **{n: float(getattr(default, n)) for n in result.settings_best}},
        "train_L": part(ev_tuned, train), "train_L_default": part(ev_default, train),
        "heldout_L": heldout_L, "heldout_L_default": part(ev_default, heldout_rows),
        "heldout": "split" if heldout else ("cross-validation" if folds else None),
        "search": {"initial": tcfg.space.to_dict(), "final": result.space, "popsize": tcfg.popsize,
                   "generations": tcfg.generations, "seed": tcfg.seed, "sigma0": tcfg.sigma0, "widen": tcfg.widen,
                   "widen_generations": tcfg.widen_generations, "init": tcfg.init, "space": args.space,
                   "collision_weight": args.collision_weight},
        "on_bound": result.on_bound,
        "widenings": result.widenings,
        "sensitivity": report,
        "final_std": result.final_std,
        "history": {"L_history": result.L_history, "best_so_far": result.best_so_far,
                    "mean_history": result.mean_history, "sigma_history": result.sigma_history,
                    "penalties_history": result.penalties_history},
        "per_demo": [{"name": a.name, "split": a.split or ("cross-validation" if folds else "train"),
                      "demo": str(a.path), "scene": [str(f) for f in a.files],
                      "context": None if a.context is None else a.context.tolist(),
                      "L_tuned": float(ev_tuned.per_demo[0, i]), "L_default": float(ev_default.per_demo[0, i]),
                      "distance_tuned": float(ev_tuned.distance[0, i]), "distance_default": float(ev_default.distance[0, i]),
                      "penetration_tuned_m": float(ev_tuned.penetration[0, i]),
                      "penetration_default_m": float(ev_default.penetration[0, i]),
                      "collision_free_tuned": bool(ev_tuned.collision_free[0, i]),
                      "collision_free_default": bool(ev_default.collision_free[0, i]),
                      "demo_min_clearance_m": float(a.min_clearance)}
                     for i, a in enumerate(avoiding)],
        "cross_validation": cv,
        "grid": grid,
        "evaluations": result.evaluations, "generations": result.generations, "penalties": result.penalties,
        "plan_errors": result.errors, "resumed_from": result.resumed_from, "stop": result.stop,
        "tuning_time_s": result.wall_time_s, "checkpoint_version": CHECKPOINT_VERSION,
        "robot": {"name": robot.name, "dof": robot.dof, "joint_names": robot.joint_names,
                  "end_effector": robot.end_effector_link, "body_spheres": robot.num_body_spheres},
        "guide": {"demos": [str(p) for p in args.demos], "count": demos.num_demos, "context_dim": demos.context_dim,
                  "align": args.align, "smooth": args.smooth, "waypoints": args.waypoints, "bandwidth": args.bandwidth,
                  "cov_floor": args.cov_floor},
        "avoiding": {"listing": str(args.avoiding), "count": M, "train": [names[i] for i in train],
                     "heldout": [names[i] for i in heldout], "penetration_tolerance_m": tol},
        "planner": json.loads(json.dumps(dataclasses.asdict(tuned), default=lambda v: getattr(v, "value", str(v)))),
        "device": args.device,
        "warnings": warnings,
    }
    if metrics["heldout_L"] is not None and metrics["heldout_L_default"]:
        metrics["ratio_heldout"] = metrics["heldout_L"] / metrics["heldout_L_default"]
    if metrics["train_L_default"]:
        metrics["ratio_train"] = metrics["train_L"] / metrics["train_L_default"]
    if grid is not None and heldout:
        metrics["ratio_heldout_to_grid"] = metrics["heldout_L"] / grid["best_L"]
    metrics["total_time_s"] = time.perf_counter() - t0

    # ---------------------------------------------------------------- outputs (staged, then moved)
    flags = f"--align {args.align} --smooth {args.smooth:g} --waypoints {args.waypoints} --bandwidth {args.bandwidth:g} --cov-floor {args.cov_floor:g}"
    header = (f"planner settings tuned by tgo tune on {args.avoiding} ({len(train)} demonstrations, seed {tcfg.seed});\n"
              f"L = {metrics['train_L']:.6g} on them (tgo plan's default: {metrics['train_L_default']:.6g})"
              + (f", held-out {heldout_L:.6g} (default {metrics['heldout_L_default']:.6g})" if heldout_L is not None else "")
              + f".\nPlan with the guide demonstrations processed as when tuning:\n  tgo plan ... {flags} --config tuned.yaml")
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent if out.parent.exists() else None))
    try:
        (stage / "tuned.yaml").write_text(tuned.to_yaml(header))
        (stage / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=True) + "\n")
        t = np.linspace(0.0, 1.0, full.demos.shape[1])
        np.savez(stage / "plans.npz", time=t, names=np.array(names), split=np.array([a.split or "" for a in avoiding]),
                 demos=full.demos.cpu().numpy(), tuned=ev_tuned.trajectories[0].cpu().numpy(),
                 default=ev_default.trajectories[0].cpu().numpy(), initial=full.init.cpu().numpy(),
                 joint_names=np.array(robot.joint_names))
        _figure(stage / "convergence.png", result, metrics)
        _recording(stage / "tuning.rrd", robot, avoiding, full, ev_tuned, ev_default, result)
        for name in OUTPUT_FILES:
            (stage / name).replace(out / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)

    # ---------------------------------------------------------------- summary
    values = ", ".join(f"{k} {v:.4g}" for k, v in result.values_best.items() if k in tcfg.searched)
    line = f"tgo tune: {values}; L {metrics['train_L']:.4g} on {len(train)} training demonstrations (default {metrics['train_L_default']:.4g})"
    if heldout_L is not None:
        what = "held-out" if heldout else "cross-validated"
        line += f", {heldout_L:.4g} {what} (default {metrics['heldout_L_default']:.4g}, ratio {metrics['ratio_heldout']:.3f})"
    print(f"{line}; {result.evaluations} evaluations, {result.wall_time_s:.1f} s; wrote {', '.join(OUTPUT_FILES)} to {out}")
    for line in report_lines(result.on_bound, result.widenings, report, tcfg.searched):
        print(f"tgo tune: {line}")
    free = ev_tuned.collision_free[0]
    if not free.all():
        bad = [names[i] for i in np.flatnonzero(~free)]
        print(f"tgo tune: warning: the tuned plans of {bad} are not collision-free", file=sys.stderr)
    return EXIT_OK


def _figure(path: Path, result, metrics: dict) -> None:
    from tgo.viz.figures import plot_convergence

    ref = {"default (train)": metrics["train_L_default"]}
    plot_convergence(path, {"best of generation": np.array(result.L_history), "best so far": np.array(result.best_so_far)},
                     ylabel="L, eq. 31 (train)", reference=ref, xlabel="generation")


def _recording(path: Path, robot, avoiding, full, ev_tuned, ev_default, result) -> None:
    import torch

    from tgo.viz.drawing import COLORS
    from tgo.viz.recording import Recording

    def ee(q):
        return robot.end_effector(torch.as_tensor(q).cpu())[0]

    with Recording(path, application_id="tgo_tune", recording_name=f"tgo tune ({robot.name})") as rec:
        for i, a in enumerate(avoiding):
            root = f"world/{a.split or 'demos'}/{a.name}"
            for k, pts in enumerate(a.obstacles.clouds):
                rec.log_points(pts, f"{root}/pointcloud/{k}", color=COLORS["points"], radii=0.002)
            rec.log_scene(a.obstacles.scene, entity=f"{root}/scene")
            rec.log_path("demonstration", ee(full.demos[i]), entity=f"{root}/demonstration", color=(0, 0, 0, 255))
            rec.log_path("guide mean", ee(full.init[i]), entity=f"{root}/guide_mean", color=(150, 150, 150, 255))
            rec.log_path("tuned", ee(ev_tuned.trajectories[0, i]), entity=f"{root}/tuned")
            rec.log_path("default", ee(ev_default.trajectories[0, i]), entity=f"{root}/default", color=(30, 80, 220, 255))
        rec.log_costs("tuning", {"best_of_generation": np.array(result.L_history),
                                 "best_so_far": np.array(result.best_so_far)}, plot="L per generation")
