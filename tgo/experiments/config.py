"""Typed schemas of the Hydra experiment configs (``conf/``).

They are registered in Hydra's ConfigStore by :func:`register`, so a bad value or an unknown
key fails with Hydra's own message. The planner blocks ``optimizer`` and ``tgo`` are built from
:class:`tgo.PlannerConfig`'s own fields (:func:`planner_schema`): the same names, defaults and
checks; the ``timing`` block is checked by :func:`timing_config`, which the experiments call
before they plan. Lengths are in metres.

Example::

    cfg = compose(PlanarConfig, "planar", overrides={"optimizer.iterations": 50})
    planner_config(cfg, "tgo").iterations        # 50
    timing_config(cfg).rate                      # 100.0 (Hz)
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import Optional

from tgo.core.checked_fields import check_fields, field_type, flag, number
from tgo.optim.planner_config import (CostScale, GradientSource, Method, PlannerConfig, Spread, Step, Weights,
                                      check_combinations)

__all__ = [
    "PlannerName",
    "SceneKind",
    "SpreadName",
    "GradientName",
    "StepName",
    "CostScaleName",
    "ChoiceEnum",
    "name_enum",
    "planner_schema",
    "PlannerGroup",
    "SceneConfig",
    "RobotConfig",
    "WeightsConfig",
    "OptimizerConfig",
    "TgoParams",
    "ChompParams",
    "TimingConfig",
    "ExperimentConfig",
    "PlanarConfig",
    "HumanConfig",
    "register",
    "planner_config",
    "timing_config",
    "compose",
    "CONF_DIR",
]


class ChoiceEnum(enum.Enum):
    """A config choice whose ``str()`` is its value, so that an interpolation such as the run
    folder's ``${scene.kind}_${planner.method}`` reads ``late_tgo``."""

    def __str__(self) -> str:
        return str(self.value)


def name_enum(name: str, values, module: str) -> type[enum.Enum]:
    """A :class:`ChoiceEnum` whose members are named by their values (Hydra reads a YAML string as
    a member's name): ``values`` are strings or the members of a :mod:`tgo.optim.planner_config`
    mode Enum. ``module`` is the defining module's ``__name__`` (enums are pickled by reference)."""
    names = [v.value if isinstance(v, enum.Enum) else str(v) for v in values]
    return ChoiceEnum(name, [(v, v) for v in names], module=module, qualname=name)


PlannerName = name_enum("PlannerName", Method, __name__)
SceneKind = name_enum("SceneKind", ("early", "late", "random"), __name__)
SpreadName = name_enum("SpreadName", Spread, __name__)
GradientName = name_enum("GradientName", GradientSource, __name__)
StepName = name_enum("StepName", Step, __name__)
CostScaleName = name_enum("CostScaleName", CostScale, __name__)
_HYDRA_ENUMS = {Method: PlannerName, Spread: SpreadName, GradientSource: GradientName, Step: StepName,
                CostScale: CostScaleName}


def planner_schema(name: str, names, doc: str) -> type:
    """A Hydra schema (a dataclass) of the :class:`tgo.PlannerConfig` fields ``names``, in
    PlannerConfig's order: the same defaults, its string modes as :func:`name_enum` Enums, and
    the same checks of every value when an instance is built (as PlannerConfig runs them)."""
    spec = []
    for f in dataclasses.fields(PlannerConfig):
        if f.name not in names:
            continue
        kind = field_type(f)
        if kind in _HYDRA_ENUMS:  # Hydra checks the member; the planner resolves its value
            hydra = _HYDRA_ENUMS[kind]
            spec.append((f.name, hydra, dataclasses.field(default=hydra(kind.resolve(f.default).value))))
        else:
            spec.append((f.name, kind, dataclasses.field(default=f.default, metadata=f.metadata)))

    def __post_init__(self):
        check_fields(self, name)
        check_combinations(self, name)

    namespace = {"__doc__": doc, "__module__": __name__, "__qualname__": name, "__post_init__": __post_init__}
    return dataclasses.make_dataclass(name, spec, namespace=namespace)


