"""Tests for retarget.simulate (tracking in MuJoCo), retarget.gains and act-phys simulate.

Evidence: analytic cases (a pendulum's sinusoid, free fall under g and under a saturated
residual force, composite inertia about an axis), MuJoCo as reference (the ground
carries the body weight when standing), round trips (npz, JSON), and the robots'
own actuators.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from act_phys.checks.base import CONTACT_SITE_PREFIX, SCALE_NUMERIC
from act_phys.cli import main
from act_phys.errors import FormatError, InputError
from retarget import Rollout, SimulateOptions, simulate
from retarget.gains import joint_gains, support_dofs
from retarget.simulate import add_floor, has_floor, lower_to_floor, reference_derivatives

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"
GO1 = ROBOTS / "unitree_go1" / "go1.xml"
G1 = ROBOTS / "unitree_g1" / "g1.xml"
G = 9.81
_J = mujoco.mjtJoint
_G = mujoco.mjtGeom


# --------------------------------------------------------------------------- models


def pendulum() -> mujoco.MjModel:
    """A 1 m, 1 kg capsule on a hinge about y, hanging from z = 1.5 m."""
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="arm", pos=[0, 0, 1.5])
    b.add_joint(name="hinge", type=_J.mjJNT_HINGE, axis=[0, 1, 0])
    b.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -1], size=[0.05, 0, 0], mass=1.0)
    return spec.compile()


def floating_box(mass: float = 2.0) -> mujoco.MjModel:
    """A free 20 cm box at z = 1 m, no floor."""
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="box", pos=[0, 0, 1])
    b.add_freejoint(name="root")
    b.add_geom(type=_G.mjGEOM_BOX, size=[0.1, 0.1, 0.1], mass=mass)
    return spec.compile()


def capsule_biped() -> mujoco.MjModel:
    """A two-leg capsule body with flat box feet, standing on a floor at qpos0.

    Pelvis (free) → hip (ball) → thigh 0.4 m → knee (hinge) → shin 0.4 m → ankle
    (ball) → 20 × 10 cm foot. Contact sites on the feet, scale 0.85 m.
    """
    spec = mujoco.MjSpec()
    spec.add_numeric(name=SCALE_NUMERIC, data=[0.85], size=1)
    spec.worldbody.add_geom(name="floor", type=_G.mjGEOM_PLANE, size=[0, 0, 0.05])
    foot_h = 0.03
    # The foot box's sole is 5 cm below the ankle, the ankle 0.8 m below the pelvis.
    pelvis = spec.worldbody.add_body(name="pelvis", pos=[0, 0, 0.85])
    pelvis.add_freejoint(name="root")
    pelvis.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[-0.1, 0, 0, 0.1, 0, 0], size=[0.07, 0, 0])
    pelvis.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0.05, 0, 0, 0.45], size=[0.1, 0, 0])
    for side, x in (("l", 0.1), ("r", -0.1)):
        thigh = pelvis.add_body(name=f"thigh_{side}", pos=[x, 0, 0])
        thigh.add_joint(name=f"hip_{side}", type=_J.mjJNT_BALL)
        thigh.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, -0.05, 0, 0, -0.35], size=[0.05, 0, 0])
        shin = thigh.add_body(name=f"shin_{side}", pos=[0, 0, -0.4])
        shin.add_joint(name=f"knee_{side}", type=_J.mjJNT_HINGE, axis=[1, 0, 0])
        shin.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, -0.05, 0, 0, -0.35], size=[0.04, 0, 0])
        foot = shin.add_body(name=f"foot_{side}", pos=[0, 0, -0.4])
        foot.add_joint(name=f"ankle_{side}", type=_J.mjJNT_BALL)
        foot.add_geom(
            type=_G.mjGEOM_BOX, pos=[0, -0.04, -0.05 + foot_h / 2], size=[0.05, 0.1, foot_h / 2]
        )
        foot.add_site(name=f"{CONTACT_SITE_PREFIX}foot_{side}", pos=[0, -0.04, -0.05])
    return spec.compile()


def go1(kind: str | None = None) -> mujoco.MjModel:
    """The project's Go1 with a floor and optionally Unitree-sized actuators: ``"position"``
    servos (kp 100 N·m/rad, kv 3, forcerange ±23.7 / ±35.55 N·m at the knees) or ``"motor"``
    (ctrlrange the same torques)."""
    spec = mujoco.MjSpec.from_file(str(GO1))
    add_floor(spec)
    if kind is not None:
        for j in spec.joints:
            if j.type != _J.mjJNT_HINGE:
                continue
            lim = 35.55 if "calf" in j.name else 23.7
            a = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
            if kind == "motor":
                a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
                a.ctrlrange = [-lim, lim]
            else:
                a.set_to_position(kp=100.0, kv=3.0)
                a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
                a.forcerange = [-lim, lim]
    return spec.compile()


def go1_stand(model: mujoco.MjModel, frames: int) -> np.ndarray:
    """Go1 in the standard stand (thigh 0.9, calf −1.8 rad) lowered onto the floor."""
    q = model.qpos0.copy()
    q[7:19] = [0.0, 0.9, -1.8] * 4
    return np.repeat(lower_to_floor(model, q), frames, axis=0)


def sinusoid(fps: float, seconds: float = 2.0) -> np.ndarray:
    t = np.arange(0.0, seconds, 1.0 / fps)
    return (0.5 * np.sin(2 * np.pi * t))[:, None]


QUIET = {"check": False}


# ----------------------------------------------------------------------- reference


def test_reference_derivatives_match_the_analytic_sinusoid():
    fps = 120.0
    q = sinusoid(fps)
    t = np.arange(len(q)) / fps
    vmid, qvel, qacc = reference_derivatives(pendulum(), q, fps)
    w = 2 * np.pi
    assert vmid.shape == (len(q) - 1, 1)
    # Central differences: O(h²) error, (w h)² / 6 relative for velocity, /12 for acceleration.
    v_true, a_true = 0.5 * w * np.cos(w * t), -0.5 * w**2 * np.sin(w * t)
    assert np.abs(qvel[1:-1, 0] - v_true[1:-1]).max() < 0.5 * w * (w / fps) ** 2 / 5
    assert np.abs(qacc[1:-1, 0] - a_true[1:-1]).max() < 0.5 * w**2 * (w / fps) ** 2 / 10


# -------------------------------------------------------------------------- tracking


def test_pendulum_tracks_a_sinusoid_with_feedforward():
    m, fps = pendulum(), 60.0
    q = sinusoid(fps)
    with_ff = simulate(m, q, fps, SimulateOptions(scale=1.0, **QUIET))
    without = simulate(m, q, fps, SimulateOptions(scale=1.0, feedforward=False, **QUIET))
    assert with_ff.control == "pd" and with_ff.substeps == 8
    assert with_ff.joint_error.max() < 1e-3
    assert without.joint_error.max() > 20 * with_ff.joint_error.max()
    # Explicit PD (Euler) tracks too; linear (slerp) interpolation is worse than cubic.
    euler = simulate(m, q, fps, SimulateOptions(scale=1.0, integrator="euler", **QUIET))
    assert euler.joint_error.max() < 1e-3
    linear = simulate(m, q, fps, SimulateOptions(scale=1.0, interpolation="linear", **QUIET))
    assert linear.joint_error.max() > 1.5 * with_ff.joint_error.max()
    # Halving nothing but the frame rate's sub-step: finer reference, smaller error.
    fine = simulate(m, sinusoid(240.0), 240.0, SimulateOptions(scale=1.0, **QUIET))
    assert fine.joint_error.max() < 0.2 * with_ff.joint_error.max()


def test_torque_budget_saturates_and_is_reported():
    m, fps = pendulum(), 60.0
    q = sinusoid(fps)
    r = simulate(m, q, fps, SimulateOptions(scale=1.0, torque_limits={"hinge": 2.0}, **QUIET))
    assert r.effort_names == ("hinge",) and r.effort_budget_source == ("given",)
    assert r.effort_budget[0] == 2.0
    assert np.abs(r.effort).max() <= 2.0 + 1e-12
    assert r.effort_peak_ratio[0] == pytest.approx(1.0, abs=1e-12)
    share = float(np.mean(np.abs(r.effort[:, 0]) >= 2.0 * (1 - 1e-6)))
    assert 0.05 < share < 1.0
    assert r.saturated_share[0] == pytest.approx(share)
    assert r.summary["effort_peak_ratio_max"] == pytest.approx(1.0)
    # The generalised torque recorded is the effort (no actuators, no residual).
    assert np.allclose(r.torque[:, 0], r.effort[:, 0], atol=1e-9)
    # It needs ~7 N·m at the peak, so the clipped one tracks worse than the free one.
    free = simulate(m, q, fps, SimulateOptions(scale=1.0, **QUIET))
    assert free.effort_peak_ratio[0] < 1.0
    assert r.joint_error.max() > 10 * free.joint_error.max()


def test_unsupported_box_falls_at_the_free_fall_frame():
    fps, d = 30.0, 0.5
    q = np.repeat(floating_box().qpos0[None], 30, axis=0)
    r = simulate(floating_box(), q, fps, SimulateOptions(fall_distance=d, **QUIET))
    expected = math.ceil(math.sqrt(2 * d / G) * fps)
    assert r.fell and abs(r.fall_frame - expected) <= 1
    assert r.fall_reason == "root height"
    assert r.effort.shape == (30, 0)
    # Ballistic: the drop after k frames is g t² / 2 to the integrator's O(h) error.
    t = np.arange(30) / fps
    assert np.abs((1.0 - r.qpos[:, 2]) - 0.5 * G * t**2).max() < 0.02


def test_zero_residual_budget_changes_nothing():
    m = floating_box()
    q = np.repeat(m.qpos0[None], 20, axis=0)
    off = simulate(m, q, 30.0, SimulateOptions(fall_distance=0.5, **QUIET))
    tiny = simulate(m, q, 30.0, SimulateOptions(fall_distance=0.5, residual_force=1e-12, **QUIET))
    assert off.residual_force_ratio.max() == 0.0
    assert np.abs(off.qpos - tiny.qpos).max() < 1e-9
    some = simulate(m, q, 30.0, SimulateOptions(fall_distance=0.5, residual_force=0.3, **QUIET))
    assert np.abs(off.qpos - some.qpos).max() > 0.05


def test_saturated_residual_force_is_reported_and_slows_the_fall():
    m, fps, d, b = floating_box(), 30.0, 0.5, 0.3
    q = np.repeat(m.qpos0[None], 30, axis=0)
    r = simulate(m, q, fps, SimulateOptions(fall_distance=d, residual_force=b, **QUIET))
    assert r.residual_budget == b
    assert r.residual_force_ratio.max() == pytest.approx(b, abs=1e-12)
    # The spring saturates within the first frame and stays there while the box falls.
    assert np.all(r.residual_force_ratio[1:] == pytest.approx(b, abs=1e-12))
    assert r.summary["residual_force_ratio_mean"] == pytest.approx(b * 29 / 30, abs=1e-9)
    expected = math.ceil(math.sqrt(2 * d / ((1 - b) * G)) * fps)
    assert r.fell and abs(r.fall_frame - expected) <= 1
    # A budget above body weight holds the box where it is.
    held = simulate(m, q, fps, SimulateOptions(fall_distance=d, residual_force=2.0, **QUIET))
    assert not held.fell and held.root_height_error.max() < 0.01
    assert held.residual_force_ratio[5:].mean() == pytest.approx(1.0, abs=0.02)


def test_capsule_biped_stands_in_its_rest_pose_for_two_seconds():
    m = capsule_biped()
    q = np.repeat(m.qpos0[None], 61, axis=0)
    r = simulate(m, q, 30.0, SimulateOptions(**QUIET))
    assert not r.fell and r.fall_frame is None
    assert r.joint_error.max() < 0.02 and r.body_error.max() < 0.01
    assert r.contact_bodies == ("foot_l", "foot_r")
    # MuJoCo's contact forces carry the body weight, split between the feet.
    assert r.ground_force[10:].mean() == pytest.approx(r.mass * G, rel=0.03)
    assert r.contact_force[10:].mean(axis=0) == pytest.approx([r.mass * G / 2] * 2, rel=0.1)
    assert r.scale == 0.85 and r.fall_distance == pytest.approx(0.425)
    assert set(r.info["support_dofs"]) >= {"ankle_l:x", "knee_r", "hip_l:y"}


def test_go1_holds_its_stand_with_its_own_actuators():
    for kind in ("position", "motor"):
        m = go1(kind)
        q = go1_stand(m, 31)
        r = simulate(m, q, 30.0, SimulateOptions(**QUIET))
        assert r.control == "actuators" and r.effort.shape == (31, 12)
        assert not r.fell, kind
        assert r.joint_error.max() < 0.05 and r.body_error.max() < 0.03, kind
        assert r.ground_force[10:].mean() == pytest.approx(r.mass * G, rel=0.05), kind
        assert np.all(np.abs(r.effort) <= r.effort_budget * (1 + 1e-9)), kind
        src = "actuator forcerange" if kind == "position" else "actuator ctrlrange"
        assert set(r.effort_budget_source) == {src}
        assert r.effort_budget.max() == pytest.approx(35.55)
    # Position servos: the stiffness is the actuator's own (100 N·m/rad), so the knees
    # sag by about torque / kp, much more than the PD of the mass rule lets them.
    servo = simulate(
        go1("position"), go1_stand(go1("position"), 31), 30.0, SimulateOptions(**QUIET)
    )
    pd = simulate(go1(), go1_stand(go1(), 31), 30.0, SimulateOptions(**QUIET))
    assert pd.control == "pd" and not pd.fell
    assert servo.joint_error.mean() > 2 * pd.joint_error.mean()


def test_g1_stands_with_the_pd_of_the_mass_rule():
    spec = mujoco.MjSpec.from_file(str(G1))
    add_floor(spec)
    m = spec.compile()
    q = np.repeat(lower_to_floor(m, m.qpos0), 31, axis=0)
    r = simulate(m, q, 30.0, SimulateOptions(**QUIET))
    assert not r.fell and r.joint_error.max() < 0.02
    assert r.contact_bodies == ("left_ankle_roll_link", "right_ankle_roll_link")
    assert r.ground_force[10:].mean() == pytest.approx(r.mass * G, rel=0.05)
    assert r.info["armature"], "the ankles carry the body: stabilising armature expected"


# --------------------------------------------------------------------------- gains


def test_gains_follow_the_inertia_each_joint_moves():
    m = pendulum()
    g = joint_gains(m, omega=10.0, zeta=1.0)
    # Capsule 1 kg, 1 m: solid-cylinder-plus-caps inertia about the hinge from MuJoCo's
    # body inertia + parallel axis (independent of mj_fullM).
    axis_inertia = m.body_inertia[1][1] + m.body_mass[1] * np.sum(m.body_ipos[1] ** 2)
    assert g.inertia[0] == pytest.approx(axis_inertia, rel=1e-9)
    assert g.kp[0] == pytest.approx(100.0 * axis_inertia)
    assert g.kd[0] == pytest.approx(2 * math.sqrt(g.kp[0] * g.inertia[0]))
    # Budget: g r (2 m_sub + M / 4) with the reach 1 m + cap radius 0.05 m.
    assert g.budget[0] == pytest.approx(G * 1.05 * (2 + 0.25), rel=1e-6)
    assert g.budget_source == ("mass rule",) and not g.support[0]


def test_support_chain_joints_are_tuned_for_the_body_they_carry():
    m = capsule_biped()
    g = joint_gains(m)
    # Both feet carry contact sites, so both legs are support chains; the pelvis is not.
    assert g.support.all()
    sup = support_dofs(m, [m.body("foot_l").id])
    names = dict(zip(g.names, range(len(g.names)), strict=True))
    k = names["knee_l"]
    assert g.support[k] and sup[m.jnt_dofadr[m.joint("knee_l").id]]
    assert not sup[m.jnt_dofadr[m.joint("knee_r").id]]
    # The knee carries everything above it: about its axis (x, through the knee), the
    # inertia of every other body, computed here from MuJoCo's body frames.
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    knee = m.joint("knee_l").id
    a, p = d.xaxis[knee], d.xanchor[knee]
    inside = {m.body("shin_l").id, m.body("foot_l").id}
    rest = 0.0
    for b in range(1, m.nbody):
        if b in inside:
            continue
        c = d.xipos[b] - p
        r2 = float(c @ c - (c @ a) ** 2)
        Rb = d.ximat[b].reshape(3, 3)
        rest += m.body_mass[b] * r2 + a @ Rb @ np.diag(m.body_inertia[b]) @ Rb.T @ a
    assert g.inertia[k] == pytest.approx(rest, rel=1e-9)
    assert g.inertia[k] > 20 * g.inertia_subtree[k]
    assert g.budget[k] == pytest.approx(
        G
        * g_reach(m, "knee_l")
        * (2 * m.body_subtreemass[m.body("shin_l").id] + m.body_subtreemass[0]),
        rel=1e-6,
    )


def g_reach(m: mujoco.MjModel, joint: str) -> float:
    """Largest distance from the joint to its subtree's body CoMs and geom bounds."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    j = m.joint(joint).id
    p = d.xanchor[j]
    root = m.jnt_bodyid[j]
    out = 0.0
    for b in range(m.nbody):
        x = b
        while x > 0 and x != root:
            x = m.body_parentid[x]
        if x != root:
            continue
        out = max(out, float(np.linalg.norm(d.xipos[b] - p)))
        for gid in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]):
            out = max(out, float(np.linalg.norm(d.geom_xpos[gid] - p)) + m.geom_rbound[gid])
    return out


