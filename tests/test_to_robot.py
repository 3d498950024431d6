"""Tests for retarget.to_robot, retarget.robot_motion and ``act-phys retarget``.

Short slices keep them fast: 60 CMU frames onto the G1, one fox walk cycle onto the Go1.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

import act_phys
from act_phys.cli import main
from act_phys.errors import FormatError, MappingError
from retarget.automap import propose_mapping
from retarget.kinematics import MujocoKinematics
from retarget.mapping import PointMap, ScaleSpec
from retarget.robot_motion import RobotMotion, robot_joint_columns
from retarget.scale import collision_geoms, geom_lowest_z
from retarget.to_robot import (
    RetargetOptions,
    _drift_split,
    _runs,
    contact_schedule,
    prepare,
    solve_ik_baseline,
    source_contacts,
    to_robot,
)

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data"
G1 = ROOT / "examples" / "robots" / "unitree_g1" / "g1.xml"
GO1 = ROOT / "examples" / "robots" / "unitree_go1" / "go1.xml"


@pytest.fixture(scope="module")
def g1() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(G1))


@pytest.fixture(scope="module")
def go1() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(GO1))


@pytest.fixture(scope="module")
def cmu():
    # Without the T-pose frame, 30 fps, two seconds of walking.
    return act_phys.load(DATA / "cmu_01_01.bvh").slice(1, None, 4).slice(0, 60)


@pytest.fixture(scope="module")
def cmu_map(cmu, g1):
    return propose_mapping(cmu.skeleton, g1)


@pytest.fixture(scope="module")
def cmu_ik(cmu, g1, cmu_map) -> RobotMotion:
    return to_robot(cmu, g1, cmu_map, RetargetOptions(solver="ik"))


# --------------------------------------------------------------------------- contacts


def test_source_contacts_analytic() -> None:
    """Down (z = 0, still) for frames 0–14, lifted 15–24, landing at 25 still moving
    fast (trimmed until it slows, at 27); a one-frame lift at frame 5 is a closed gap."""
    fps, T = 30.0, 40
    X = np.zeros((T, 1, 3))
    X[15:25, 0, 2] = 0.2
    X[15:25, 0, 0] = np.linspace(0.05, 0.45, 10)
    X[25, 0, 0] = 0.48
    X[26:, 0, 0] = 0.6
    X[5, 0, 2] = 0.2
    c = source_contacts(X, fps, scale=1.0, height_rel=0.05, speed_rel=1.0, min_phase=0.07)
    want = np.zeros(T, bool)
    want[0:15] = True  # frame 14 leaves at 0.75 m/s, below 1 scale/s: still down
    want[27:] = True  # frames 25 and 26 move at 1.8 m/s: not down yet
    np.testing.assert_array_equal(c[:, 0], want)
    assert _runs(want) == [(0, 15), (27, 40)]


def test_drift_split() -> None:
    xy = np.concatenate([np.zeros((5, 2)), np.full((5, 2), [0.5, 0.0])])
    assert _drift_split(xy, radius=0.1) == [(0, 5), (5, 10)]
    assert _drift_split(xy, radius=1.0) == [(0, 10)]
    # A foot turning on the spot (a pivot) is split by its heading: 10 degrees a frame
    # with at most 30 degrees per piece.
    still = np.zeros((10, 2))
    heading = np.radians(10.0 * np.arange(10))
    assert _drift_split(still, 1.0, heading, np.radians(30.0)) == [(0, 4), (4, 8), (8, 10)]
    assert _drift_split(still, 1.0, heading) == [(0, 10)]


# --------------------------------------------------------------------------- CMU → G1


def test_ik_retarget_layout_limits_and_error(cmu, g1, cmu_ik: RobotMotion) -> None:
    rm = cmu_ik
    assert rm.num_frames == 60 and rm.fps == 30.0
    root, _, names = robot_joint_columns(g1)
    assert rm.root_adr == root == 0
    assert rm.joint_names == tuple(names) and len(names) == 29
    assert rm.joint_names[0] == "left_hip_pitch_joint"
    np.testing.assert_array_equal(rm.dof_pos, rm.qpos[:, 7:])
    np.testing.assert_allclose(np.linalg.norm(rm.root_quat, axis=1), 1.0, atol=1e-12)
    # Joint limits hold exactly, against the model's ranges.
    for j in range(1, g1.njnt):
        lo, hi = g1.jnt_range[j]
        v = rm.qpos[:, g1.jnt_qposadr[j]]
        assert np.all(v >= lo - 1e-12) and np.all(v <= hi + 1e-12), g1.joint(j).name
    # Keypoints are reached: a few cm at most on average, nothing unreachable.
    err = rm.keypoint_error
    assert err.shape == (60, 16)
    assert float(np.mean(err)) < 0.03
    assert rm.info["unreachable_frames"] == []
    # The reported error is the distance MuJoCo gives between point and target.
    pr = prepare(cmu, g1, propose_mapping(cmu.skeleton, g1), RetargetOptions(solver="ik"))
    kin = MujocoKinematics(g1, pr.points, threads=1)
    p = kin.positions(rm.qpos)[:, : pr.n_keypoints]
    np.testing.assert_allclose(
        np.linalg.norm(p - pr.targets[:, : pr.n_keypoints], axis=-1), err, atol=1e-9
    )
    # The robot walks the way the source walks: CMU 01_01 walks along -Y (its rest
    # facing), which the alignment turns to the robot's +X.
    dx, dy = rm.root_pos[-1, :2] - rm.root_pos[0, :2]
    assert dx > 0.15 and dx > 2 * abs(dy)
    assert rm.contacts is not None and rm.contacts.shape == (60, 2)
    assert rm.foot_names == ("left_ankle_roll_link", "right_ankle_roll_link")


def test_foot_lock_pins_targets_on_the_floor(cmu, g1, cmu_map) -> None:
    pr = prepare(cmu, g1, cmu_map)
    c = pr.contacts
    assert c.feet.any(axis=0).all()  # both feet touch down in two seconds of walking
    for i, k in enumerate(c.point_index):
        for a, e in _runs(c.points[:, i]):
            seg = pr.targets[a:e, k]
            # Pinned at standing height; horizontally constant between split points.
            np.testing.assert_allclose(seg[:, 2], pr.standing_height[k], atol=1e-12)
            cuts = sorted(x for x in pr.phase_splits[int(c.point_foot[i])] if a < x < e)
            for a2, e2 in zip([a, *cuts], [*cuts, e], strict=True):
                piece = pr.targets[a2:e2, k, :2]
                assert np.ptp(piece, axis=0).max() < 1e-12
    # The standing heights are the foot points' heights above the sole at rest: the G1
    # toe point is at the sole, the ankle above it.
    toe = next(k for k, p in enumerate(cmu_map.points) if p.source == "LeftToeBase")
    ankle = next(k for k, p in enumerate(cmu_map.points) if p.source == "LeftFoot")
    assert pr.standing_height[toe] == pytest.approx(0.0, abs=1e-9)
    assert 0.02 < pr.standing_height[ankle] < 0.08


def test_optimised_retarget_physical(cmu, g1, cmu_map) -> None:
    """The trajectory optimiser's result: exact limits, no floor penetration beyond
    2 mm, no self-collision deeper than 1 mm, pinned contact points that stay put, and
    smoother than the per-frame IK."""
    short = cmu.slice(0, 48)
    rm = to_robot(short, g1, cmu_map, RetargetOptions(solver="optimize"))
    assert rm.info["solver"] == "optimize"
    q = rm.qpos
    d = mujoco.MjData(g1)
    geoms = collision_geoms(g1)
    lowest, deepest = [], 0.0
    for t in range(len(q)):
        d.qpos[:] = q[t]
        mujoco.mj_forward(g1, d)
        lowest.append(geom_lowest_z(g1, d, geoms).min())
        for i in range(d.ncon):
            deepest = min(deepest, d.contact[i].dist)
    assert min(lowest) > -2e-3
    assert deepest > -1e-3
    for j in range(1, g1.njnt):
        lo, hi = g1.jnt_range[j]
        v = q[:, g1.jnt_qposadr[j]]
        assert np.all(v >= lo - 1e-9) and np.all(v <= hi + 1e-9)
    # Pinned points: horizontal drift within each phase of the schedule it was given.
    pr = prepare(short, g1, cmu_map)
    q_ik, _, _ = solve_ik_baseline(pr)
    sched = contact_schedule(pr, q_ik)
    for b, a, e in sched.phases():
        bid = int(sched.bodies[b])
        x = []
        for t in range(a, e):
            d.qpos[:] = q[t]
            mujoco.mj_kinematics(g1, d)
            x.append(d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ sched.local[t, b])
        x = np.asarray(x)
        assert np.abs(x[:, :2] - sched.anchor[a, b, :2]).max() < 5e-3
    jerk_opt = np.abs(np.diff(rm.dof_pos, 3, axis=0)).mean()
    jerk_ik = np.abs(np.diff(q_ik[:, 7:], 3, axis=0)).mean()
    assert jerk_opt < jerk_ik


def test_joint_map_source_equals_motion_source(cmu, g1, cmu_map) -> None:
    """A (JointMap, qpos, fps) source of a model built by mjcf.build retargets like the
    Motion itself."""
    import mjcf

    built = mjcf.build(cmu.skeleton)
    q = built.joint_map.to_qpos(cmu)
    a = to_robot((built.joint_map, q, cmu.fps), g1, cmu_map, RetargetOptions(solver="ik"))
    b = to_robot(cmu, g1, cmu_map, RetargetOptions(solver="ik"))
    np.testing.assert_allclose(a.qpos, b.qpos, atol=1e-6)


def test_unreachable_targets_are_reported(cmu, g1, cmu_map) -> None:
    huge = cmu_map.replace(scale=ScaleSpec(uniform=3.0, limbs="none"))
    rm = to_robot(cmu.slice(0, 10), g1, huge, RetargetOptions(solver="ik"))
    assert len(rm.info["unreachable_frames"]) == 10
    assert np.nanmax(rm.keypoint_error) > rm.info["unreachable_threshold_m"]


def test_bad_mapping_lists_bodies(cmu, g1, cmu_map) -> None:
    bad = cmu_map.replace(points=(*cmu_map.points, PointMap("LeftHand", "left_gripper")))
    with pytest.raises(MappingError) as e:
        to_robot(cmu, g1, bad)
    assert "left_gripper" in str(e.value) and "left_wrist_yaw_link" in str(e.value)


# --------------------------------------------------------------------------- fox → Go1


def test_fox_treadmill_walk_is_advanced(go1) -> None:
    asset = act_phys.load_asset(DATA / "fox-animations.glb")
    walk = asset.clip("Walk")
    mapping = propose_mapping(asset.skeleton, go1)
    rm = to_robot(walk, go1, mapping, RetargetOptions(solver="ik"))
    assert rm.info["in_place"].startswith("advanced")
    v = np.asarray(rm.info["in_place_velocity"])  # source m/s, source frame
    s = rm.info["scale"]["uniform"]
    travel = rm.root_pos[-1, :2] - rm.root_pos[0, :2]
    expected = s * np.linalg.norm(v) * rm.duration
    assert travel[0] > 0  # forward (+X)
    assert np.linalg.norm(travel) == pytest.approx(expected, rel=0.15)
    kept = to_robot(walk, go1, mapping, RetargetOptions(solver="ik", in_place="keep"))
    assert np.linalg.norm(kept.root_pos[-1, :2] - kept.root_pos[0, :2]) < 0.1 * expected
    assert rm.contacts is not None and rm.contacts.mean() > 0.4  # a walk stands ~60 %


# --------------------------------------------------------------------------- files


def test_npz_and_csv_round_trip(cmu_ik: RobotMotion, g1, tmp_path: Path) -> None:
    rm = cmu_ik
    p = rm.save_npz(tmp_path / "out.npz")
    with np.load(p) as z:
        for k in ("fps", "root_pos", "root_quat", "quat_order", "dof_pos", "joint_names"):
            assert k in z.files
        assert str(z["quat_order"]) == "wxyz"
        np.testing.assert_array_equal(z["root_quat"], rm.root_quat)
    back = RobotMotion.load_npz(p)
    np.testing.assert_array_equal(back.qpos, rm.qpos)
    np.testing.assert_array_equal(back.keypoint_error, rm.keypoint_error)
    np.testing.assert_array_equal(back.contacts, rm.contacts)
    assert back.joint_names == rm.joint_names and back.info["solver"] == "ik"
    # The simulate command reads it onto the robot to the same qpos.
    from act_phys.cli.simulate import read_robot_motion

    q, fps = read_robot_motion(p, g1)
    np.testing.assert_allclose(q, rm.qpos, atol=1e-12)
    assert fps == rm.fps
    # CSV: root xyz, root quat xyzw, joints; what np.loadtxt reads.
    c = rm.save_csv(tmp_path / "out.csv")
    rows = np.loadtxt(c, delimiter=",")
    assert rows.shape == (60, 7 + 29)
    np.testing.assert_allclose(rows[:, :3], rm.root_pos, atol=1e-8)
    np.testing.assert_allclose(rows[:, 3:6], rm.root_quat[:, 1:], atol=1e-8)
    np.testing.assert_allclose(rows[:, 6], rm.root_quat[:, 0], atol=1e-8)
    np.testing.assert_allclose(rows[:, 7:], rm.dof_pos, atol=1e-8)
    h = rm.save_csv(tmp_path / "h.csv", header=True)
    assert h.read_text().startswith("# root_x,root_y,root_z,root_qx,root_qy,root_qz,root_qw,")
    np.testing.assert_allclose(np.loadtxt(h, delimiter=","), rows)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["h.csv", "out.csv", "out.npz"]
    # A tracking-only npz (no qpos) reads too.
    np.savez(
        tmp_path / "t.npz",
        fps=30.0,
        root_pos=rm.root_pos,
        root_quat=rm.root_quat,
        dof_pos=rm.dof_pos,
        joint_names=np.array(rm.joint_names),
    )
    np.testing.assert_allclose(RobotMotion.load_npz(tmp_path / "t.npz").qpos, rm.qpos)
    with pytest.raises(FormatError, match="missing key"):
        np.savez(tmp_path / "bad.npz", fps=30.0)
        RobotMotion.load_npz(tmp_path / "bad.npz")


def test_cli_auto_map_then_map(tmp_path: Path, capsys) -> None:
    bvh = str(DATA / "cmu_01_01.bvh")
    out = tmp_path / "g1.npz"
    mp = tmp_path / "map.toml"
    args = [
        "retarget",
        bvh,
        "--frames",
        "1:121",
        "--step",
        "4",
        "--robot",
        str(G1),
        "--solver",
        "ik",
        "--no-progress",
    ]
    rc = main(
        [*args, "--auto-map", "--map", str(mp), "-o", str(out), "--json", str(tmp_path / "r.json")]
    )
    assert rc == 0
    assert mp.is_file() and out.is_file()
    rm = RobotMotion.load_npz(out)
    assert rm.num_frames == 30
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["retarget"]["solver"] == "ik"
    assert len(doc["keypoint_error_m"]) == 30
    assert doc["check"]["summary"]["joint_limit_max_deg"] == 0.0
    assert "keypoint error" in capsys.readouterr().out
    # The written map is read back and gives the same motion.
    rc = main([*args, "--map", str(mp), "-o", str(tmp_path / "g1b.csv")])
    assert rc == 0
    rows = np.loadtxt(tmp_path / "g1b.csv", delimiter=",")
    np.testing.assert_allclose(rows[:, 7:], rm.dof_pos, atol=1e-8)
    # --auto-map does not overwrite an edited map without --force.
    assert main([*args, "--auto-map", "--map", str(mp), "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main([*args, "--map", str(mp), "-o", str(tmp_path / "x.bvh")]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text(mp.read_text().replace('body = "left_knee_link"', 'body = "left_shin"'))
    assert main([*args, "--map", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "left_shin" in err and "left_knee_link" in err
