"""tgo: demonstration-guided covariant trajectory optimization (Osa et al., RA-L 2017).

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(60)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    scene = tgo.Scene.spheres(torch.tensor([[0.9, 0.6]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    result = tgo.Planner(robot, tgo.PlannerConfig(method="tgo")).plan(guide.mean_q, scene, guide)
"""

from importlib import resources as _resources
from pathlib import Path as _Path

from .banded import (
    BandedCholesky,
    BlockBandedCholesky,
    banded_from_dense,
    banded_to_dense,
    block_banded_from_dense,
    block_banded_matvec,
    block_banded_to_dense,
    solve_banded_spd,
)
from .costs import CostTerm, DemonstrationCost, ManipulabilityCost, ObstacleCost, SmoothnessCost, TermEvaluation
from .demos import Demonstrations
from .distribution import ConditionalDistribution, TrajectoryDistribution
from .planner import (
    CostScale,
    GradientSource,
    Method,
    PlanResult,
    PlanStatus,
    Planner,
    PlannerConfig,
    Step,
    Weights,
    collision_check,
    metric_weights,
)
from .ik import IKResult, inverse_kinematics
from .kinematics import KinematicTree
from .multistart import MultiStartResult, plan_multistart
from .robot import BodySpheres, Robot
from .scene import Scene
from .spheres import SphereFit, SphereFitConfig, fit_urdf

__version__ = "0.1.0"


def data_path(name: str) -> _Path:
    """Path of a data file shipped in ``tgo/data`` (e.g. ``"planar_demos.npz"``)."""
    return _Path(str(_resources.files("tgo") / "data" / name))


__all__ = [
    "BandedCholesky",
    "BlockBandedCholesky",
    "BodySpheres",
    "ConditionalDistribution",
    "CostScale",
    "CostTerm",
    "DemonstrationCost",
    "Demonstrations",
    "GradientSource",
    "IKResult",
    "KinematicTree",
    "ManipulabilityCost",
    "Method",
    "MultiStartResult",
    "ObstacleCost",
    "PlanResult",
    "PlanStatus",
    "Planner",
    "PlannerConfig",
    "Robot",
    "Scene",
    "SmoothnessCost",
    "SphereFit",
    "SphereFitConfig",
    "Step",
    "TermEvaluation",
    "TrajectoryDistribution",
    "Weights",
    "banded_from_dense",
    "banded_to_dense",
    "block_banded_from_dense",
    "block_banded_matvec",
    "block_banded_to_dense",
    "collision_check",
    "data_path",
    "inverse_kinematics",
    "fit_urdf",
    "metric_weights",
    "plan_multistart",
    "solve_banded_spd",
]