# --------------------------------------------------------------------- rollout I/O


def test_rollout_npz_and_json_round_trip(tmp_path):
    m = capsule_biped()
    q = np.repeat(m.qpos0[None], 8, axis=0)
    r = simulate(m, q, 30.0, SimulateOptions(residual_force=0.05))
    assert r.check_report is not None and r.check_report.summary["frames"] == 8
    path = r.save(tmp_path / "out" / "rollout.npz")
    assert not any(p.name.startswith(".") for p in path.parent.iterdir())
    back = Rollout.load(path)
    for name in (
        "qpos",
        "qvel",
        "qpos_ref",
        "ctrl",
        "torque",
        "effort",
        "contact_force",
        "joint_error",
        "body_error",
        "residual_force_ratio",
        "effort_budget",
    ):
        assert np.array_equal(getattr(back, name), getattr(r, name)), name
    for name in (
        "fps",
        "substeps",
        "control",
        "effort_names",
        "effort_budget_source",
        "contact_bodies",
        "fell",
        "fall_frame",
        "fall_reason",
        "scale",
        "mass",
        "options",
        "info",
        "residual_budget",
    ):
        assert getattr(back, name) == getattr(r, name), name
    assert back.check_report.summary == r.check_report.summary
    assert back.summary == r.summary
    text = r.to_json(tmp_path / "r.json", source={"path": "x"})
    d = json.loads((tmp_path / "r.json").read_text())
    assert d == json.loads(text)
    assert d["source"] == {"path": "x"} and d["summary"]["frames"] == 8
    assert len(d["channels"]) == len(r.effort_names) and len(d["series"]["joint_error_rad"]) == 8
    assert d["check"]["summary"]["frames"] == 8
    with pytest.raises(FormatError):
        Rollout.load(tmp_path / "r.json")
    # The file is also a plain qpos + fps npz (what act-phys check --model reads).
    with np.load(path) as z:
        assert np.array_equal(z["qpos"], r.qpos) and float(z["fps"]) == 30.0


