"""tgo: demonstration-guided covariant trajectory optimization (Osa et al., RA-L 2017).

Example::

    import torch, tgo
    robot = tgo.Robot.builtin("planar3")
    demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(60)
    guide = tgo.TrajectoryDistribution(robot, demos).condition()
    scene = tgo.Scene.spheres(torch.tensor([[0.9, 0.6]], dtype=torch.float64), torch.tensor([0.1], dtype=torch.float64))
    result = tgo.Planner(robot, tgo.PlannerConfig(method="tgo")).plan(guide.mean_q, scene, guide)
"""

from tgo.scene.clearance import configuration_clearance
from tgo.optim.cost_term import CostTerm, TermEvaluation
from tgo.optim.costs import DemonstrationCost, ManipulabilityCost, ObstacleCost, SmoothnessCost
from tgo.demos.demonstrations import Demonstrations
from tgo.demos.distribution import ConditionalDistribution, TrajectoryDistribution
from tgo.optim.planner_config import CostScale, GradientSource, Method, PlannerConfig, Step, Weights
from tgo.optim.plan_result import PlanResult, PlanStatus
from tgo.optim.planner import Planner
from tgo.scene.collision_check import collision_check
from tgo.robot.ik import IKResult, inverse_kinematics
from tgo.optim.multistart import MultiStartResult, plan_multistart
from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.robot.robot import Robot
from tgo.scene.scene import Scene
from tgo.robot.spheres.fit import SphereFit, SphereFitConfig, fit_urdf
from tgo.core.package_data import __version__, data_path
from tgo.timing.limits import MotionLimits, motion_limits
from tgo.timing.parameterize import TimedTrajectory, time_parameterize
from tgo.timing.timed_check import TimedCheck, check_timed

__all__ = [
    "BodySpheres",
    "ConditionalDistribution",
    "CostScale",
    "CostTerm",
    "DemonstrationCost",
    "Demonstrations",
    "GradientSource",
    "IKResult",
    "MotionLimits",
    "ManipulabilityCost",
    "Method",
    "MultiStartResult",
    "ObstacleCost",
    "Planner",
    "PlannerConfig",
    "PlanResult",
    "PlanStatus",
    "Robot",
    "Scene",
    "SmoothnessCost",
    "SphereFit",
    "SphereFitConfig",
    "Step",
    "TermEvaluation",
    "TimedCheck",
    "TimedTrajectory",
    "TrajectoryDistribution",
    "Weights",
    "check_timed",
    "collision_check",
    "configuration_clearance",
    "data_path",
    "fit_urdf",
    "inverse_kinematics",
    "motion_limits",
    "plan_multistart",
    "time_parameterize",
]
