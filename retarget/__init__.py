"""Retargeting: kinematics of any MuJoCo model, IK, trajectory refinement, robots.

The tangent-space convention every piece shares is documented in
:mod:`retarget.kinematics`.
"""

from retarget.casadi_kinematics import CasadiKinematics
from retarget.ik import IKResult, JointLimitProjector, solve_ik
from retarget.kinematics import JointLayout, Kinematics, MujocoKinematics, PointSet
from retarget.simulate import Rollout, SimulateOptions, simulate

__all__ = [
    "CasadiKinematics",
    "IKResult",
    "JointLayout",
    "JointLimitProjector",
    "Kinematics",
    "MujocoKinematics",
    "PointSet",
    "Rollout",
    "SimulateOptions",
    "simulate",
    "solve_ik",
]

# Robot retargeting (mapping, automap, scale, to_robot, robot_motion).
from retarget.automap import propose_mapping
from retarget.mapping import (
    Foot,
    Frame,
    Mapping,
    PointMap,
    ScaleSpec,
    load_mapping,
    save_mapping,
)
from retarget.robot_motion import RobotMotion
from retarget.robots import load_robot
from retarget.scale import ScaleFit, fit_scale
from retarget.to_robot import RetargetOptions, to_robot

__all__ += [
    "Foot",
    "Frame",
    "Mapping",
    "PointMap",
    "RetargetOptions",
    "RobotMotion",
    "ScaleFit",
    "ScaleSpec",
    "fit_scale",
    "load_mapping",
    "load_robot",
    "propose_mapping",
    "save_mapping",
    "to_robot",
]

# Trajectory optimisation and refine (issue 5).
from retarget.constraints import (  # noqa: E402
    ContactConstraint,
    ContactOptions,
    ContactSchedule,
    FloorConstraint,
    GeometryPoints,
    JointLimits,
    PivotConstraint,
    PivotPoints,
    SelfCollision,
    VelocityLimits,
)
from retarget.optimize import Problem, Solution, SolverOptions, solve  # noqa: E402
from retarget.refine import Keypoints, RefineOptions, RefineResult, build_problem, refine  # noqa: E402
from retarget.terms import (  # noqa: E402
    BlendedPoints,
    Closeness,
    OrientationTargets,
    PointTargets,
    Smoothness,
    dof_levers,
)
from retarget.windows import solve_windows  # noqa: E402

__all__ += [
    "BlendedPoints",
    "Closeness",
    "ContactConstraint",
    "ContactOptions",
    "ContactSchedule",
    "FloorConstraint",
    "GeometryPoints",
    "JointLimits",
    "Keypoints",
    "OrientationTargets",
    "PivotConstraint",
    "PivotPoints",
    "PointTargets",
    "Problem",
    "RefineOptions",
    "RefineResult",
    "SelfCollision",
    "Smoothness",
    "Solution",
    "SolverOptions",
    "VelocityLimits",
    "build_problem",
    "dof_levers",
    "refine",
    "solve",
    "solve_windows",
]