# --------------------------------------------------------------------------- errors


def test_bad_input_is_named():
    m = pendulum()
    with pytest.raises(InputError, match=r"\(T, nq=1\)"):
        simulate(m, np.zeros((5, 2)), 30.0)
    bad = np.zeros((5, 1))
    bad[3] = np.nan
    with pytest.raises(InputError, match="frame 3"):
        simulate(m, bad, 30.0)
    with pytest.raises(InputError, match="free-floating root"):
        simulate(m, np.zeros((5, 1)), 30.0, SimulateOptions(residual_force=0.1))
    with pytest.raises(InputError, match="no actuators"):
        simulate(m, np.zeros((5, 1)), 30.0, SimulateOptions(control="actuators"))
    with pytest.raises(InputError, match="hinge"):
        simulate(m, np.zeros((5, 1)), 30.0, SimulateOptions(torque_limits={"elbow": 1.0}))
    with pytest.raises(InputError, match="control"):
        SimulateOptions(control="torque")
    with pytest.raises(InputError, match="residual_force"):
        SimulateOptions(residual_force=-1)


def test_floor_helpers():
    spec = mujoco.MjSpec.from_file(str(GO1))
    assert not has_floor(spec.compile())
    add_floor(spec)
    m = spec.compile()
    assert has_floor(m)
    q = go1_stand(m, 2)
    q[:, 2] += 0.3
    q = lower_to_floor(m, q)
    d = mujoco.MjData(m)
    d.qpos[:] = q[0]
    mujoco.mj_forward(m, d)
    feet = [m.body(f"{leg}_calf").id for leg in ("FR", "FL", "RR", "RL")]
    touching = {int(m.geom_bodyid[c.geom[1]]) for c in d.contact[: d.ncon]}
    assert touching == set(feet)
    assert max(-c.dist for c in d.contact[: d.ncon]) < 1e-9


