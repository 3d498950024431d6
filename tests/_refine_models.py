"""Small MuJoCo models and motions for the optimiser and refine tests (built with MjSpec)."""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from act_phys.rotations import axis_angle_to_quat

_J = mujoco.mjtJoint
_G = mujoco.mjtGeom

#: Standing height of the biped's root: the foot capsules' bottoms are at z = 0.
STAND_Z = 0.87


@functools.lru_cache(maxsize=1)
def biped() -> mujoco.MjModel:
    """A free-floating biped: pelvis → (thigh: ball, cone 1.5) → (shin: knee hinge
    [0, 2] rad) → (foot: ball, cone 0.8), capsules, a ``contact:foot_*`` site per foot,
    a floor plane at z = 0 and the ``act_phys_scale`` numeric (0.8 m)."""
    return biped_spec().compile()


@functools.lru_cache(maxsize=1)
def biped_with_toes() -> mujoco.MjModel:
    """:func:`biped` whose feet end 9 cm ahead of the ankle in a toe body (hinge about
    x, [-1, 1] rad; capsule 0.1 → 0.15 m along y) carrying a ``contact:toe_*`` site, so
    that each limb end is a contact group of two bodies (heel and toe)."""
    return biped_spec(toes=True).compile()


def biped_spec(toes: bool = False) -> mujoco.MjSpec:
    """The MjSpec of :func:`biped` (for writing its XML), or of :func:`biped_with_toes`."""
    spec = mujoco.MjSpec()
    spec.modelname = "biped_toes" if toes else "biped"
    spec.add_numeric(name="act_phys_scale", data=[0.8], size=1)
    wb = spec.worldbody
    wb.add_geom(name="floor", type=_G.mjGEOM_PLANE, size=[0, 0, 0.05])
    pelvis = wb.add_body(name="pelvis", pos=[0, 0, STAND_Z])
    pelvis.add_joint(name="root", type=_J.mjJNT_FREE)
    pelvis.add_geom(
        name="pelvis_g", type=_G.mjGEOM_CAPSULE, fromto=[-0.1, 0, 0, 0.1, 0, 0], size=[0.05, 0, 0]
    )
    for side, x in (("l", 0.1), ("r", -0.1)):
        th = pelvis.add_body(name=f"thigh_{side}", pos=[x, 0, 0])
        th.add_joint(name=f"hip_{side}", type=_J.mjJNT_BALL, range=[0, 1.5])
        th.add_geom(
            name=f"thigh_{side}_g",
            type=_G.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, -0.4],
            size=[0.04, 0, 0],
        )
        sh = th.add_body(name=f"shin_{side}", pos=[0, 0, -0.4])
        sh.add_joint(name=f"knee_{side}", type=_J.mjJNT_HINGE, axis=[1, 0, 0], range=[0.0, 2.0])
        sh.add_geom(
            name=f"shin_{side}_g",
            type=_G.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, -0.4],
            size=[0.035, 0, 0],
        )
        ft = sh.add_body(name=f"foot_{side}", pos=[0, 0, -0.4])
        ft.add_joint(name=f"ankle_{side}", type=_J.mjJNT_BALL, range=[0, 0.8])
        ft.add_geom(
            name=f"foot_{side}_g",
            type=_G.mjGEOM_CAPSULE,
            fromto=[0, -0.03, -0.04, 0, 0.09 if toes else 0.12, -0.04],
            size=[0.03, 0, 0],
        )
        ft.add_site(name=f"contact:foot_{side}", pos=[0, 0.04, -0.07])
        if toes:
            toe = ft.add_body(name=f"toe_{side}", pos=[0, 0.1, -0.04])
            toe.add_joint(name=f"mtp_{side}", type=_J.mjJNT_HINGE, axis=[1, 0, 0], range=[-1, 1])
            toe.add_geom(
                name=f"toe_{side}_g",
                type=_G.mjGEOM_CAPSULE,
                fromto=[0, 0.0, 0, 0, 0.05, 0],
                size=[0.03, 0, 0],
            )
            toe.add_site(name=f"contact:toe_{side}", pos=[0, 0.03, -0.03])
    spec.compiler.degree = False
    return spec


def standing(T: int) -> np.ndarray:
    """(T, nq) the biped standing still with slightly bent knees (inside all limits)."""
    m = biped()
    q = np.tile(m.qpos0, (T, 1))
    q[:, 2] = STAND_Z
    for side in ("l", "r"):
        knee = m.joint(f"knee_{side}")
        hip = m.joint(f"hip_{side}")
        ankle = m.joint(f"ankle_{side}")
        # Bend the knee by 0.2 rad, the hip by -0.1 and the ankle by -0.1 about x: the
        # foot stays level and the leg shortens by a little (the root is lowered to match).
        q[:, knee.qposadr[0]] = 0.2
        q[:, hip.qposadr[0] : hip.qposadr[0] + 4] = axis_angle_to_quat(np.array([-0.1, 0.0, 0.0]))
        q[:, ankle.qposadr[0] : ankle.qposadr[0] + 4] = axis_angle_to_quat(
            np.array([-0.1, 0.0, 0.0])
        )
    d = mujoco.MjData(m)
    d.qpos[:] = q[0]
    mujoco.mj_kinematics(m, d)
    lowest = min(d.geom_xpos[m.geom(f"foot_{s}_g").id][2] - 0.03 - 0.0 for s in ("l", "r"))
    q[:, 2] -= lowest  # feet exactly on the floor
    return q


