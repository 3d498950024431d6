"""Position actuators sized by the mass each joint moves (off by default).

For every non-root skeleton joint ``j`` (its rotation; slides and the free root are not
actuated), with ``I_j`` the largest principal moment of the inertia of ``j``'s subtree
about the joint at rest (kg·m²), ``m_j`` the subtree mass, ``M`` the total mass, ``r_j``
the reach (largest distance from the joint to the subtree's bodies and geoms at rest),
``s`` the character's scale and ``g = 9.81 m/s²``:

- ``kp = I_j ω²`` with ``ω = OMEGA_FROUDE × sqrt(g / s)``: every joint's servo has the
  same natural frequency in Froude-scaled time, so a mouse and a horse are equally
  stiff relative to their own gait timescale (``ω ≈ 33 rad/s`` for a 0.9 m leg);
- ``kv = 2 ζ I_j ω`` with ``ζ = 1`` (critically damped against the subtree's inertia);
- ``forcerange = ± g r_j (C_SUBTREE m_j + C_BODY M)`` N·m: twice the torque that holds
  the subtree out horizontally, plus a quarter of the body weight at the reach for the
  joints that carry the body through ground contact (≈ 130 N·m at a 70 kg human's
  knee, ≈ 370 N·m at the hip).

A ball joint gets three actuators ``<joint>_x``, ``_y``, ``_z`` whose lengths are the
components of its rotation vector (MuJoCo's ball-joint transmission with unit gear
axes in the body frame); a hinge gets one named like the hinge. Control 0 holds the
rest pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mjcf.joint_map import JointMap

__all__ = ["C_BODY", "C_SUBTREE", "OMEGA_FROUDE", "ActuatorGain", "actuator_gains", "add_actuators"]

OMEGA_FROUDE = 10.0
ZETA = 1.0
C_SUBTREE = 2.0
C_BODY = 0.25
G = 9.81


@dataclass(frozen=True)
class ActuatorGain:
    """Gains of one skeleton joint's actuators."""

    joint: str
    kp: float
    kv: float
    torque: float
    subtree_mass: float
    inertia: float
    reach: float


def actuator_gains(model: mujoco.MjModel, jm: JointMap, scale: float) -> list[ActuatorGain]:
    """Gains for every non-root joint of a compiled model (rules in the docstring)."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    ids = jm.body_ids(model)
    M = float(model.body_subtreemass[ids[0]])
    omega = OMEGA_FROUDE * np.sqrt(G / scale)
    sk = jm.skeleton
    # Subtree membership by skeleton parents (body ids follow the same tree).
    members: list[list[int]] = [[j] for j in range(sk.num_joints)]
    for j in range(sk.num_joints - 1, 0, -1):
        members[int(sk.parents[j])].extend(members[j])
    out = []
    for j in range(1, sk.num_joints):
        pj = d.xpos[ids[j]]
        inertia = np.zeros((3, 3))
        reach = 0.0
        for k in members[j]:
            b = ids[k]
            m = float(model.body_mass[b])
            c = d.xipos[b] - pj
            Rk = d.ximat[b].reshape(3, 3)
            inertia += Rk @ np.diag(model.body_inertia[b]) @ Rk.T
            inertia += m * (float(c @ c) * np.eye(3) - np.outer(c, c))
            reach = max(reach, float(np.linalg.norm(d.xpos[b] - pj)))
            g0, n = int(model.body_geomadr[b]), int(model.body_geomnum[b])
            for g in range(g0, g0 + n):
                reach = max(
                    reach, float(np.linalg.norm(d.geom_xpos[g] - pj)) + float(model.geom_rbound[g])
                )
        I = max(float(np.linalg.eigvalsh(inertia).max()), 1e-12)
        m_sub = float(model.body_subtreemass[ids[j]])
        kp = I * omega**2
        kv = 2.0 * ZETA * I * omega
        torque = G * max(reach, 1e-6) * (C_SUBTREE * m_sub + C_BODY * M)
        out.append(ActuatorGain(sk.names[j], kp, kv, torque, m_sub, I, reach))
    return out


def add_actuators(spec: mujoco.MjSpec, jm: JointMap, gains: list[ActuatorGain]) -> list[str]:
    """Add the position actuators of ``gains`` to ``spec``; returns their names."""
    names = []
    sk = jm.skeleton
    for g in gains:
        j = sk.index(g.joint)
        rot_joints = jm.joint_names[j][3 * jm.slides[j] :]
        if jm.joint_type == "ball":
            targets = [
                (f"{jm.body_names[j]}_{a}", rot_joints[0], np.eye(3)[i])
                for i, a in enumerate("xyz")
            ]
        else:
            targets = [(n, n, None) for n in rot_joints]
        for name, target, axis in targets:
            act = spec.add_actuator(name=name, target=target, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            if axis is not None:
                act.gear = [*axis, 0.0, 0.0, 0.0]
            act.set_to_position(kp=g.kp, kv=g.kv)
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-g.torque, g.torque]
            act.info = g.joint
            names.append(name)
    return names
