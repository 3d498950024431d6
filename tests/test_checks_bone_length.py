"""Bone-length check on joint positions with known stretched bones."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from act_phys.checks import bone_length
from act_phys.checks.base import CheckContext
from act_phys.errors import InputError

# a small tree: root, spine, head; two arms off the spine; a zero-length hip
PARENTS = np.array([-1, 0, 1, 1, 1, 0])
OFFSETS = np.array(
    [[0, 0, 0], [0, 0, 0.3], [0, 0, 0.2], [0.25, 0, 0], [-0.25, 0, 0], [0, 0, 0]], float
)
NAMES = ["root", "spine", "head", "larm", "rarm", "hip"]


def rigid_positions(T: int, seed: int = 0) -> np.ndarray:
    """Positions of a rigid skeleton under random rotations per frame (lengths exact)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    P = np.zeros((T, len(PARENTS), 3))
    P[:, 0] = rng.normal(size=(T, 3))
    for j in range(1, len(PARENTS)):
        R = Rotation.random(T, random_state=seed + j).as_matrix()
        P[:, j] = P[:, PARENTS[j]] + R @ OFFSETS[j]
    return P


def test_rigid_motion_is_consistent():
    r = bone_length.run_positions(rigid_positions(50), PARENTS, names=NAMES)
    assert r.summary["bone_count"] == 5
    assert r.summary["bone_length_max_mm"] < 1e-9
    assert r.summary["bone_length_max_pct"] < 1e-9
    np.testing.assert_allclose(r.details["reference_length_m"]["spine->larm"], 0.25, rtol=1e-12)


def test_known_stretch_against_median_and_rest():
    T = 41
    P = rigid_positions(T, seed=3)
    # stretch the left arm by 2 cm in frames 10..14 (its child has no children)
    d = P[:, 3] - P[:, 1]
    P[10:15, 3] += 0.02 * d[10:15] / np.linalg.norm(d[10:15], axis=1, keepdims=True)
    r = bone_length.run_positions(P, PARENTS, names=NAMES)
    assert r.summary["bone_length_max_mm"] == pytest.approx(20.0, rel=1e-9)
    assert r.summary["bone_length_max_pct"] == pytest.approx(100 * 0.02 / 0.25, rel=1e-9)
    assert next(iter(r.details["worst_bones"])) == "spine->larm"
    col = r.details["columns"]["deviation_mm"].index("spine->larm")
    np.testing.assert_allclose(r.series["deviation_mm"][10:15, col], 20.0, rtol=1e-9)
    assert np.abs(np.delete(r.series["deviation_mm"], col, axis=1)).max() < 1e-9
    assert np.flatnonzero(r.series["max_deviation_mm"] > 1).tolist() == list(range(10, 15))
    # mean over 5 bones x 41 frames of |dev|: 5 frames of 20 mm
    assert r.summary["bone_length_mean_mm"] == pytest.approx(5 * 20.0 / (5 * T), rel=1e-9)
    # against rest lengths 1 cm shorter for the spine, every frame shows +10 mm there
    rest = np.linalg.norm(OFFSETS, axis=1)
    rest[1] -= 0.01
    r2 = bone_length.run_positions(P, PARENTS, rest_lengths=rest, names=NAMES)
    assert r2.details["reference"] == "rest"
    c = r2.details["columns"]["deviation_mm"].index("root->spine")
    np.testing.assert_allclose(r2.series["deviation_mm"][:, c], 10.0, rtol=1e-9)


def test_zero_length_bone_has_no_percentage():
    P = rigid_positions(10)
    P[5, 5] += [0.0, 0.0, 0.003]  # the coincident hip drifts by 3 mm in one frame
    r = bone_length.run_positions(P, PARENTS, names=NAMES)
    c = r.details["columns"]["deviation_pct"].index("root->hip")
    assert np.isnan(r.series["deviation_pct"][:, c]).all()
    assert r.summary["bone_length_max_mm"] == pytest.approx(3.0, rel=1e-9)
    assert r.summary["bone_length_max_pct"] < 1e-9  # the other bones are exact


def test_via_context_and_bad_input():
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="b")
    b.add_freejoint()
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    m = spec.compile()
    ctx = CheckContext(m, np.tile(m.qpos0, (10, 1)), 30.0)
    r = bone_length.run(ctx, positions=rigid_positions(10), parents=PARENTS)
    assert r.summary["bone_length_max_mm"] < 1e-9
    with pytest.raises(InputError, match="match the motion"):
        bone_length.run(ctx, positions=rigid_positions(9), parents=PARENTS)
    with pytest.raises(InputError, match="parent"):
        bone_length.run_positions(rigid_positions(3), [-1, 0, 7, 1, 1, 0])
    bad = rigid_positions(3)
    bad[1, 2, 0] = np.nan
    with pytest.raises(InputError, match="joint 2 at frame 1"):
        bone_length.run_positions(bad, PARENTS)
