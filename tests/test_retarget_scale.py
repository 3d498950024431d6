"""Tests for retarget.scale: reference pose, lowest geometry, alignment, uniform and
per-limb scale, and target composition, against analytic cases."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from act_phys.errors import InputError, MappingError
from act_phys.rotations import axis_angle_to_quat, quat_to_matrix
from act_phys.skeleton import Skeleton
from retarget.mapping import Foot, Frame, Mapping, PointMap, ScaleSpec
from retarget.scale import (
    alignment_rotation,
    collision_geoms,
    compose_targets,
    fit_scale,
    geom_lowest_z,
    mapped_parents,
    reference_qpos,
)

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
_G = mujoco.mjtGeom
_J = mujoco.mjtJoint


@pytest.fixture(scope="module")
def go1() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOTS / "unitree_go1" / "go1.xml"))


def _sample_lowest(model: mujoco.MjModel, d: mujoco.MjData, g: int, n: int = 4000) -> float:
    """Lowest z of geom ``g`` by sampling its surface densely (independent of the
    closed forms)."""
    rng = np.random.default_rng(g)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    c, R, s = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), model.geom_size[g]
    t = model.geom_type[g]
    if t == _G.mjGEOM_SPHERE:
        local = s[0] * u
    elif t == _G.mjGEOM_CAPSULE:
        h = rng.uniform(-s[1], s[1], n)
        local = s[0] * u + np.stack([np.zeros(n), np.zeros(n), np.sign(u[:, 2]) * s[1]], 1)
        local = np.concatenate([local, np.stack([s[0] * u[:, 0], s[0] * u[:, 1], h], 1)])
    elif t == _G.mjGEOM_BOX:
        local = rng.uniform(-1, 1, (n, 3)) * s
        local[:, 2] = np.where(u[:, 2] > 0, s[2], -s[2])
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
        local = np.concatenate([local, corners])
    else:
        raise AssertionError(t)
    return float(np.min((c + local @ R.T)[:, 2]))


def test_geom_lowest_z_matches_sampling() -> None:
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="b", pos=[0.1, -0.2, 1.0])
    b.add_joint(type=_J.mjJNT_FREE)
    q1 = axis_angle_to_quat([0.7, -0.3, 0.2]).tolist()
    q2 = axis_angle_to_quat([-0.4, 1.1, 0.0]).tolist()
    b.add_geom(type=_G.mjGEOM_CAPSULE, size=[0.05, 0.2, 0], pos=[0, 0, -0.1], quat=q1)
    b.add_geom(type=_G.mjGEOM_BOX, size=[0.1, 0.05, 0.02], pos=[0.2, 0, 0], quat=q2)
    b.add_geom(type=_G.mjGEOM_SPHERE, size=[0.03, 0, 0], pos=[0, 0.3, -0.2])
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qpos[3:7] = axis_angle_to_quat([0.3, 0.5, -0.9])
    mujoco.mj_kinematics(m, d)
    got = geom_lowest_z(m, d, np.arange(m.ngeom))
    want = [_sample_lowest(m, d, g) for g in range(m.ngeom)]
    # Sampling never goes below the true minimum and gets within a few mm of it.
    assert np.all(got <= np.asarray(want) + 1e-12)
    np.testing.assert_allclose(got, want, atol=3e-3)


def test_reference_qpos_go1(go1: mujoco.MjModel) -> None:
    q = reference_qpos(go1)
    # Calf joints are clipped into their (negative) range; the root is upright.
    for j in range(go1.njnt):
        if go1.jnt_limited[j]:
            lo, hi = go1.jnt_range[j]
            assert lo - 1e-12 <= q[go1.jnt_qposadr[j]] <= hi + 1e-12
    assert q[go1.jnt_qposadr[go1.joint("FR_calf_joint").id]] == pytest.approx(-0.888)
    np.testing.assert_allclose(q[3:7], [1, 0, 0, 0])
    # Standing: the lowest collision geometry touches z = 0 (checked by MuJoCo's own
    # contact distance against a floor plane).
    spec = mujoco.MjSpec.from_file(str(ROBOTS / "unitree_go1" / "go1.xml"))
    spec.worldbody.add_geom(type=_G.mjGEOM_PLANE, size=[5, 5, 0.1])
    mf = spec.compile()
    mf.geom_margin[:] = 0.05
    d = mujoco.MjData(mf)
    d.qpos[:] = q
    mujoco.mj_forward(mf, d)
    floor_id = mf.ngeom - 1
    dists = [
        d.contact[i].dist
        for i in range(d.ncon)
        if floor_id in (d.contact[i].geom1, d.contact[i].geom2)
    ]
    assert dists and min(dists) == pytest.approx(0.0, abs=1e-9)
    assert len(collision_geoms(mf)) == len(collision_geoms(go1))  # the floor is not the robot's


def test_alignment_given_axes() -> None:
    m = Mapping((PointMap("a", "b"),), source=Frame(up="+Y", forward="+Z"))
    R, how = alignment_rotation(m)
    assert how == "given"
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)  # up onto up
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # forward onto +X
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    m2 = Mapping((PointMap("a", "b"),), source=Frame(forward="-Y"))
    R2, _ = alignment_rotation(m2)
    np.testing.assert_allclose(R2 @ [0, -1, 0], [1, 0, 0], atol=1e-12)


def test_alignment_auto_recovers_yaw() -> None:
    rng = np.random.default_rng(1)
    robot = rng.normal(size=(9, 3))
    yaw = 2.3
    Rz = quat_to_matrix(axis_angle_to_quat([0, 0, yaw]))
    # The source is the robot layout turned by -yaw about z, shifted, with noise in z.
    source = robot @ quat_to_matrix(axis_angle_to_quat([0, 0, -yaw])).T + [0.5, -1.0, 0.2]
    source[:, 2] += rng.normal(scale=0.1, size=9)
    m = Mapping((PointMap("a", "b"),))
    R, how = alignment_rotation(m, source, robot)
    np.testing.assert_allclose(R, Rz, atol=1e-9)
    assert "fitted" in how
    with pytest.raises(InputError):
        alignment_rotation(m)  # "auto" needs the layouts


# --------------------------------------------------------------------------- a toy pair


def _robot() -> mujoco.MjModel:
    """A floating 'pelvis' with two 2-link legs (hip and knee hinges about y) and
    capsule shins; legs straight down at qpos0: hip at (0, ±0.1, -0.05), knee 0.3
    below, foot 0.3 below the knee."""
    spec = mujoco.MjSpec()
    pelvis = spec.worldbody.add_body(name="pelvis", pos=[0, 0, 0.7])
    pelvis.add_joint(name="root", type=_J.mjJNT_FREE)
    pelvis.add_geom(type=_G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    for side, y in (("left", 0.1), ("right", -0.1)):
        thigh = pelvis.add_body(name=f"{side}_thigh", pos=[0, y, -0.05])
        thigh.add_joint(name=f"{side}_hip", type=_J.mjJNT_HINGE, axis=[0, 1, 0], range=[-1, 1])
        thigh.add_geom(type=_G.mjGEOM_CAPSULE, size=[0.02, 0.12, 0], pos=[0, 0, -0.15])
        shin = thigh.add_body(name=f"{side}_shin", pos=[0, 0, -0.3])
        shin.add_joint(name=f"{side}_knee", type=_J.mjJNT_HINGE, axis=[0, 1, 0], range=[0, 2])
        shin.add_geom(type=_G.mjGEOM_CAPSULE, size=[0.02, 0.13, 0], pos=[0, 0, -0.15])
        shin.add_site(name=f"{side}_foot", pos=[0, 0, -0.3])
    spec.compiler.degree = False
    return spec.compile()


def _source(k: float, arm_stretch: float = 1.0) -> Skeleton:
    """The same legs as _robot at ``k`` times the size, facing -Y, with the shins
    ``arm_stretch`` times longer (a proportion the limb factor must undo)."""
    names = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot")
    parents = np.array([-1, 0, 1, 2, 0, 4, 5])
    # Facing -Y means the robot's +y (left) is the source's +x.
    off = np.array(
        [
            [0, 0, 0.65],
            [0.1, 0, -0.05],
            [0, 0, -0.3],
            [0, 0, -0.3 * arm_stretch],
            [-0.1, 0, -0.05],
            [0, 0, -0.3],
            [0, 0, -0.3 * arm_stretch],
        ]
    )
    off[1:] *= k
    off[0, 2] = 0.65 * k
    return Skeleton(names, parents, off)


def _map(limbs: str | dict = "auto", seg: str = "scaled") -> Mapping:
    pts = [PointMap("Hips", "pelvis", orientation_weight=1.0)]
    for s, S in (("left", "Left"), ("right", "Right")):
        pts += [
            PointMap(
                f"{S}UpLeg", f"{s}_thigh", limb="hips" if seg == "scaled" else "", segment=seg
            ),
            PointMap(f"{S}Leg", f"{s}_shin", limb=f"{s}_thigh_l"),
            PointMap(f"{S}Foot", f"{s}_foot", "site", limb=f"{s}_shin_l"),
        ]
    feet = (Foot("left_shin", ("LeftFoot",)), Foot("right_shin", ("RightFoot",)))
    return Mapping(tuple(pts), feet, scale=ScaleSpec(limbs=limbs))


def test_fit_scale_recovers_size_and_limb_factors() -> None:
    robot = _robot()
    sk = _source(2.5, arm_stretch=1.25)
    fit = fit_scale(sk, robot, _map())
    # Leg (hip→knee→foot) of the source: 2.5·(0.3 + 0.375); robot 0.6.
    assert fit.leg_source == pytest.approx(2.5 * 0.675)
    assert fit.leg_robot == pytest.approx(0.6)
    s = 0.6 / (2.5 * 0.675)
    assert fit.uniform == pytest.approx(s)
    # Per limb: robot length / (s · source length).
    assert fit.limbs["left_thigh_l"] == pytest.approx(0.3 / (s * 2.5 * 0.3))
    assert fit.limbs["left_shin_l"] == pytest.approx(0.3 / (s * 2.5 * 0.375))
    # Facing fitted: source -Y onto robot +X.
    np.testing.assert_allclose(fit.rotation @ [0, -1, 0], [1, 0, 0], atol=1e-9)
    # Fixed values in the map are kept.
    fixed = fit_scale(
        sk,
        robot,
        _map(limbs={"left_shin_l": 0.9}).replace(
            scale=ScaleSpec(uniform=0.5, limbs={"left_shin_l": 0.9})
        ),
    )
    assert fixed.uniform == 0.5 and fixed.limbs["left_shin_l"] == 0.9
    assert fixed.limbs["left_thigh_l"] == pytest.approx(0.3 / (0.5 * 2.5 * 0.3))
    none = fit_scale(sk, robot, _map(limbs="none"))
    assert set(none.limbs.values()) == {1.0}


@pytest.mark.parametrize("seg", ["scaled", "robot"])
def test_compose_targets_rest_pose_lands_on_the_robot(seg: str) -> None:
    """The source's rest pose, composed, reproduces the robot's reference points exactly
    (up to the uniform offset of the root) — with scaled segments and with robot
    segments (hips keep the robot's offset)."""
    robot = _robot()
    sk = _source(2.5, arm_stretch=1.25)
    mapping = _map(seg=seg)
    fit = fit_scale(sk, robot, mapping)
    X = np.concatenate([sk.rest_positions, sk.rest_end_site_positions.reshape(-1, 3)])
    idx = [sk.names.index(p.source) for p in mapping.points]
    rot = np.broadcast_to(np.eye(3), (1, len(idx), 3, 3))
    tgt = compose_targets(fit, mapping, X[idx][None], rot)[0]
    want = fit.robot_ref - fit.robot_ref[0] + tgt[0]
    np.testing.assert_allclose(tgt, want, atol=1e-12)
    # A rotated source pose: the composed targets turn rigidly with it (robot segments
    # follow the parent joint's rotation, scaled ones the positions).
    Rq = quat_to_matrix(axis_angle_to_quat([0, 0, 0.8]))
    rot2 = np.broadcast_to(Rq, (1, len(idx), 3, 3))
    tgt2 = compose_targets(fit, mapping, (X[idx] @ Rq.T)[None], rot2)[0]
    Rr = fit.rotation @ Rq @ fit.rotation.T
    np.testing.assert_allclose(tgt2 - tgt2[0], (tgt - tgt[0]) @ Rr.T, atol=1e-12)
    if seg == "robot":  # robot segments need the source joint rotations
        with pytest.raises(InputError, match="rotations"):
            compose_targets(fit, mapping, X[idx][None])


def test_mapped_parents_follow_tree_paths() -> None:
    """A point's parent is the last mapped point on the path from the root point, even
    when it is not an ancestor (a quadruped's hind hip under a mid-spine trunk point)."""
    names = ("pelvis", "spine", "chest", "hind_l", "fore_l")
    parents = np.array([-1, 0, 1, 0, 2])
    off = np.array([[0, 0, 1.0], [0.3, 0, 0], [0.3, 0, 0], [0, 0.1, -0.5], [0, 0.1, -0.5]])
    sk = Skeleton(names, parents, off)
    m = Mapping(
        (
            PointMap("spine", "trunk"),
            PointMap("hind_l", "a"),
            PointMap("fore_l", "b"),
            PointMap("chest", "c"),
        )
    )
    par = mapped_parents(sk, m, root=0)
    np.testing.assert_array_equal(par, [-1, 0, 3, 0])


def test_fit_scale_bad_names(go1: mujoco.MjModel) -> None:
    sk = _source(1.0)
    with pytest.raises(MappingError, match="trunk"):
        fit_scale(sk, go1, Mapping((PointMap("Hips", "torso"),)))
