"""The checks on the bundled clean clips, on models built with the mjcf defaults.

Measured (and asserted with a margin below):

- fox ``Walk`` (30 frames at 30 fps). The built fox's paws sit 33 mm below the glTF's
  z = 0 at rest, so the clip is scored with ``floor="auto"`` (the estimate lands at
  -33.4 mm, the rest-pose paw height): penetration max 11.7 mm in one frame, mean
  0.54 mm, 3.3 % of frames over the 1 %-of-scale tolerance (10.4 mm). Joint limits are
  inferred from the fox's own clips, so the excess is 0. The clip walks in place, so its
  stance paws slide backwards at the walking speed: foot skating ratio 1.0 is correct.
- fox ``Idle``: penetration 0, skating ratio 0.
- CMU 01_01 (2752 frames at 120 fps), floor z = 0: penetration mean 0.21 mm, 0.7 % of
  frames over the 9.1 mm tolerance — one 19-frame episode (frame 2018) of up to 41 mm,
  where the captured left toe end site itself goes 19 mm below z = 0 and the toe capsule
  adds its 23 mm radius; self-penetration in 1.1 % of frames (the shins brushing during a
  landing, up to 10.6 mm).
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


def test_cmu_near_zero_penetration():
    motion = act_phys.load(DATA / "cmu_01_01.bvh")
    built = mjcf.build(motion.skeleton, None, (motion,))
    rep = _check(built, motion)
    assert rep.frames == 2752 and rep.fps == 120.0
    assert rep["penetration_mean_mm"] < 1.0
    assert rep["penetration_frames_pct"] < 2.0
    assert rep["self_penetration_frames_pct"] < 3.0
    pen = rep.families["ground"].series["penetration"]
    over = np.flatnonzero(pen > rep.families["ground"].thresholds["penetration_tolerance_m"])
    # all of it in one short episode (the captured toe below z = 0), not spread out
    assert over.size == 0 or over.max() - over.min() < 60