@dataclasses.dataclass
class PlannerGroup:
    method: PlannerName = PlannerName.tgo


@dataclasses.dataclass
class SceneConfig:
    """``early``/``late``: one circle of ``radius`` on the demo mean's EE path at ``phase``,
    shifted by ``offset``. ``random``: ``trials`` scenes, each with one circle at a uniform
    phase in ``phase_range`` and an offset drawn uniformly in a disc of radius ``offset_max``,
    redrawn until the start and goal poses clear it by ``endpoint_clearance``."""

    kind: SceneKind = SceneKind.early
    phase: float = 0.25
    radius: float = 0.1
    offset: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0])
    trials: int = 100
    phase_range: list[float] = dataclasses.field(default_factory=lambda: [0.15, 0.85])
    offset_max: float = 0.03
    endpoint_clearance: float = 0.05


@dataclasses.dataclass
class RobotConfig:
    name: str = "planar3"


@dataclasses.dataclass
class WeightsConfig:
    """θ = [λ_smooth, λ_obs, λ_demo, λ_man] (eq. 10)."""

    smooth: float = 1.0
    obs: float = 1000.0
    demo: float = 0.01
    man: float = 0.0


TGO_FIELDS = ("margin_scale", "spread", "min_margin", "k_w1", "k_w2", "metric_normalize", "metric_floor")
TgoParams = planner_schema("TgoParams", TGO_FIELDS,
                           "Eq. 16 margins (ε = margin_scale, floored at min_margin) and eq. 29 metric.")
OptimizerConfig = planner_schema(
    "OptimizerConfig",
    [f.name for f in dataclasses.fields(PlannerConfig) if f.name not in ("method", "weights", "chomp_margin", *TGO_FIELDS)],
    "The cost scale, step and stopping settings of :class:`tgo.PlannerConfig` (same names, same meaning).",
)


@dataclasses.dataclass
class ChompParams:
    margin: float = 0.05


@dataclasses.dataclass
class TimingConfig:
    """Timed plans (:mod:`tgo.timing`): with ``enabled``, every planner's plan of the first problem
    timed by TOPP-RA within the robot's limits (URDF velocities, default accelerations), each
    scaled by its ``*_scale``, sampled at ``rate`` Hz and written into ``timed/<planner>/``."""

    enabled: bool = flag(False)
    rate: float = number(100.0, gt=0)  # Hz
    velocity_scale: float = number(1.0, gt=0)
    acceleration_scale: float = number(1.0, gt=0)

    def __post_init__(self):
        check_fields(self, "timing")


@dataclasses.dataclass
class ExperimentConfig:
    """What every experiment's config holds: seed, device, dtype and torch threads, the planner
    blocks that :func:`planner_config` reads, and the outputs to make (``timing``: the timed plans)."""

    seed: int = 1
    device: str = "cpu"
    dtype: str = "float64"
    threads: int = 1  # torch intra-op threads; 0 keeps torch's default (parallel sweeps want 1)
    planner: PlannerGroup = dataclasses.field(default_factory=PlannerGroup)
    weights: WeightsConfig = dataclasses.field(default_factory=WeightsConfig)
    optimizer: OptimizerConfig = dataclasses.field(default_factory=OptimizerConfig)
    tgo: TgoParams = dataclasses.field(default_factory=TgoParams)
    chomp: ChompParams = dataclasses.field(default_factory=ChompParams)
    timing: TimingConfig = dataclasses.field(default_factory=TimingConfig)
    compare: bool = True  # also run the other planner on the same scene(s), for figures and ratios
    rerun: bool = True
    figures: bool = True


@dataclasses.dataclass
class PlanarConfig(ExperimentConfig):
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)
    robot: RobotConfig = dataclasses.field(default_factory=RobotConfig)
    demos: Optional[str] = None  # .npz of demonstrations; None = the shipped planar set
    waypoints: int = 60
    align_smooth: float = 3.0  # Gaussian filter sigma (samples) after DTW alignment; 0 = none
    cov_floor: float = 0.01  # m, floor of the demos' per-waypoint standard deviation


