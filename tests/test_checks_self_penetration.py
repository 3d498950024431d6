"""Family 3 (self-penetration): capsules overlapping by known depths; filtering."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _checks_models import G, biped, two_capsules

from act_phys.checks import self_penetration
from act_phys.checks.base import CheckContext, CheckOptions


def _shifted(model, dx):
    """qpos frames moving body b along x by ``dx`` (T,) from qpos0."""
    q = np.tile(model.qpos0, (len(dx), 1))
    q[:, 7] += dx
    return q


def test_two_capsules_known_depths():
    r = 0.05
    m = two_capsules(gap=0.0, radius=r)  # axes 2r apart: touching at qpos0
    depth = np.array([0.0, 0.0005, 0.002, 0.01, 0.03, -0.01])  # last: 1 cm apart
    ctx = CheckContext(m, _shifted(m, -depth), 30.0)
    res = self_penetration.run(ctx)
    expect = np.maximum(depth, 0.0)
    np.testing.assert_allclose(res.series["depth"], expect, atol=1e-6)
    assert res.summary["self_penetration_max_mm"] == pytest.approx(30.0, abs=1e-3)
    # tolerance 1 mm: 2, 10 and 30 mm count -> 3 of 6 frames
    assert res.summary["self_penetration_frames_pct"] == pytest.approx(50.0)
    assert res.details["pairs"] == [["a", "b"]]
    pair = res.series["pair"]
    assert pair[0] == -1 and pair[-1] == -1 and (pair[1:5] == 0).all()
    assert res.details["worst_pairs"][0]["max_mm"] == pytest.approx(30.0, abs=1e-3)
    res2 = self_penetration.run(ctx, options=CheckOptions(self_penetration_tolerance=0.005))
    assert res2.summary["self_penetration_frames_pct"] == pytest.approx(100 * 2 / 6)


def test_floor_contacts_are_excluded():
    m = two_capsules(gap=0.05)
    q = np.tile(m.qpos0, (3, 1))
    q[:, 2] = q[:, 9] = 0.1  # both capsules 15 cm into the floor (half-length 0.2 + r)
    res = self_penetration.run(CheckContext(m, q, 30.0))
    assert res.summary["self_penetration_max_mm"] == 0.0
    assert res.details["pairs"] == []


def test_parent_child_and_excluded_pairs_do_not_count():
    m = biped()
    q = np.tile(m.qpos0, (4, 1))
    res = self_penetration.run(CheckContext(m, q, 30.0))
    # thigh/shin/foot capsules overlap their parents at every joint: filtered by MuJoCo
    assert res.summary["self_penetration_max_mm"] == 0.0
    spec = mujoco.MjSpec()
    for name, x in (("a", 0.0), ("b", 0.05)):
        b = spec.worldbody.add_body(name=name, pos=[x, 0, 1])
        b.add_freejoint()
        b.add_geom(type=G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    spec.add_exclude(bodyname1="a", bodyname2="b")
    mx = spec.compile()
    res = self_penetration.run(CheckContext(mx, np.tile(mx.qpos0, (2, 1)), 30.0))
    assert res.summary["self_penetration_max_mm"] == 0.0


def test_margin_does_not_report_near_misses():
    m = two_capsules(gap=0.004)
    m.geom_margin[:] = 0.01  # the user's model reports contacts within 1 cm
    res = self_penetration.run(CheckContext(m, np.tile(m.qpos0, (2, 1)), 30.0))
    assert res.summary["self_penetration_max_mm"] == 0.0
    assert m.geom_margin[1] == 0.01  # the caller's model is untouched


def test_per_pair_depth_series_follows_a_shallower_pair():
    # three spheres in a row: a-b overlap 20 mm throughout, b-c 5 mm in frames 1-2 only,
    # so b-c is never the frame's deepest pair but its own series still shows it
    spec = mujoco.MjSpec()
    r = 0.05
    for name, x in (("a", 0.0), ("b", 2 * r - 0.02), ("c", 4 * r - 0.02 + 0.01)):
        b = spec.worldbody.add_body(name=name, pos=[x, 0, 1])
        b.add_freejoint()
        b.add_geom(type=G.mjGEOM_SPHERE, size=[r, 0, 0])
    m = spec.compile()
    q = np.tile(m.qpos0, (4, 1))
    q[1:3, 14] -= 0.015  # c moves 15 mm towards b: overlap 5 mm
    res = self_penetration.run(CheckContext(m, q, 30.0))
    assert res.details["pairs"] == [["a", "b"], ["b", "c"]]
    assert res.details["columns"]["pair_depth"] == ["a/b", "b/c"]
    pdp = res.series["pair_depth"]
    assert pdp.shape == (4, 2)
    np.testing.assert_allclose(pdp[:, 0], 0.02, atol=1e-9)
    np.testing.assert_allclose(pdp[:, 1], [0.0, 0.005, 0.005, 0.0], atol=1e-9)
    assert (res.series["pair"] == 0).all()  # the deepest is always a/b
    np.testing.assert_allclose(res.series["depth"], pdp.max(axis=1))
    assert res.series["pairs_over_tolerance"].tolist() == [1, 2, 2, 1]
