"""Small MuJoCo models with known geometry for the checks tests (built with MjSpec)."""

from __future__ import annotations

import mujoco
import numpy as np

from act_phys.checks.base import CONTACT_SITE_PREFIX, SCALE_NUMERIC

G = mujoco.mjtGeom
J = mujoco.mjtJoint


def _floor(spec: mujoco.MjSpec) -> None:
    spec.worldbody.add_geom(name="floor", type=G.mjGEOM_PLANE, size=[10, 10, 0.1])


def _scale(spec: mujoco.MjSpec, scale: float) -> None:
    spec.add_numeric(name=SCALE_NUMERIC, data=[scale])


def single_geom(gtype: int, size, *, scale: float = 1.0, site: bool = True) -> mujoco.MjModel:
    """One free body named ``body`` carrying one geom of ``gtype`` at its origin."""
    spec = mujoco.MjSpec()
    _floor(spec)
    _scale(spec, scale)
    b = spec.worldbody.add_body(name="body", pos=[0, 0, 1])
    b.add_freejoint(name="root")
    b.add_geom(name="g", type=gtype, size=list(size) + [0.0] * (3 - len(size)))
    if site:
        b.add_site(name=CONTACT_SITE_PREFIX + "body")
    return spec.compile()


def box_mesh_model(half) -> mujoco.MjModel:
    """A free body carrying a box as a mesh (8 vertices + centre points), for the hull."""
    hx, hy, hz = half
    corners = np.array(
        [[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    # Interior and face points make the hull step do real work.
    extra = np.array([[0, 0, 0], [0.5 * hx, 0, 0], [0, 0.3 * hy, -0.2 * hz], [0, 0, hz]])
    spec = mujoco.MjSpec()
    _floor(spec)
    _scale(spec, 1.0)
    spec.add_mesh(name="boxmesh", uservert=np.concatenate((corners, extra)).ravel().tolist())
    b = spec.worldbody.add_body(name="body", pos=[0, 0, 1])
    b.add_freejoint(name="root")
    b.add_geom(name="g", type=G.mjGEOM_MESH, meshname="boxmesh")
    return spec.compile()


def biped(scale: float = 0.9, foot_radius: float = 0.04) -> mujoco.MjModel:
    """:func:`biped_spec`, compiled."""
    return biped_spec(scale, foot_radius).compile()


def biped_spec(scale: float = 0.9, foot_radius: float = 0.04) -> mujoco.MjSpec:
    """A capsule biped: free pelvis, per leg a hip hinge, knee hinge and a foot with a
    ball ankle; capsule feet along +x with ``contact:`` sites; leg length ``scale``."""
    spec = mujoco.MjSpec()
    _floor(spec)
    _scale(spec, scale)
    thigh = shin = 0.45 * scale / 0.9
    pelvis = spec.worldbody.add_body(name="pelvis", pos=[0, 0, thigh + shin + foot_radius])
    pelvis.add_freejoint(name="root")
    pelvis.add_geom(
        name="pelvis", type=G.mjGEOM_CAPSULE, fromto=[0, -0.1, 0, 0, 0.1, 0], size=[0.06, 0, 0]
    )
    pelvis.add_geom(
        name="torso", type=G.mjGEOM_CAPSULE, fromto=[0, 0, 0.1, 0, 0, 0.5], size=[0.08, 0, 0]
    )
    for side, y in (("l", 0.1), ("r", -0.1)):
        th = pelvis.add_body(name=f"{side}_thigh", pos=[0, y, 0])
        th.add_joint(
            name=f"{side}_hip", type=J.mjJNT_HINGE, axis=[0, 1, 0], range=[-90, 90], limited=True
        )
        th.add_geom(
            name=f"{side}_thigh",
            type=G.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, -thigh],
            size=[0.05, 0, 0],
        )
        sh = th.add_body(name=f"{side}_shin", pos=[0, 0, -thigh])
        sh.add_joint(
            name=f"{side}_knee", type=J.mjJNT_HINGE, axis=[0, 1, 0], range=[0, 150], limited=True
        )
        sh.add_geom(
            name=f"{side}_shin",
            type=G.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, -shin],
            size=[0.04, 0, 0],
        )
        ft = sh.add_body(name=f"{side}_foot", pos=[0, 0, -shin])
        ft.add_joint(name=f"{side}_ankle", type=J.mjJNT_BALL, range=[0, 60], limited=True)
        ft.add_geom(
            name=f"{side}_foot",
            type=G.mjGEOM_CAPSULE,
            fromto=[-0.05, 0, 0, 0.15, 0, 0],
            size=[foot_radius, 0, 0],
        )
        ft.add_site(name=f"{CONTACT_SITE_PREFIX}{side}_foot", pos=[0.05, 0, -foot_radius])
    return spec


def two_capsules(gap: float, radius: float = 0.05) -> mujoco.MjModel:
    """Two vertical capsules on two free bodies ``a`` and ``b``, their axes ``2r + gap``
    apart at qpos0 (a negative ``gap`` overlaps them by ``-gap``)."""
    spec = mujoco.MjSpec()
    _floor(spec)
    _scale(spec, 1.0)
    for name, x in (("a", 0.0), ("b", 2 * radius + gap)):
        b = spec.worldbody.add_body(name=name, pos=[x, 0, 1.0])
        b.add_freejoint(name=f"{name}_root")
        b.add_geom(name=name, type=G.mjGEOM_CAPSULE, size=[radius, 0.2, 0])
    return spec.compile()


def limits_model() -> mujoco.MjModel:
    """A fixed base with a limited hinge (±30°) and a limited ball (cone 40°)."""
    spec = mujoco.MjSpec()
    _scale(spec, 1.0)
    a = spec.worldbody.add_body(name="a", pos=[0, 0, 1])
    a.add_joint(name="hinge", type=J.mjJNT_HINGE, axis=[0, 0, 1], range=[-30, 30], limited=True)
    a.add_geom(type=G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    b = a.add_body(name="b", pos=[0.3, 0, 0])
    b.add_joint(name="ball", type=J.mjJNT_BALL, range=[0, 40], limited=True)
    b.add_geom(type=G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    c = b.add_body(name="c", pos=[0.3, 0, 0])
    c.add_joint(name="free_hinge", type=J.mjJNT_HINGE, axis=[0, 1, 0])
    c.add_geom(type=G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    return spec.compile()


def free_qpos(pos, quat=(1.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """qpos (T, 7) of a free joint from positions (T, 3) and a quaternion (4,) or (T, 4)."""
    pos = np.atleast_2d(np.asarray(pos, dtype=np.float64))
    quat = np.broadcast_to(np.asarray(quat, dtype=np.float64), (len(pos), 4))
    return np.concatenate((pos, quat), axis=1)