@dataclasses.dataclass
class HumanConfig(PlanarConfig):
    """The recorded-human-motion experiment (:mod:`tgo.experiments.human`): the planar settings, the
    LASA shapes to run, how their drawn paths map into the workspace (m) and the IK rest posture
    (rad). ``scene`` places one obstacle per shape (kind ``random``, one trial, seed + shape index)."""

    shapes: Optional[list[str]] = None  # LASA shape names; None = all 30
    samples: int = 100  # points taken from each 1000-sample recording
    workspace_center: list[float] = dataclasses.field(default_factory=lambda: [0.7, 0.4])
    workspace_size: float = 0.6  # the longer side of the shape's bounding box, m
    q_rest: list[float] = dataclasses.field(default_factory=lambda: [-0.3, 1.2, 1.0])


def register() -> None:
    """Register the schemas with Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="planar_schema", node=PlanarConfig)
    cs.store(name="human_schema", node=HumanConfig)
    cs.store(group="planner", name="tgo_schema", node=PlannerGroup)
    cs.store(group="scene", name="scene_schema", node=SceneConfig)
    cs.store(group="robot", name="robot_schema", node=RobotConfig)
    cs.store(group="weights", name="weights_schema", node=WeightsConfig)


CONF_DIR = Path(__file__).resolve().parents[2] / "conf"  # the checkout's conf/ (editable installs)


def compose(schema, name: str, groups: dict | None = None, overrides: dict | None = None, conf_dir: Path | None = None):
    """An experiment config without Hydra's app machinery (e.g. inside another Hydra app):
    ``conf/<name>.yaml`` with its defaults list resolved (``groups`` picks other options, as
    ``group=option`` on the command line does), merged onto the typed ``schema`` so unknown keys
    and bad types fail as they would in Hydra, then ``overrides`` (dotted keys) on top."""
    from omegaconf import OmegaConf

    conf_dir = Path(conf_dir or CONF_DIR)
    base = OmegaConf.load(conf_dir / f"{name}.yaml")
    defaults = base.pop("defaults", [])
    base.pop("hydra", None)
    cfg = OmegaConf.structured(schema)
    groups = dict(groups or {})
    for entry in defaults:
        if not isinstance(entry, (dict,)) and not OmegaConf.is_dict(entry):
            continue  # the schema itself and _self_
        (group, option), = entry.items()
        option = groups.pop(group, option)
        cfg = OmegaConf.merge(cfg, {group: OmegaConf.load(conf_dir / group / f"{option}.yaml")})
    if groups:
        raise ValueError(f"config '{name}': unknown config groups {sorted(groups)}")
    cfg = OmegaConf.merge(cfg, base)
    for key, value in (overrides or {}).items():
        OmegaConf.update(cfg, key, value, merge=True)
    return cfg


def _plain(node) -> dict:
    """A config node (DictConfig or dataclass) as a dict of plain values (enums by value)."""
    if dataclasses.is_dataclass(node):
        items = {f.name: getattr(node, f.name) for f in dataclasses.fields(node)}
    else:
        from omegaconf import OmegaConf

        items = OmegaConf.to_container(node, resolve=True)
    return {k: (v.value if isinstance(v, enum.Enum) else v) for k, v in items.items()}


def planner_config(cfg, method: str) -> PlannerConfig:
    """A :class:`tgo.PlannerConfig` for ``method`` from an experiment config (DictConfig or
    dataclass): the ``optimizer`` and ``tgo`` blocks map one to one onto its fields."""
    w = cfg.weights
    return PlannerConfig(
        method=method,
        weights=Weights(float(w.smooth), float(w.obs), float(w.demo), float(w.man)),
        chomp_margin=cfg.chomp.margin,
        **_plain(cfg.optimizer),
        **_plain(cfg.tgo),
    )


def timing_config(cfg) -> TimingConfig:
    """The checked ``timing`` block of an experiment config (DictConfig or dataclass): ValueError
    naming the field for a value that is not allowed (a rate or scale that is not positive and finite)."""
    return TimingConfig(**_plain(cfg.timing))
