"""Family 2 (penetration, floating, floor): exact depths and gaps on a sphere."""

from __future__ import annotations

import numpy as np
import pytest
from _checks_models import G, biped, free_qpos, single_geom

import act_phys
from act_phys.checks import ground
from act_phys.checks.base import CheckContext, CheckOptions
from act_phys.checks.ground import airborne_frames, parabola_fit

R = 0.1


def _sphere_ctx(z, fps=30.0, floor=0.0):
    m = single_geom(G.mjGEOM_SPHERE, [R])
    z = np.asarray(z, dtype=np.float64)
    q = free_qpos(np.c_[np.zeros_like(z), np.zeros_like(z), z])
    return CheckContext(m, q, fps, floor_height=floor)


def test_penetration_depths_exact():
    depth = np.array([0.0, 0.005, 0.02, 0.05, 0.0])
    r = ground.run(_sphere_ctx(R - depth))
    np.testing.assert_allclose(r.series["penetration"], depth, atol=1e-12)
    assert r.summary["penetration_max_mm"] == pytest.approx(50.0, abs=1e-9)
    assert r.summary["penetration_mean_mm"] == pytest.approx(15.0, abs=1e-9)
    # tolerance 1 % of the 1 m scale = 10 mm: two frames (20, 50 mm) of five
    assert r.summary["penetration_frames_pct"] == pytest.approx(40.0)
    assert r.details["worst_bodies"][0]["body"] == "body"
    assert r.details["worst_bodies"][0]["max_mm"] == pytest.approx(50.0, abs=1e-9)


def test_hovering_floats_by_the_gap():
    gap = 0.2
    r = ground.run(_sphere_ctx(np.full(20, R + gap)))  # constant height: a = 0, not -g
    np.testing.assert_allclose(r.series["floating"], gap, atol=1e-12)
    assert r.summary["floating_mm"] == pytest.approx(200.0, abs=1e-9)
    assert r.summary["floating_frames_pct"] == 100.0
    assert r.summary["airborne_frames_pct"] == 0.0
    assert r.summary["penetration_max_mm"] == 0.0


def test_ballistic_flight_is_airborne_not_floating():
    fps, g = 60.0, 9.81
    t = np.arange(31) / fps
    z = R + 0.01 + 2.5 * t - 0.5 * g * t**2  # a jump from 1 cm above the floor
    r = ground.run(_sphere_ctx(z, fps))
    flying = r.series["lowest_height"] > 0.03
    assert flying.sum() > 20
    assert r.summary["floating_mm"] == pytest.approx(0.0, abs=1e-9)
    assert r.series["airborne"][flying].all()
    # the same heights with a non-ballistic profile (too slow a fall) do float
    r2 = ground.run(_sphere_ctx(R + 0.01 + 0.5 * (z - R - 0.01), fps))
    assert r2.summary["floating_frames_pct"] > 0


def test_contact_band_is_not_floating():
    r = ground.run(_sphere_ctx(np.full(5, R + 0.02)))  # 2 cm < 3 cm contact height
    assert r.summary["floating_mm"] == 0.0
    assert r.series["supported"].all()


def test_floor_given_shifts_everything():
    r = ground.run(_sphere_ctx(np.full(4, 0.5 + R - 0.01), floor=0.5))
    assert r.summary["penetration_max_mm"] == pytest.approx(10.0, abs=1e-9)
    assert r.details["floor_m"] == 0.5


def test_estimate_floor_robust_to_penetration_and_flight():
    T = 100
    h = np.full((T, 2), 0.3)  # two feet resting at z = 0.3
    h[:10, 0] = 0.25  # 10 % of the frames: a foot 5 cm through the floor
    h[60:90] = 0.6  # 30 % airborne
    h[40:50, 1] = 0.45  # the other foot in swing
    assert ground.estimate_floor(h, 0.02) == pytest.approx(0.3)


def test_check_floor_auto_on_raised_world():
    m = biped()
    T = 12
    q = np.tile(m.qpos0, (T, 1))
    q[:, 2] += 0.4  # the whole motion lives 40 cm up
    rep0 = act_phys.check(m, q, 30.0)
    assert rep0.floor == {"height_m": 0.0, "mode": "default"}
    assert rep0["floating_mm"] == pytest.approx(400.0, abs=1e-6)
    rep = act_phys.check(m, q, 30.0, floor="auto")
    assert rep.floor["mode"] == "auto"
    assert rep.floor["height_m"] == pytest.approx(0.4, abs=1e-12)
    assert rep["floating_mm"] == pytest.approx(0.0, abs=1e-9)
    assert rep["penetration_max_mm"] == pytest.approx(0.0, abs=1e-9)
    rep2 = act_phys.check(m, q, 30.0, floor=0.41)
    assert rep2.floor["mode"] == "given"
    assert rep2["penetration_max_mm"] == pytest.approx(10.0, abs=1e-9)