# ------------------------------------------------------------------------------ CLI


def _robot_motion(path: Path, frames: int = 16, names=None) -> None:
    m = go1()
    q = go1_stand(m, frames)
    joints = [m.joint(j).name for j in range(1, m.njnt)]
    np.savez(
        path,
        fps=np.array(30.0),
        root_pos=q[:, :3],
        root_quat=q[:, 3:7],
        dof_pos=q[:, 7:][:, ::-1],  # any joint order
        joint_names=np.array((names or joints)[::-1]),
    )


def test_cli_simulates_a_robot_motion(tmp_path, capsys):
    src = tmp_path / "go1.npz"
    _robot_motion(src)
    out, rep = tmp_path / "roll.npz", tmp_path / "roll.json"
    code = main(["simulate", str(src), "--robot", str(GO1), "-o", str(out), "--json", str(rep)])
    assert code == 0
    text = capsys.readouterr().out
    assert "stayed up" in text and "sim speed" in text
    r = Rollout.load(out)
    assert r.num_frames == 16 and not r.fell
    assert np.allclose(r.qpos_ref[:, 7:], go1_stand(go1(), 16)[:, 7:])
    d = json.loads(rep.read_text())
    assert d["source"]["robot"] == str(GO1) and d["check"] is not None
    # Frames, a skeleton motion with --robot, and a joint the robot lacks.
    assert (
        main(
            [
                "simulate",
                str(src),
                "--robot",
                str(GO1),
                "--frames",
                "2:10",
                "--no-check",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert Rollout.load(out).num_frames == 8
    bad = tmp_path / "bad.npz"
    _robot_motion(bad, names=["FR_hip_joint"] * 11 + ["wing_joint"])
    assert main(["simulate", str(bad), "--robot", str(GO1), "-o", str(out)]) == 2
    assert "wing_joint" in capsys.readouterr().err


def test_cli_reads_robot_motion_files_of_the_retargeter(tmp_path):
    from retarget.robot_motion import RobotMotion

    q = go1_stand(go1(), 12)
    src = tmp_path / "rm.npz"
    RobotMotion.from_qpos(mujoco.MjModel.from_xml_path(str(GO1)), q, 30.0).save_npz(src)
    out = tmp_path / "r.npz"
    assert main(["simulate", str(src), "--robot", str(GO1), "--no-check", "-o", str(out)]) == 0
    r = Rollout.load(out)
    assert np.allclose(r.qpos_ref, q) and not r.fell
    # The same motion with an xyzw root quaternion, as quat_order says.
    with np.load(src) as z:
        arrays = {k: z[k] for k in ("fps", "root_pos", "dof_pos", "joint_names")}
        arrays["root_quat"] = z["root_quat"][:, [1, 2, 3, 0]]
    np.savez(tmp_path / "xyzw.npz", quat_order=np.array("xyzw"), **arrays)
    assert (
        main(
            [
                "simulate",
                str(tmp_path / "xyzw.npz"),
                "--robot",
                str(GO1),
                "--no-check",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert np.allclose(Rollout.load(out).qpos_ref, q)


def test_cli_simulates_a_skeleton_motion(tmp_path):
    bvh = Path(__file__).resolve().parents[1] / "examples" / "data" / "cmu_01_01.bvh"
    out = tmp_path / "cmu.npz"
    code = main(
        [
            "simulate",
            str(bvh),
            "--frames",
            "1:25",
            "--residual-force",
            "0.2",
            "--no-check",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    r = Rollout.load(out)
    assert r.num_frames == 24 and r.control == "pd" and r.residual_budget == 0.2
    assert r.effort.shape[1] == 30 * 3  # every non-root ball joint of the 31-joint CMU rig
    assert main(["simulate", str(bvh), "--robot", str(GO1), "-o", str(out)]) == 2


def test_forced_pd_ignores_the_models_actuators():
    # Position servos with ctrl left at 0 would pull every joint to 0; "pd" turns them off.
    m = go1("position")
    q = go1_stand(m, 16)
    pd = simulate(m, q, 30.0, SimulateOptions(control="pd", **QUIET))
    assert pd.control == "pd" and not pd.fell
    assert np.abs(pd.ctrl).max() == 0.0 and pd.joint_error.max() < 0.01
    ref = simulate(go1(), q, 30.0, SimulateOptions(**QUIET))
    assert np.allclose(pd.qpos, ref.qpos, atol=1e-9)
