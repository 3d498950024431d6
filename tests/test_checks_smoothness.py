"""Smoothness check: analytic jerk, injected jitter and root spikes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from act_phys.checks import smoothness
from act_phys.checks.base import CheckContext
from act_phys.errors import InputError


def arm_model(ball: bool = False) -> mujoco.MjModel:
    """A free torso with one arm on a hinge (or a ball joint) and a forearm on a hinge."""
    spec = mujoco.MjSpec()
    torso = spec.worldbody.add_body(name="torso", pos=[0, 0, 1])
    torso.add_freejoint(name="root")
    torso.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    arm = torso.add_body(name="arm", pos=[0.1, 0, 0])
    jt = mujoco.mjtJoint.mjJNT_BALL if ball else mujoco.mjtJoint.mjJNT_HINGE
    arm.add_joint(name="shoulder", type=jt, axis=[0, 1, 0])
    arm.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0.3, 0, 0], size=[0.03, 0, 0])
    fore = arm.add_body(name="forearm", pos=[0.3, 0, 0])
    fore.add_joint(name="elbow", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    fore.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0.3, 0, 0], size=[0.03, 0, 0]
    )
    return spec.compile()


def smooth_qpos(m: mujoco.MjModel, T: int, fps: float, ball: bool = False) -> np.ndarray:
    t = np.arange(T) / fps
    q = np.tile(m.qpos0, (T, 1))
    q[:, 0] = 0.8 * t  # walking pace
    q[:, 2] = 1.0 + 0.02 * np.sin(2 * np.pi * 2.0 * t)  # a 2 Hz bob
    shoulder = 0.6 * np.sin(2 * np.pi * 1.0 * t)
    if ball:
        axis = np.array([0.0, 0.6, 0.8])
        q[:, 7] = np.cos(shoulder / 2)
        q[:, 8:11] = np.sin(shoulder / 2)[:, None] * axis
        q[:, 11] = 0.3 * np.sin(2 * np.pi * 1.5 * t)
    else:
        q[:, 7] = shoulder
        q[:, 8] = 0.3 * np.sin(2 * np.pi * 1.5 * t)
    return q


def discrete_jerk(A, w, fps, T):
    """Exact mean |third difference| x fps^3 of A sin(w t) at t = k / fps."""
    t = np.arange(T) / fps
    return np.abs(np.diff(A * np.sin(w * t), 3)) * fps**3


@pytest.mark.parametrize("ball", [False, True])
def test_jerk_of_sinusoids(ball):
    fps, T = 60.0, 241
    m = arm_model(ball)
    r = smoothness.run(CheckContext(m, smooth_qpos(m, T, fps, ball), fps))
    w1, w2 = 2 * np.pi * 1.0, 2 * np.pi * 1.5
    d1 = discrete_jerk(0.6, w1, fps, T)
    d2 = discrete_jerk(0.3, w2, fps, T)
    # the exact discrete value (a ball joint about a fixed axis behaves as a hinge) ...
    assert r.summary["jerk"] == pytest.approx(0.5 * (d1.mean() + d2.mean()), rel=1e-9)
    # ... is the analytic A w^3 mean|cos| up to the stencil's (2 sin(wh/2) / wh)^3
    tc = (np.arange(T - 3) + 1.5) / fps
    analytic = 0.5 * (
        np.mean(np.abs(0.6 * w1**3 * np.cos(w1 * tc)))
        + np.mean(np.abs(0.3 * w2**3 * np.cos(w2 * tc)))
    )
    assert r.summary["jerk"] == pytest.approx(analytic, rel=5e-3)
    assert r.summary["jerk_max"] == pytest.approx(max(d1.mean(), d2.mean()), rel=1e-9)
    assert np.isnan(r.series["jerk"][[0, T - 2, T - 1]]).all()


def test_jerk_matches_gmr_definition_on_hinges():
    # hinge-only: jerk = mean |np.diff(angles, 3)| * fps^3, GMR's formula
    fps, T = 30.0, 90
    m = arm_model()
    q = smooth_qpos(m, T, fps)
    q[:, 7:9] += np.random.default_rng(1).normal(scale=0.01, size=(T, 2))
    r = smoothness.run(CheckContext(m, q, fps))
    assert r.summary["jerk"] == pytest.approx(np.abs(np.diff(q[:, 7:9], 3, axis=0)).mean() * fps**3)


def test_jitter_amplitude_recovered():
    fps, T, sigma = 30.0, 600, 0.005
    m = arm_model()
    q = smooth_qpos(m, T, fps)
    clean = smoothness.run(CheckContext(m, q, fps))
    noisy_q = q.copy()
    rng = np.random.default_rng(7)
    noisy_q[:, :3] += rng.normal(scale=sigma, size=(T, 3))
    noisy = smoothness.run(CheckContext(m, noisy_q, fps))
    assert noisy.summary["jitter_mm"] == pytest.approx(1000 * sigma, rel=0.1)
    # the vigorous smooth motion (forearm tip at ~2 m/s) leaks 0.012 mm
    assert clean.summary["jitter_mm"] < 0.01 * 1000 * sigma
    assert noisy.thresholds["jitter_filter_frames"] == 7


def test_jitter_localised_in_time():
    fps, T, sigma = 60.0, 600, 0.003
    m = arm_model()
    q = smooth_qpos(m, T, fps)
    rng = np.random.default_rng(11)
    q[200:400, :3] += rng.normal(scale=sigma, size=(200, 3))
    s = smoothness.run(CheckContext(m, q, fps)).series["jitter_mm"]
    assert np.sqrt(np.nanmean(s[220:380] ** 2)) == pytest.approx(1000 * sigma, rel=0.1)
    quiet = np.r_[s[20:170], s[430:580]]
    assert np.nanmax(quiet) < 0.02 * 1000 * sigma


def test_root_teleport_spikes():
    fps, T, delta = 30.0, 120, 0.05
    m = arm_model()
    q = smooth_qpos(m, T, fps)
    clean = smoothness.run(CheckContext(m, q, fps))
    assert clean.summary["root_acc_spike_frames"] == 0
    # the 2 Hz bob of 2 cm peaks at 0.02 (4 pi)^2 = 3.16 m/s^2
    assert clean.summary["root_acc_max"] == pytest.approx(0.02 * (4 * np.pi) ** 2, rel=0.02)
    q[50, 1] += delta
    r = smoothness.run(CheckContext(m, q, fps))
    assert r.summary["root_acc_spike_frames"] == 3
    assert r.details["spike_frames"] == [49, 50, 51]
    assert r.summary["root_acc_max"] == pytest.approx(2 * delta * fps**2, rel=0.02)


def test_short_clip_and_bad_input():
    m = arm_model()
    r = smoothness.run(CheckContext(m, np.tile(m.qpos0, (3, 1)), 30.0))
    assert r.summary["jerk"] is None and r.summary["jitter_mm"] is None
    assert r.summary["root_acc_max"] == 0.0
    with pytest.raises(InputError):
        smoothness.run(CheckContext(m, np.tile(m.qpos0, (3, 1)), 30.0), spike_g=0)


@pytest.mark.parametrize("f_ratio", [1 / 12, 1 / 8, 1 / 6])
def test_jitter_filter_gain_on_a_sinusoid(f_ratio):
    # the 7-frame filter is the sixth difference / sqrt(924): its residual of a sinusoid
    # at f = f_ratio * fps is exactly A (2 sin(pi f_ratio))^6 / sqrt(924), whatever fps
    A, T = 0.3, 400
    k = np.arange(T)
    x = np.zeros((T, 1, 3))
    x[:, 0, 0] = A * np.sin(2 * np.pi * f_ratio * k + 0.3)
    res, retention = smoothness.jitter_residual(x)
    # one residual degree of freedom: x - Hx = -h[0] * (sixth difference), so the
    # white-noise retention is 924 h[0]^2 (924 = C(12, 6), the sum of squared taps)
    assert retention == pytest.approx(924 * smoothness.savgol_coeffs(7, 5)[0] ** 2, rel=1e-9)
    gain = (2 * np.sin(np.pi * f_ratio)) ** 6 / np.sqrt(924)
    centre = k[3 : T - 3]  # frame of each residual
    expect = A * gain * np.abs(np.sin(2 * np.pi * f_ratio * centre + 0.3))
    np.testing.assert_allclose(np.abs(res[:, 0, 0]), expect, atol=1e-12)
    # below fps / 6 it keeps under 3.3 % of the motion; white noise comes out at 100 %
    assert gain <= 1 / np.sqrt(924) + 1e-12


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_jitter_flag_per_frame(fps):
    # noise on the root alone (the hardest case: three numbers per frame), 4x the
    # tolerance of 0.5 % of the 1 m scale, over the middle third of the clip
    T, sigma = int(10 * fps), 0.02
    m = arm_model()
    q = smooth_qpos(m, T, fps)
    a, b = T // 3, 2 * T // 3
    rng = np.random.default_rng(3)
    q[a:b, :3] += rng.normal(scale=sigma, size=(b - a, 3))
    r = smoothness.run(CheckContext(m, q, fps, scale=1.0))
    flag = r.series["jitter"]
    assert r.thresholds["jitter_tolerance_m"] == pytest.approx(0.005)
    assert r.thresholds["jitter_flag_window_frames"] == 7
    # the median keeps the edges: flagged inside, and nothing beyond the filter's reach
    # (3 frames) plus one
    assert flag[a + 3 : b - 3].all()
    assert not flag[: a - 4].any() and not flag[b + 4 :].any()
    local = r.series["jitter_local_mm"][a + 3 : b - 3]
    # a median of a 3-dof chi-square reads low by at most 11 %
    assert 0.85 * 20.0 < np.sqrt(np.mean(local**2)) < 1.02 * 20.0
    assert r.summary["jitter_frames_pct"] == pytest.approx(100 * flag.mean())
    assert r.summary["jitter_mm"] == pytest.approx(20.0 * np.sqrt((b - a) / (T - 6)), rel=0.1)
