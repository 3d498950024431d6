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
    "propose_mapping",
    "save_mapping",
    "to_robot",
]
