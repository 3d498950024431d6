"""The checks on the bundled clean clips, on models built with the mjcf defaults.

Measured (and asserted with a margin below):

- fox ``Walk`` (30 frames at 30 fps), scored with ``floor="auto"`` (the estimate lands
  at -4.0 mm with the skin-fitted capsules): penetration max 6.8 mm, mean 0.99 mm, no
  frame over the 1 %-of-scale tolerance (10.4 mm). Joint limits are inferred from the
  fox's own clips, so the excess is 0. The clip walks in place, so its stance paws slide
  backwards at the walking speed: foot skating ratio 1.0 is correct.
- fox ``Idle``: penetration 0, skating ratio 0.
- CMU 01_01 (2752 frames at 120 fps), floor z = 0: penetration mean 0.21 mm, 0.7 % of
  frames over the 9.1 mm tolerance — one 19-frame episode (frames 2018-2036) of up to
  41 mm, where the captured left toe end site itself goes 19 mm below z = 0 and the toe
  capsule adds its radius; self-penetration 0 (pairs that touch in the reference motion
  are excluded by mjcf). Its jump flight (frames 432-467) is airborne, not floating.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import act_phys

mjcf = pytest.importorskip("mjcf")

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"


@pytest.fixture(scope="module")
def fox():
    asset = act_phys.load_asset(DATA / "fox-animations.glb")
    built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    return asset, built


def _check(built, motion, **kw):
    return act_phys.check(
        built.model, built.joint_map.to_qpos(motion), motion.fps, joint_map=built.joint_map, **kw
    )


def test_fox_walk_near_zero_penetration(fox):
    asset, built = fox
    rep = _check(built, asset.clip("Walk"), floor="auto")
    assert rep.floor["mode"] == "auto"
    assert -0.05 < rep.floor["height_m"] < 0.0
    assert rep["penetration_mean_mm"] < 2.0
    assert rep["penetration_frames_pct"] <= 10.0
    assert rep["penetration_max_mm"] < 20.0
    assert rep["joint_limit_max_deg"] == pytest.approx(0.0, abs=1e-6)
    assert rep["floating_mm"] < 1.0
    # walking in place: the stance paws slide back at the walking speed
    assert rep["foot_skating_ratio"] > 0.5
    assert rep.model["contact_source"] == "contact sites"


def test_fox_idle_stands_still(fox):
    asset, built = fox
    rep = _check(built, asset.clip("Idle"), floor="auto")
    assert rep["penetration_max_mm"] < 1.0
    assert rep["foot_skating_ratio"] == 0.0
    assert rep["foot_skating_mm"] < 0.5
    assert rep["floating_mm"] == 0.0


@pytest.fixture(scope="module")
def cmu():
    motion = act_phys.load(DATA / "cmu_01_01.bvh")
    return motion, mjcf.build(motion.skeleton, None, (motion,))


def test_cmu_jump_flight_is_airborne_not_floating(cmu):
    """Frames 432-467 of CMU 01_01 are the flight of a forward jump (no foot within the
    contact height). Its per-frame second differences over 1/30 s swing from -14.2 to
    -5.4 m/s² at frames 441-449 (7 of the 9 outside +-0.3 g); the parabola over the
    flight has a = -9.30 m/s² (RMS residual 1.9 mm), so the whole flight is airborne
    and none of it floats."""
    motion, built = cmu
    part = motion.slice(400, 500)
    rep = _check(built, part, floor="auto")
    g = rep.families["ground"]
    flight = np.arange(432, 468) - 400
    assert not g.series["supported"][flight].any()
    assert g.series["airborne"][flight].all()
    assert (g.series["floating"][flight] == 0).all()
    np.testing.assert_allclose(g.series["com_acc_z"][flight], -9.30, atol=0.05)
    # what a per-frame difference saw there (the old test): outside the +-0.3 g window
    from act_phys.checks.base import CheckContext

    z = CheckContext(built.model, built.joint_map.to_qpos(part), part.fps).com[:, 2]
    k = 4  # 1/30 s at 120 fps
    t = np.arange(441, 450) - 400
    a = (z[t + k] - 2 * z[t] + z[t - k]) * (part.fps / k) ** 2
    assert np.sum(np.abs(a + 9.81) > 0.3 * 9.81) >= 6


def test_cmu_near_zero_penetration(cmu):
    motion, built = cmu
    rep = _check(built, motion)
    assert rep.frames == 2752 and rep.fps == 120.0
    assert rep["penetration_mean_mm"] < 1.0
    assert rep["penetration_frames_pct"] < 2.0
    assert rep["self_penetration_frames_pct"] < 3.0
    pen = rep.families["ground"].series["penetration"]
    over = np.flatnonzero(pen > rep.families["ground"].thresholds["penetration_tolerance_m"])
    # all of it in one short episode (the captured toe below z = 0), not spread out
    assert over.size == 0 or over.max() - over.min() < 60