def test_penetration_tolerance_absolute_override():
    ctx = _sphere_ctx(R - np.array([0.004, 0.006]))
    r = ground.run(ctx, options=CheckOptions(penetration_tolerance=0.005))
    assert r.summary["penetration_frames_pct"] == 50.0
    assert r.thresholds["penetration_tolerance_m"] == 0.005


def test_parabola_fit_exact_and_noise_gain():
    fps = 50.0
    t = np.arange(20) / fps
    a, rms, gain = parabola_fit(1.0 + 0.3 * t - 0.5 * 9.81 * t**2, fps)
    assert a == pytest.approx(-9.81, rel=1e-10) and rms < 1e-12
    # the gain is the standard error of a per metre of noise: check it by Monte Carlo
    rng = np.random.default_rng(0)
    est = [parabola_fit(rng.normal(0, 0.001, 20), fps)[0] for _ in range(4000)]
    assert np.std(est) == pytest.approx(0.001 * gain, rel=0.05)


def _air(z, unsupported, fps, **kw):
    kw = {"tolerance": 0.3, "residual": 0.01, "noise": 0.001, "window": 0.3, **kw}
    return airborne_frames(np.asarray(z, float), np.asarray(unsupported, bool), fps, 9.81, **kw)


def test_flight_then_hover_keeps_the_ballistic_frames():
    # 0.4 s of free fall that runs straight into 0.6 s hanging still, never supported
    fps = 100.0
    t = np.arange(40) / fps
    fall = 1.0 + 2.0 * t - 0.5 * 9.81 * t**2
    z = np.r_[fall, np.full(60, fall[-1])]
    air, acc = _air(z, np.ones(100), fps)
    # decided by 0.3 s windows: only frames whose window straddles the kink are lost
    assert air[:25].all() and not air[55:].any()
    np.testing.assert_allclose(acc[:10], -9.81, atol=1e-9)
    np.testing.assert_allclose(acc[-10:], 0.0, atol=1e-9)


def test_short_runs_need_stronger_evidence():
    fps = 120.0
    z = np.full(30, 1.0)
    uns = np.zeros(30, bool)
    uns[10:13] = True  # 3 frames hanging still: a = 0 but 25 ms cannot fix a
    air, _ = _air(z, uns, fps)
    assert air[10:13].all()
    # the same at 10 fps (0.3 s): clearly not falling
    air10, acc10 = _air(z, uns, 10.0)
    assert not air10.any() and acc10[10] == pytest.approx(0.0, abs=1e-9)
    # one frame in the air: fitted with its two neighbours
    uns1 = np.zeros(30, bool)
    uns1[5] = True
    air1, acc1 = _air(z, uns1, 10.0)
    assert not air1[5] and acc1[5] == pytest.approx(0.0, abs=1e-9)
    assert np.isnan(acc1[uns1 == 0]).all()


def test_non_parabolic_run_is_not_ballistic():
    # mean acceleration -g but a 3 cm wobble on top: the residual test refuses it
    fps = 60.0
    t = np.arange(40) / fps
    z = 1.0 + 2.0 * t - 0.5 * 9.81 * t**2 + 0.03 * np.sin(2 * np.pi * 4 * t)
    air, _ = _air(z, np.ones(40), fps, window=10.0)
    assert not air.any()
    air2, _ = _air(z, np.ones(40), fps, window=10.0, residual=0.05)
    assert air2.all()


def test_float_ramp_is_not_a_jump_ascent():
    # a root lifted 10 cm over a 0.1 s sin² ramp and held: at 30, 60 and 120 fps the
    # ramp and the plateau float, although the rise decelerates like a jump's ascent
    from act_phys.corrupt import envelope

    for fps in (30.0, 60.0, 120.0):
        r = round(0.1 * fps)
        z = 1.0 + 0.1 * envelope(int(3 * fps), int(fps), int(2 * fps), r)
        uns = np.zeros(z.size, bool)
        uns[int(fps) + 1 : int(2 * fps) - 1] = True
        air, _ = _air(z, uns, fps)
        assert not air.any(), fps
