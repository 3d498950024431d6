"""Tests for retarget.automap: side/end parsing, joint centres, proposals for CMU→G1,
fox/horse→Go1, name-less skeletons, and the TOML they write."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

import act_phys
from act_phys.errors import MappingError
from act_phys.skeleton import EndSite, Skeleton
from retarget.automap import _joint_centre, end_of, propose_mapping, side_of, tokens
from retarget.mapping import load_mapping
from retarget.scale import fit_scale, reference_qpos, source_point_index

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data"
ROBOTS = ROOT / "examples" / "robots"


@pytest.fixture(scope="module")
def g1() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOTS / "unitree_g1" / "g1.xml"))


@pytest.fixture(scope="module")
def go1() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOTS / "unitree_go1" / "go1.xml"))


@pytest.fixture(scope="module")
def cmu() -> Skeleton:
    return act_phys.load(DATA / "cmu_01_01.bvh").skeleton


@pytest.mark.parametrize(
    ("name", "side"),
    [
        ("LeftUpLeg", "left"),
        ("LHipJoint", "left"),
        ("RThumb", "right"),
        ("RightToeBase_end", "right"),
        ("Ear_L", "left"),
        ("front_humerus_l", "left"),
        ("back_leg_toe_r", "right"),
        ("left_knee_link", "left"),
        ("FL_hip", "left"),
        ("RR_calf", "right"),
        ("LH_SHANK", "left"),
        ("Bip01 R Thigh", "right"),
        ("mixamorig:LeftForeArm", "left"),
        ("thigh.L", "left"),
        ("Spine1", ""),
        ("LowerBack", ""),
        ("Tail_Base", ""),
        ("Head.tip", ""),
        ("trunk", ""),
    ],
)
def test_side_of(name: str, side: str) -> None:
    assert side_of(name) == side


def test_end_of_and_tokens() -> None:
    assert end_of("FL_hip") == "front" and end_of("RL_calf") == "back"
    assert end_of("Back_Leg_Foot_L") == "back" and end_of("front_scapula_r") == "front"
    assert end_of("LF_KFE") == "front" and end_of("RH_HAA") == "back"
    assert end_of("left_knee_link") == ""
    assert tokens("LHipJoint") == ["l", "hip", "joint"]
    assert tokens("Front_Leg_Upper_L") == ["front", "leg", "upper", "l"]


def test_joint_centre_is_the_axes_intersection() -> None:
    """Three hinges with orthogonal axes through a point c, anchored elsewhere along
    their axes on three offset bodies: the centre found is c."""
    c = np.array([0.03, -0.02, 0.5])
    spec = mujoco.MjSpec()
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    b1 = spec.worldbody.add_body(name="b1", pos=[0.0, 0.0, 0.6])
    b1.add_joint(name="j1", type=hinge, axis=[1, 0, 0], pos=c + np.array([0.1, 0, -0.6]))
    b1.add_geom(size=[0.01, 0, 0])
    b2 = b1.add_body(name="b2", pos=[0.02, 0.0, -0.03])
    p2 = c + np.array([-0.02, -0.07, -0.57])
    b2.add_joint(name="j2", type=hinge, axis=[0, 1, 0], pos=p2)
    b2.add_geom(size=[0.01, 0, 0])
    b3 = b2.add_body(name="b3", pos=[0.0, 0.01, -0.2])
    p3 = c + np.array([-0.02, -0.01, 0.05 - 0.37])
    b3.add_joint(name="j3", type=hinge, axis=[0, 0, 1], pos=p3)
    b3.add_geom(size=[0.01, 0, 0])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    got = _joint_centre(m, d, [1, 2, 3])
    np.testing.assert_allclose(got, c, atol=1e-4)
    # One hinge: the point of its axis nearest its anchor, i.e. the anchor itself.
    np.testing.assert_allclose(_joint_centre(m, d, [3]), d.xanchor[2], atol=1e-9)


def _robot_world(model, mapping):
    pts = mapping.robot_points(model)
    d = mujoco.MjData(model)
    d.qpos[:] = reference_qpos(model)
    mujoco.mj_kinematics(model, d)
    R = d.xmat[pts.bodies].reshape(-1, 3, 3)
    return d.xpos[pts.bodies] + np.einsum("pij,pj->pi", R, pts.local)


def _sides_agree(sk: Skeleton, model: mujoco.MjModel, mapping) -> None:
    """Every mapped pair lies on the same side (robot y) after the fitted alignment,
    and in the same half front/back for quadruped legs."""
    fit = fit_scale(sk, model, mapping)
    src_all = np.concatenate([sk.rest_positions, sk.rest_end_site_positions.reshape(-1, 3)])
    src = src_all[[source_point_index(sk, p.source) for p in mapping.points]] @ fit.rotation.T
    rob = _robot_world(model, mapping)
    src_c = src - src[fit.root]
    rob_c = rob - rob[fit.root]
    checked = 0
    for k in range(len(mapping.points)):
        if abs(rob_c[k, 1]) > 0.03:
            assert np.sign(src_c[k, 1]) == np.sign(rob_c[k, 1]), mapping.points[k]
            checked += 1
    assert checked >= 4


def test_cmu_to_g1(cmu: Skeleton, g1: mujoco.MjModel, tmp_path: Path) -> None:
    m = propose_mapping(cmu, g1)
    pairs = {(p.source, p.robot) for p in m.points}
    for side, s in (("Left", "left"), ("Right", "right")):
        assert (f"{side}UpLeg", f"{s}_hip_yaw_link") in pairs
        assert (f"{side}Leg", f"{s}_knee_link") in pairs
        assert (f"{side}Foot", f"{s}_ankle_roll_link") in pairs
        assert (f"{side}ToeBase", f"{s}_ankle_roll_link") in pairs
        assert (f"{side}Arm", f"{s}_shoulder_yaw_link") in pairs
        assert (f"{side}ForeArm", f"{s}_elbow_link") in pairs
        assert (f"{side}Hand", f"{s}_wrist_yaw_link") in pairs
    assert ("Hips", "pelvis") in pairs and ("Spine1", "torso_link") in pairs
    assert {f.robot for f in m.feet} == {"left_ankle_roll_link", "right_ankle_roll_link"}
    left = next(f for f in m.feet if f.robot.startswith("left"))
    assert set(left.source) == {"LeftFoot", "LeftToeBase", "LeftToeBase_end"}
    seg = {p.source: p.segment for p in m.points}
    assert seg["LeftUpLeg"] == "robot" and seg["LeftArm"] == "robot"
    assert seg["LeftLeg"] == "scaled"
    # The G1 knee point is the knee joint (hinge at the body origin).
    knee = next(p for p in m.points if p.robot == "left_knee_link")
    np.testing.assert_allclose(knee.offset, 0.0, atol=1e-9)
    # The toe point sits at the sole (lowest foot geometry) at the reference pose.
    toe = next(p for p in m.points if p.source == "LeftToeBase")
    rob = _robot_world(g1, m)
    k = m.points.index(toe)
    assert abs(rob[k, 2]) < 1e-6
    assert rob[k, 0] > rob[m.points.index(next(p for p in m.points if p.source == "LeftFoot")), 0]
    _sides_agree(cmu, g1, m)
    # What --auto-map writes reads back to the same map.
    path = m.save(tmp_path / "cmu_g1.toml")
    back = load_mapping(path)
    assert back.points == m.points and back.feet == m.feet
    assert "# Proposed by act-phys --auto-map" in path.read_text()


def test_nameless_biped_maps_by_structure_and_side(cmu: Skeleton, g1: mujoco.MjModel) -> None:
    """Joint names stripped: legs and arms found by structure, sides by position."""
    sk = dataclasses.replace(
        cmu,
        names=tuple(f"j{i}" for i in range(cmu.num_joints)),
        end_sites=tuple(EndSite(f"e{i}", s.parent, s.offset) for i, s in enumerate(cmu.end_sites)),
    )
    m = propose_mapping(sk, g1)
    got = {
        p.robot + ("" if p.robot != "left_ankle_roll_link" else p.source): p.source
        for p in m.points
    }
    name = {f"j{i}": n for i, n in enumerate(cmu.names)}
    assert name[got["left_hip_yaw_link"]] == "LeftUpLeg"
    assert name[got["right_knee_link"]] == "RightLeg"
    assert name[got["left_elbow_link"]] == "LeftForeArm"
    assert name[got["right_wrist_yaw_link"]] == "RightHand"
    _sides_agree(sk, g1, m)
    assert any("names carry no side" in n for n in m.notes)


@pytest.mark.parametrize("animal", ["fox", "horse"])
def test_quadruped_to_go1(animal: str, go1: mujoco.MjModel) -> None:
    sk = act_phys.load_asset(DATA / f"{animal}-animations.glb").skeleton
    m = propose_mapping(sk, go1)
    assert len(m.feet) == 4
    feet = {f.robot for f in m.feet}
    assert feet == {"FL_calf", "FR_calf", "RL_calf", "RR_calf"}
    # Four hips (robot segment) and four feet, plus the trunk.
    hips = [p for p in m.points if p.segment == "robot"]
    assert len(hips) == 4 and {p.robot for p in hips} == {
        "FL_thigh",
        "FR_thigh",
        "RL_thigh",
        "RR_thigh",
    }
    assert m.points[0].robot == "trunk" and m.points[0].orientation_weight > 0
    fit = fit_scale(sk, go1, m)
    src_all = np.concatenate([sk.rest_positions, sk.rest_end_site_positions.reshape(-1, 3)])
    src = src_all[[source_point_index(sk, p.source) for p in m.points]] @ fit.rotation.T
    rob = _robot_world(go1, m)
    src_c, rob_c = src - src[0], rob - rob[0]
    for k, p in enumerate(m.points[1:], 1):
        # Same side and same end (front/back) for every hip and foot.
        assert np.sign(src_c[k, 1]) == np.sign(rob_c[k, 1]), p
        assert np.sign(src_c[k, 0]) == np.sign(rob_c[k, 0]), p
    # Each foot's contact sources belong to its own leg (same side and end as the foot).
    for f in m.feet:
        names = [n.lower() for n in f.source]
        side = "_l" if f.robot[1] == "L" else "_r"
        end = "front" if f.robot[0] == "F" else "back"
        assert all(n.endswith(side) and n.startswith(end) for n in names), (f.robot, names)
    assert any("tail left out" in n for n in m.notes)


def test_no_legs_is_a_mapping_error(g1: mujoco.MjModel) -> None:
    snake = act_phys.load_asset(DATA / "snake-animations.glb").skeleton
    with pytest.raises(MappingError, match="no legs"):
        propose_mapping(snake, g1)
