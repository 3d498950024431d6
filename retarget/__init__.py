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
