"""The planner settings of ``tgo plan`` (``--config`` and the planner flags) and its ``--device``.

Example::

    cfg = planner_config(build_parser().parse_args(["plan", ..., "--config", "planner.yaml", "--iterations", "50"]))
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from tgo.optim.planner_config import PlannerConfig

# the weights of `tgo plan` where neither --config nor --weights sets them (with cost_scale:
# normalized, its default): a plan as smooth as the demonstrations' mean, one standard deviation
# from their mean, and the obstacle term in metres, on any robot
NORMALIZED_WEIGHTS = {"smooth": 1.0, "obs": 1000.0, "demo": 1.0, "man": 0.0}


def planner_config(args) -> "PlannerConfig":
    """PlannerConfig from ``--config`` (a YAML mapping of PlannerConfig fields; nothing is
    evaluated) and the command-line flags, which take precedence. PlannerConfig checks every key
    and value itself; what it refuses is reported as an InputError."""
    from tgo.inputs import InputError, read_yaml
    from tgo.optim.planner_config import PlannerConfig, Weights

    values: dict = {}
    if args.config:
        data = read_yaml(Path(args.config), "planner config")
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise InputError(f"planner config: {args.config}: expected a mapping of PlannerConfig fields, got {type(data).__name__}")
        try:  # the file's own values first, so that what it gets wrong is reported with its name
            # (with --step, which decides whether the file's gradient is allowed)
            PlannerConfig.from_mapping({**data, **({"step": args.step} if args.step is not None else {})})
        except ValueError as exc:
            raise InputError(f"{args.config}: {exc}") from None
        values.update(data)
    if args.method is not None:
        values["method"] = args.method
    if args.iterations is not None:
        values["iterations"] = args.iterations
    if args.step is not None:
        values["step"] = args.step
    if args.compile is not None:
        values["compile"] = args.compile
    if args.weights is not None:
        values["weights"] = list(args.weights)  # PlannerConfig checks them (an InputError below)
    if args.cost_scale is not None:
        values["cost_scale"] = args.cost_scale
    # the command's defaults are for a robot it has not seen: weights that carry over (see README)
    values.setdefault("cost_scale", "normalized")
    if str(values["cost_scale"]).lower() == "normalized":
        values.setdefault("weights", Weights(**NORMALIZED_WEIGHTS))
    try:
        return PlannerConfig.from_mapping(values)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def default_planner_config() -> "PlannerConfig":
    """What ``tgo plan`` plans with when neither ``--config`` nor a planner flag is given."""
    from tgo.optim.planner_config import PlannerConfig, Weights

    return PlannerConfig(cost_scale="normalized", weights=Weights(**NORMALIZED_WEIGHTS))


def set_threads(n: int) -> None:
    """``--threads``: torch's intra-op threads (0 keeps torch's own choice)."""
    import torch

    from tgo.inputs import InputError

    if n < 0:
        raise InputError(f"--threads: expected an integer >= 0, got {n}")
    if n:
        torch.set_num_threads(n)


def torch_device(name: str):
    import torch

    from tgo.inputs import InputError

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise InputError(f"--device: '{name}' is not a torch device (cpu, cuda, cuda:0, ...)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"--device: '{name}' requested, but CUDA is not available to this torch build "
                         f"({torch.__version__})")
    if device.type not in ("cpu", "cuda"):
        raise InputError(f"--device: expected cpu or cuda, got '{name}'")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise InputError(f"--device: '{name}' requested, but only {torch.cuda.device_count()} CUDA device(s) exist")
    return device


def output_folder(name) -> Path:
    """``--out``: the folder, checked to be a folder (or not yet there) and writable, before any work."""
    import os

    from tgo.inputs import InputError

    out = Path(name)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    existing = next(p for p in (out, *out.absolute().parents) if p.exists())
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"--out: cannot write into {existing} (permission denied)")
    return out


def robot_from_args(args):
    """The robot of the robot flags (``--robot``, ``--ee-link``, body spheres, fixed joints and
    limits), with joint limits required."""
    from tgo import inputs
    from tgo.cli.arguments import sphere_options

    robot = inputs.load_robot(args.robot, args.ee_link, args.body_spheres, dict(args.fixed_joint) or None, args.task_axes,
                              args.package_path, dict(args.joint_limit) or None, sphere_options(args),
                              sphere_cache=not args.no_sphere_cache)
    inputs.require_joint_limits(robot)
    return robot
