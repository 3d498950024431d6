"""Family 4 (joint limits): known excess on hinge, ball and slide joints."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _checks_models import G, limits_model

from act_phys.checks import joint_limits
from act_phys.checks.base import CheckContext, CheckOptions
from act_phys.rotations import axis_angle_to_quat


def test_hinge_and_ball_excess_degrees():
    m = limits_model()  # hinge ±30°, ball cone 40°, one unlimited hinge
    assert m.nq == 6
    T = 5
    q = np.zeros((T, m.nq))
    q[:, 0] = np.radians([10, 35, -42, 30, 0])  # hinge excess 0, 5, 12, 0, 0
    axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 0, 1]], float)
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    ball_deg = np.array([20, 55, 40, 47.5, 220])  # 220° is 140° the short way round
    for t in range(T):
        q[t, 1:5] = axis_angle_to_quat(axes[t] * np.radians(ball_deg[t]))
    q[4, 1:5] *= -1  # the same rotation with the other quaternion sign
    q[:, 5] = np.radians(400)  # unlimited: never counted
    r = joint_limits.run(CheckContext(m, q, 30.0))
    ex = r.series["excess_deg"]
    assert r.details["columns"]["excess_deg"] == ["hinge", "ball"]
    np.testing.assert_allclose(ex[:, 0], [0, 5, 12, 0, 0], atol=1e-9)
    np.testing.assert_allclose(ex[:, 1], [0, 15, 0, 7.5, 100], atol=1e-9)
    assert r.summary["joint_limit_max_deg"] == pytest.approx(100.0, abs=1e-9)
    assert r.summary["joint_limit_frames_pct"] == pytest.approx(80.0)  # frames 1, 2, 3, 4
    assert r.summary["limited_joints"] == 2
    assert [w["joint"] for w in r.details["worst_joints"]] == ["ball", "hinge"]
    # a 10° tolerance drops frame 3 (7.5°) and frame 1 keeps its 15° ball excess
    r2 = joint_limits.run(
        CheckContext(m, q, 30.0), options=CheckOptions(joint_limit_tolerance_deg=10)
    )
    assert r2.summary["joint_limit_frames_pct"] == pytest.approx(60.0)


def test_slide_excess_in_metres():
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="slider")
    b.add_joint(
        name="s", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0], range=[-0.1, 0.2], limited=True
    )
    b.add_geom(type=G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    m = spec.compile()
    q = np.array([[0.0], [0.25], [-0.13]])
    r = joint_limits.run(CheckContext(m, q, 30.0))
    np.testing.assert_allclose(r.series["excess_m"][:, 0], [0, 0.05, 0.03], atol=1e-12)
    assert r.summary["joint_limit_slide_max_mm"] == pytest.approx(50.0)
    assert r.summary["joint_limit_max_deg"] == 0.0
    assert r.summary["joint_limit_frames_pct"] == pytest.approx(100 * 2 / 3)