@functools.lru_cache(maxsize=1)
def two_capsules() -> mujoco.MjModel:
    """Two capsules on their own joints from the world: ``a`` turns about z (hinge),
    ``b`` slides along y; at qpos0 they overlap by 3 cm."""
    spec = mujoco.MjSpec()
    wb = spec.worldbody
    a = wb.add_body(name="a", pos=[0, 0, 0.5])
    a.add_joint(name="a_h", type=_J.mjJNT_HINGE, axis=[0, 0, 1])
    a.add_geom(
        name="a_g", type=_G.mjGEOM_CAPSULE, fromto=[-0.2, 0, 0, 0.2, 0, 0], size=[0.04, 0, 0]
    )
    b = wb.add_body(name="b", pos=[0, 0.05, 0.5])
    b.add_joint(name="b_y", type=_J.mjJNT_SLIDE, axis=[0, 1, 0])
    b.add_geom(
        name="b_g", type=_G.mjGEOM_CAPSULE, fromto=[-0.2, 0, 0, 0.2, 0, 0], size=[0.04, 0, 0]
    )
    return spec.compile()


def rolling(T: int, pitch: float = 0.02) -> np.ndarray:
    """(T, nq) :func:`biped_with_toes` standing on flat feet (knees bent as in
    :func:`standing`) while the left foot rocks about x from ``pitch`` to ``-pitch``
    rad, so that its lowest point passes from the heel (foot body) to the toe (toe body)
    half way; each frame's root height puts the lowest geometry exactly on the floor."""
    from retarget.constraints import GeometryPoints
    from retarget.optimize import Sweep

    m = biped_with_toes()
    q = np.tile(m.qpos0, (T, 1))
    q[:, 2] = STAND_Z
    rock = np.linspace(pitch, -pitch, T)
    for side in ("l", "r"):
        knee, hip, ankle = (m.joint(f"{j}_{side}").qposadr[0] for j in ("knee", "hip", "ankle"))
        q[:, knee] = 0.2
        q[:, hip : hip + 4] = axis_angle_to_quat(np.array([-0.1, 0.0, 0.0]))
        extra = rock if side == "l" else np.zeros(T)
        rv = np.zeros((T, 3))
        rv[:, 0] = -0.1 + extra
        q[:, ankle : ankle + 4] = axis_angle_to_quat(rv)
    low = GeometryPoints.from_model(m).lowest(Sweep(m, threads=1)(q, jac=False)).min(axis=1)
    q[:, 2] -= low
    return q


#: Segments of :func:`worm`, their length (m) and capsule radius (m).
WORM_SEGMENTS, WORM_LENGTH, WORM_RADIUS = 6, 0.15, 0.03


@functools.lru_cache(maxsize=1)
def worm() -> mujoco.MjModel:
    """A limbless creature lying on the floor along +x: a free head segment and five
    more behind it, each on a hinge about z (range ±1 rad) at the end of the one
    before; capsules of :data:`WORM_RADIUS` whose bottoms touch z = 0 at qpos0; a
    ``contact:`` site under each of the last four segments (one contact group, 0.45 m
    along the body, as a snake's belly); scale 0.5 m."""
    spec = mujoco.MjSpec()
    spec.modelname = "worm"
    spec.add_numeric(name="act_phys_scale", data=[0.5], size=1)
    wb = spec.worldbody
    wb.add_geom(name="floor", type=_G.mjGEOM_PLANE, size=[0, 0, 0.05])
    body = wb.add_body(name="seg0", pos=[0, 0, WORM_RADIUS])
    body.add_joint(name="root", type=_J.mjJNT_FREE)
    for k in range(WORM_SEGMENTS):
        if k:
            body = body.add_body(name=f"seg{k}", pos=[-WORM_LENGTH, 0, 0])
            body.add_joint(name=f"bend{k}", type=_J.mjJNT_HINGE, axis=[0, 0, 1], range=[-1, 1])
        body.add_geom(
            name=f"seg{k}_g",
            type=_G.mjGEOM_CAPSULE,
            fromto=[-0.02, 0, 0, -WORM_LENGTH + 0.02, 0, 0],
            size=[WORM_RADIUS, 0, 0],
        )
        if k >= WORM_SEGMENTS - 4:
            body.add_site(name=f"contact:seg{k}", pos=[-WORM_LENGTH / 2, 0, -WORM_RADIUS])
    spec.compiler.degree = False
    return spec.compile()


def slithering(T: int, speed: float = 0.005) -> np.ndarray:
    """(T, nq) :func:`worm` sliding forward along +x by ``speed`` m/frame as a whole
    while it sways: each hinge bends by 0.15 rad · sin(2π t / 20 frames − k), so that
    its belly's points slide forward and sideways the whole time."""
    m = worm()
    q = np.tile(m.qpos0, (T, 1))
    q[:, 0] += speed * np.arange(T)
    for k in range(1, WORM_SEGMENTS):
        adr = m.joint(f"bend{k}").qposadr[0]
        q[:, adr] = 0.15 * np.sin(2 * np.pi * np.arange(T) / 20.0 - k)
    return q
