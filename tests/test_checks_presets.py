"""Presets gmd and physdiff: hand-computed values on synthetic joint trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from _checks_models import G, free_qpos, single_geom
from scipy.ndimage import uniform_filter1d

import act_phys
from act_phys.checks.presets import gmd_skating_ratio, physdiff_metrics, resample_qpos
from act_phys.errors import InputError
from act_phys.rotations import axis_angle_to_quat, quat_angle, quat_conj, quat_mul


def _gmd_feet():
    """Two feet over 8 frames at 20 fps (x forward, z up), worked by hand below."""
    T = 8
    feet = np.zeros((T, 2, 3))
    feet[:, 0, 0] = [0, 0, 0.045, 0.09, 0.135, 0.18, 0.18, 0.18]  # 0.9 m/s for 4 pairs
    feet[:, 0, 2] = [0.02, 0.02, 0.02, 0.06, 0.02, 0.02, 0.02, 0.02]  # lifted at frame 3
    feet[:, 1, 0] = [0, 0, 0, 0, 0, 0, 1, 2]  # fast, but lifted at frame 6
    feet[:, 1, 2] = [0.02, 0.02, 0.02, 0.02, 0.02, 0.02, 0.10, 0.02]
    return feet


def test_gmd_ratio_hand_computed():
    ratio, skate_vel = gmd_skating_ratio(_gmd_feet())
    # foot 0: v = [0, .9, .9, .9, .9, 0, 0]; 5-frame zero-padded mean
    #   = [.36, .54, .72, .72, .54, .36, .18]; contact pairs: all but 2 and 3 (frame 3
    #   is 6 cm up); skating = contact & v > .5 & mean > .5 -> pairs 1 and 4.
    # foot 1: its only moving pairs (5, 6) touch frame 6, 10 cm up -> never skates.
    assert ratio == pytest.approx(2 / 7)
    np.testing.assert_allclose(skate_vel[:, 0], [0.36, 0.54, 0, 0, 0.54, 0.36, 0.18], atol=1e-12)
    assert skate_vel[5, 1] == 0.0 and skate_vel[6, 1] == 0.0


def test_gmd_matches_literal_scipy_formulation():
    rng = np.random.default_rng(4)
    feet = np.cumsum(rng.normal(0, 0.03, (60, 2, 3)), axis=0)
    feet[..., 2] = np.abs(rng.normal(0.04, 0.02, (60, 2)))
    ratio, vel_out = gmd_skating_ratio(feet)
    vel = np.linalg.norm(feet[1:, :, :2] - feet[:-1, :, :2], axis=2) * 20
    avg = uniform_filter1d(vel, axis=0, size=5, mode="constant", origin=0)
    h = feet[:, :, 2]
    c = (h[:-1] < 0.05) & (h[1:] < 0.05)
    assert ratio == pytest.approx(np.mean((c & (vel > 0.5) & (avg > 0.5)).any(axis=1)))
    np.testing.assert_allclose(vel_out, c * avg, atol=1e-12)
    assert 0.0 < ratio < 1.0


def test_physdiff_hand_computed():
    p = np.zeros((3, 2, 3))
    p[:, 1, 2] = 0.5  # a second point, always high
    p[:, 0] = [[0, 0, -0.015], [0.01, 0, 0.004], [0.03, 0, 0.045]]
    out = physdiff_metrics(p)
    # penetrate: frame 0, 15 mm below minus 5 mm tolerance -> 10 mm; mean 10/3
    # float: frame 2, 45 mm up minus 5 mm -> 40 mm; mean 40/3
    # skate: pair 0 within 5 mm at both ends -> 10 mm; pair 1 ends 45 mm up -> 0; mean 5
    assert out["physdiff_penetrate_mm"] == pytest.approx(10 / 3)
    assert out["physdiff_float_mm"] == pytest.approx(40 / 3)
    assert out["physdiff_skate_mm"] == pytest.approx(5.0)
    assert out["physdiff_phys_err_mm"] == pytest.approx(10 / 3 + 40 / 3 + 5)


def test_preset_bad_inputs():
    with pytest.raises(InputError, match="shape"):
        gmd_skating_ratio(np.zeros((5, 3)))
    with pytest.raises(InputError, match="odd"):
        gmd_skating_ratio(np.zeros((5, 1, 3)), window=4)
    m = single_geom(G.mjGEOM_SPHERE, [0.1])
    with pytest.raises(InputError, match="unknown preset 'mdm'"):
        act_phys.check(m, free_qpos([[0, 0, 1]]), 30.0, preset="mdm")


def _sliding_sphere(r, z, step, T):
    x = step * np.arange(T)
    return free_qpos(np.c_[x, np.zeros(T), np.full(T, z)])


def test_physdiff_preset_on_model_and_resampling():
    m = single_geom(G.mjGEOM_SPHERE, [0.1])
    q = _sliding_sphere(0.1, 0.1 - 0.015, 0.01, 21)  # 15 mm deep, 1 cm per frame
    rep = act_phys.check(m, q, 20.0, preset="physdiff")
    assert rep.preset == "physdiff"
    assert rep["physdiff_penetrate_mm"] == pytest.approx(10.0, abs=1e-9)
    assert rep["physdiff_float_mm"] == 0.0
    assert rep["physdiff_skate_mm"] == pytest.approx(10.0, abs=1e-9)
    assert rep["physdiff_phys_err_mm"] == pytest.approx(20.0, abs=1e-9)
    # the same motion at 40 fps is evaluated at 20 fps: 2 cm per evaluated frame
    q40 = _sliding_sphere(0.1, 0.1 - 0.015, 0.005, 41)
    rep40 = act_phys.check(m, q40, 40.0, preset="physdiff")
    assert rep40["physdiff_skate_mm"] == pytest.approx(10.0, abs=1e-9)
    assert rep40.families["physdiff"].details["fps"] == 20.0
    # the act-phys metrics are still there under their own names
    assert rep40["penetration_max_mm"] == pytest.approx(15.0, abs=1e-9)


def test_gmd_preset_on_model():
    m = single_geom(G.mjGEOM_SPHERE, [0.02])
    q = _sliding_sphere(0.02, 0.02, 0.7 / 20, 11)  # centre 2 cm up, 0.7 m/s
    rep = act_phys.check(m, q, 20.0, preset="gmd")
    # 10 pairs at 0.7 m/s; the zero-padded 5-frame mean is 0.42 at both end pairs
    assert rep["gmd_skate_ratio"] == pytest.approx(0.8)
    q_fast = _sliding_sphere(0.02, 0.02, 0.9 / 20, 11)  # end means 0.54 > 0.5
    assert act_phys.check(m, q_fast, 20.0, preset="gmd")["gmd_skate_ratio"] == 1.0


def test_resample_qpos_is_linear_in_position_and_slerp_in_rotation():
    m = single_geom(G.mjGEOM_SPHERE, [0.1])
    fps = 30.0
    t = np.arange(31) / fps  # 1 s
    quats = np.stack([axis_angle_to_quat([0, 0, ti]) for ti in t])
    q = free_qpos(np.c_[t, 2 * t, np.ones_like(t)], quats)
    q20 = resample_qpos(m, q, fps, 20.0)
    t20 = np.arange(21) / 20.0
    assert q20.shape == (21, 7)
    np.testing.assert_allclose(q20[:, 0], t20, atol=1e-12)
    np.testing.assert_allclose(q20[:, 1], 2 * t20, atol=1e-12)
    for k, tk in enumerate(t20):
        err = quat_angle(quat_mul(quat_conj(axis_angle_to_quat([0, 0, tk])), q20[k, 3:]))
        assert err < 1e-9
