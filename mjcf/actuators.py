"""Position actuators sized by the mass each joint moves (off by default), and the
joint armature that keeps light distal bodies stable.

Every non-root skeleton joint ``j`` gets one position servo per degree of freedom
(the free root is not actuated). With ``I_a`` the moment of inertia of ``j``'s subtree
at rest about the servo's axis ``a`` through the joint (kg·m², plus the armature),
``m_j`` the subtree mass, ``M`` the total mass, ``r_j`` the reach (largest distance from
the joint to the subtree's bodies and geoms at rest), ``s`` the character's scale and
``g = 9.81 m/s²``:

- rotation: ``kp = I_a ω²`` with ``ω = OMEGA_FROUDE × sqrt(g / s)`` (every servo has
  the same natural frequency in Froude-scaled time, so a mouse and a horse are equally
  stiff relative to their own gait timescale; ``ω ≈ 33 rad/s`` for ``s = 0.9 m``),
  ``kv = 2 ζ I_a ω`` with ``ζ = 1`` (critically damped per axis), and
  ``forcerange = ± g r_j (C_SUBTREE m_j + C_BODY M)`` N·m: twice the torque that holds
  the subtree out horizontally plus a quarter of the body weight at the reach, for the
  joints that carry the body through ground contact;
- slides (joints the reference motions translate, e.g. a glTF rig's hips below its
  armature root): ``kp = m_j ω²`` N/m, ``kv = 2 ζ m_j ω``, ``forcerange = ± g (C_SUBTREE
  m_j + C_BODY M)`` N, so the servo carries the subtree like a rotation servo does.

A ball joint's three servos ``<body>_x``, ``_y``, ``_z`` act on the components of its
rotation vector (MuJoCo's ball transmission with unit gear axes in the body frame); a
hinge's or slide's servo is named like the joint. Control 0 holds the rest pose.

Armature: every ball and hinge dof gets ``ARMATURE × M s²`` kg·m² and every slide dof
``ARMATURE × M`` kg (about 3e-4 kg·m² on a 35 kg human): far below any limb's
inertia, but it keeps fingers, ear tips and the geometry-less placeholder bodies from
destabilising the integrator when they hit something (without it a passive CMU or fox
model blows up within a second of falling).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mjcf.joint_map import JointMap

__all__ = [
    "ARMATURE",
    "C_BODY",
    "C_SUBTREE",
    "OMEGA_FROUDE",
    "Servo",
    "add_actuators",
    "armature",
    "servos",
]

OMEGA_FROUDE = 10.0
ZETA = 1.0
C_SUBTREE = 2.0
C_BODY = 0.25
G = 9.81
#: Joint armature relative to total mass × scale².
ARMATURE = 1e-5


def armature(total_mass: float, scale: float, *, slide: bool = False) -> float:
    """Armature of a non-root dof, kg·m² (rotation) or kg (slide): module docstring."""
    return ARMATURE * float(total_mass) * (1.0 if slide else float(scale) ** 2)


@dataclass(frozen=True)
class Servo:
    """One position actuator: its ``name``, the MuJoCo ``target`` joint, the ``gear``
    axis of a ball joint (``None`` otherwise), gains and force limit, and the skeleton
    ``joint`` it belongs to."""

    name: str
    target: str
    gear: tuple[float, float, float] | None
    kp: float
    kv: float
    force: float
    joint: str


def servos(model: mujoco.MjModel, jm: JointMap, scale: float) -> list[Servo]:
    """The servos of a compiled model (rules in the module docstring)."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    ids = jm.body_ids(model)
    M = float(model.body_subtreemass[ids[0]])
    omega = OMEGA_FROUDE * np.sqrt(G / scale)
    sk = jm.skeleton
    members: list[list[int]] = [[j] for j in range(sk.num_joints)]
    for j in range(sk.num_joints - 1, 0, -1):
        members[int(sk.parents[j])].extend(members[j])
    out: list[Servo] = []
    for j in range(1, sk.num_joints):
        b = ids[j]
        pj = d.xpos[b]
        inertia = np.zeros((3, 3))
        reach = 0.0
        for k in members[j]:
            bk = ids[k]
            c = d.xipos[bk] - pj
            Rk = d.ximat[bk].reshape(3, 3)
            inertia += Rk @ np.diag(model.body_inertia[bk]) @ Rk.T
            inertia += float(model.body_mass[bk]) * (float(c @ c) * np.eye(3) - np.outer(c, c))
            reach = max(reach, float(np.linalg.norm(d.xpos[bk] - pj)))
            g0, n = int(model.body_geomadr[bk]), int(model.body_geomnum[bk])
            for g in range(g0, g0 + n):
                dist = float(np.linalg.norm(d.geom_xpos[g] - pj)) + float(model.geom_rbound[g])
                reach = max(reach, dist)
        m_sub = float(model.body_subtreemass[b])
        load = C_SUBTREE * m_sub + C_BODY * M
        torque = G * max(reach, 1e-6) * load
        names = jm.joint_names[j]
        n_slide = 3 if jm.slides[j] else 0
        for name in names[:n_slide]:
            kp = m_sub * omega**2
            out.append(Servo(name, name, None, kp, 2 * ZETA * m_sub * omega, G * load, sk.names[j]))
        R = d.xmat[b].reshape(3, 3)
        for name in names[n_slide:]:
            jid = model.joint(name).id
            if model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_BALL:
                for k, a in enumerate("xyz"):
                    axis = R[:, k]
                    I_a = float(axis @ inertia @ axis) + float(
                        model.dof_armature[model.jnt_dofadr[jid] + k]
                    )
                    out.append(
                        Servo(
                            f"{jm.body_names[j]}_{a}",
                            name,
                            tuple(np.eye(3)[k]),
                            I_a * omega**2,
                            2 * ZETA * I_a * omega,
                            torque,
                            sk.names[j],
                        )
                    )
            else:
                axis = d.xaxis[jid]
                I_a = float(axis @ inertia @ axis) + float(
                    model.dof_armature[model.jnt_dofadr[jid]]
                )
                out.append(
                    Servo(
                        name,
                        name,
                        None,
                        I_a * omega**2,
                        2 * ZETA * I_a * omega,
                        torque,
                        sk.names[j],
                    )
                )
    return out


def add_actuators(spec: mujoco.MjSpec, servo_list: list[Servo]) -> list[str]:
    """Add ``servo_list`` to ``spec`` as position actuators; returns their names."""
    for s in servo_list:
        act = spec.add_actuator(name=s.name, target=s.target, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        if s.gear is not None:
            act.gear = [*s.gear, 0.0, 0.0, 0.0]
        act.set_to_position(kp=s.kp, kv=s.kv)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-s.force, s.force]
        act.info = s.joint
    return [s.name for s in servo_list]
