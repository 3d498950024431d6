"""Models and configurations shared by the retarget kinematics, CasADi and IK tests."""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from act_phys.rotations import axis_angle_to_quat, quat_normalize

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ROBOTS = EXAMPLES / "robots"

_J = mujoco.mjtJoint
_G = mujoco.mjtGeom


def _quat(rotvec) -> list[float]:
    return axis_angle_to_quat(np.asarray(rotvec, float)).tolist()


def hand_built() -> mujoco.MjModel:
    """Two trees covering every joint type and frame offset the kinematics must handle.

    Tree 1: free root (rotated body frame) → ball (joint ``pos`` offset, body quat) →
    a body with hinge + hinge + slide (each with its own ``pos`` and axis) → a welded
    body (no joint) with a site → a body with hinge + ball + slide (MuJoCo forbids a
    rotation after a ball). Tree 2 hangs from the world by a slide + hinge, so it has
    its own root and CoM. Limited joints carry ranges; two joints have a nonzero
    ``ref`` (so ``qpos0`` is not zero).
    """
    spec = mujoco.MjSpec()
    spec.modelname = "hand_built"
    spec.compiler.degree = False  # ranges and refs below are in rad
    wb = spec.worldbody

    root = wb.add_body(name="root", pos=[0.1, -0.2, 0.9], quat=_quat([0.3, -0.2, 0.5]))
    root.add_joint(name="root_free", type=_J.mjJNT_FREE)
    root.add_geom(
        name="root_g",
        type=_G.mjGEOM_CAPSULE,
        size=[0.05, 0.1, 0],
        pos=[0.01, 0.02, 0.0],
        quat=_quat([0.4, 0.0, 0.2]),
    )
    root.add_site(name="root_s", pos=[0.05, 0.02, -0.03])

    a = root.add_body(name="a", pos=[0.0, 0.1, -0.2], quat=_quat([0.0, 0.7, -0.1]))
    a.add_joint(name="a_ball", type=_J.mjJNT_BALL, pos=[0.01, -0.02, 0.03])
    a.add_geom(
        name="a_g", type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0.02, 0.01, -0.3], size=[0.03, 0, 0]
    )
    a.add_site(name="a_s", pos=[0.02, 0.0, -0.3])

    b = a.add_body(name="b", pos=[0.02, 0.01, -0.3], quat=_quat([0.2, 0.1, 0.3]))
    b.add_joint(
        name="b_h1", type=_J.mjJNT_HINGE, axis=[1, 0, 0], pos=[0.0, 0.01, 0.02], range=[-1.0, 1.2]
    )
    b.add_joint(name="b_h2", type=_J.mjJNT_HINGE, axis=[0.3, 1.0, -0.2], pos=[0.03, 0, 0], ref=0.4)
    b.add_joint(
        name="b_sl",
        type=_J.mjJNT_SLIDE,
        axis=[0.1, 0.2, 1.0],
        pos=[0.0, -0.02, 0],
        range=[-0.05, 0.1],
    )
    b.add_geom(name="b_g", type=_G.mjGEOM_SPHERE, size=[0.04, 0, 0])
    b.add_site(name="b_s", pos=[0.0, 0.05, -0.25])

    c = b.add_body(name="c_weld", pos=[0.0, 0.05, -0.25], quat=_quat([-0.5, 0.2, 0.0]))
    c.add_geom(name="c_g", type=_G.mjGEOM_BOX, size=[0.02, 0.03, 0.04])
    c.add_site(name="c_s", pos=[0.07, 0.0, 0.01])

    d = c.add_body(name="d", pos=[0.1, 0.0, 0.0], quat=_quat([0.0, 0.0, 1.1]))
    d.add_joint(
        name="d_h", type=_J.mjJNT_HINGE, axis=[0, 0, 1], pos=[0.02, 0.0, 0.0], range=[-0.5, 0.5]
    )
    d.add_joint(name="d_ball", type=_J.mjJNT_BALL, pos=[0.0, 0.0, 0.01], range=[0, 0.8])
    d.add_joint(name="d_sl", type=_J.mjJNT_SLIDE, axis=[1, 0, 0], range=[-0.02, 0.02])
    d.add_geom(
        name="d_g", type=_G.mjGEOM_CAPSULE, size=[0.02, 0.05, 0], quat=_quat([1.0, 0.3, 0.0])
    )
    d.add_site(name="d_s", pos=[0.12, 0.01, -0.02])

    e = wb.add_body(name="e", pos=[1.0, 0.5, 0.3], quat=_quat([0.1, 0.2, 0.3]))
    e.add_joint(name="e_sl", type=_J.mjJNT_SLIDE, axis=[0, 0, 1], ref=0.05)
    e.add_joint(name="e_h", type=_J.mjJNT_HINGE, axis=[0, 1, 0], pos=[0.0, 0.0, 0.1])
    e.add_geom(name="e_g", type=_G.mjGEOM_CAPSULE, size=[0.03, 0.1, 0])
    f = e.add_body(name="f", pos=[0.0, 0.2, 0.0])
    f.add_joint(name="f_h", type=_J.mjJNT_HINGE, axis=[1, 0, 0])
    f.add_geom(name="f_g", type=_G.mjGEOM_SPHERE, size=[0.03, 0, 0])
    f.add_site(name="f_s", pos=[0.0, 0.1, 0.05])
    return spec.compile()


def robot(name: str) -> mujoco.MjModel:
    """``"g1"`` or ``"go1"`` from ``examples/robots`` (loaded through MjSpec)."""
    path = {"g1": ROBOTS / "unitree_g1" / "g1.xml", "go1": ROBOTS / "unitree_go1" / "go1.xml"}
    return mujoco.MjSpec.from_file(str(path[name])).compile()


def random_qpos(model: mujoco.MjModel, T: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """``T`` random configurations: joints anywhere (ranges ignored), unit-ish quats."""
    rng = np.random.default_rng(seed)
    q = np.tile(model.qpos0, (T, 1))
    for j in range(model.njnt):
        a, t = model.jnt_qposadr[j], model.jnt_type[j]
        if t == _J.mjJNT_FREE:
            q[:, a : a + 3] = rng.normal(size=(T, 3)) * 0.5
            q[:, a + 3 : a + 7] = quat_normalize(rng.normal(size=(T, 4)))
        elif t == _J.mjJNT_BALL:
            q[:, a : a + 4] = axis_angle_to_quat(rng.normal(size=(T, 3)) * scale)
        else:
            q[:, a] = rng.normal(size=T) * scale
    return q


@functools.lru_cache(maxsize=1)
def fox_walk() -> tuple[mujoco.MjModel, np.ndarray]:
    """The bundled fox built by ``mjcf.build`` with its Walk clip, and that clip's qpos.

    49 skeleton joints: a free root, ball joints and the slides the Walk clip needs.
    Cached: building takes a few seconds and several test modules use it.
    """
    import mjcf
    from act_phys.io import load_asset

    asset = load_asset(EXAMPLES / "data" / "fox-animations.glb")
    walk = asset.clip("Walk")
    built = mjcf.build(asset.skeleton, asset=asset, motions=[walk])
    return built.model, built.joint_map.to_qpos(walk)
