"""build_for_motion: a motion is never the reference that excuses its own artifacts."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

import act_phys
import mjcf

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"


@pytest.fixture(scope="module")
def cmu():
    return act_phys.load(DATA / "cmu_01_01.bvh")[1:1200:4]


def test_lone_motion_gets_free_joints_and_no_reference_exclusions(cmu):
    built = mjcf.build_for_motion(cmu)
    info = built.info
    assert info["limits"]["limited_joints"] == 0
    assert info["excluded_pairs"]["reference_overlap"] == 0
    # The same motion as an explicit reference does excuse its own contacts: the
    # CMU capture brushes its legs together and crosses arm and hip.
    ref = mjcf.build(cmu.skeleton, None, (cmu,))
    assert ref.info["excluded_pairs"]["reference_overlap"] > 0
    assert ref.info["limits"]["limited_joints"] > 0
    # So the check on the lone-motion model sees those contacts.
    q = built.joint_map.to_qpos(cmu)
    own = act_phys.check(built.model, q, cmu.fps).summary["self_penetration_max_mm"]
    excused = act_phys.check(ref.model, ref.joint_map.to_qpos(cmu), cmu.fps).summary[
        "self_penetration_max_mm"
    ]
    assert excused == 0.0
    assert own > 1.0


def test_asset_clips_are_the_references():
    asset = act_phys.load_asset(DATA / "snake-animations.glb")
    a = mjcf.build_for_motion(asset.clip("Bite"), asset)
    b = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    assert a.info["excluded_pairs"] == b.info["excluded_pairs"]
    np.testing.assert_array_equal(a.model.jnt_range, b.model.jnt_range)
    assert a.model.nq == b.model.nq
    assert mujoco.mj_name2id(a.model, mujoco.mjtObj.mjOBJ_BODY, "head") >= 0
