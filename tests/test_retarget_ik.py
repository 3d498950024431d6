"""retarget.ik: per-frame damped least squares (and mink) IK on body-fixed points.

Known configurations are recovered from their own point positions (< 1e-6 m), joint
limits hold exactly (hinge/slide clipping and ball cones, checked with MuJoCo's
ranges), missing targets and weights behave, and bad input is refused.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _retarget_models import fox_walk, hand_built, random_qpos, robot
from test_retarget_kinematics import all_points

from act_phys.errors import InputError
from act_phys.rotations import quat_angle
from retarget.ik import JointLimitProjector, solve_ik
from retarget.kinematics import MujocoKinematics, PointSet


def trajectory(m, points, T, seed, amplitude=0.5):
    """A smooth known trajectory inside the limits (some joints resting on a bound)."""
    rng = np.random.default_rng(seed)
    k = MujocoKinematics(m, points)
    base = random_qpos(m, 1, seed=seed, scale=0.3)[0]
    path = np.outer(np.sin(np.linspace(0, 3, T)), rng.normal(size=m.nv) * amplitude)
    q = JointLimitProjector(m).project(k.integrate(np.tile(base, (T, 1)), path))
    return q, k.positions(q)


def within_limits(m, q):
    """Largest violation of MuJoCo's own ranges (hinge/slide values, ball angles)."""
    worst = 0.0
    for j in np.flatnonzero(m.jnt_limited):
        a, lo, hi = m.jnt_qposadr[j], *m.jnt_range[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            worst = max(worst, float(np.max(quat_angle(q[:, a : a + 4]) - hi)))
        elif m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
            worst = max(worst, float(np.max(np.maximum(lo - q[:, a], q[:, a] - hi))))
    return worst


@pytest.mark.parametrize("name", ["hand_built", "g1"])
def test_recovers_known_configurations(name):
    m = hand_built() if name == "hand_built" else robot(name)
    pts = PointSet.from_bodies(m, list(range(1, m.nbody))) + all_points(m)
    q_true, targets = trajectory(m, pts, 25, seed=1)
    # Start frame 0 from the rest pose placed at the true root; warm-start the rest.
    init = m.qpos0.copy()
    init[:7] = q_true[0, :7]
    res = solve_ik(m, targets, pts, qpos_init=init, iters=100)
    assert res.qpos.shape == q_true.shape and res.error.shape == (25, len(pts))
    assert np.max(res.error) < 1e-6
    assert res.converged.all()
    assert within_limits(m, res.qpos) <= 0.0
    # The configuration itself comes back (every point of every body pins it down).
    k = MujocoKinematics(m, pts)
    np.testing.assert_allclose(k.difference(q_true, res.qpos), 0.0, atol=1e-6)
    # Independent frames from a noisy initial guess, solved as one batch.
    noise = np.random.default_rng(2).normal(size=(len(q_true), m.nv)) * 0.1
    noisy = k.integrate(q_true, noise)
    res2 = solve_ik(m, targets, pts, qpos_init=noisy, warm_start=False, iters=100)
    assert np.max(res2.error) < 1e-6


def test_limits_hold_exactly_for_unreachable_targets():
    m = hand_built()
    pts = all_points(m)
    k = MujocoKinematics(m, pts)
    q = random_qpos(m, 6, seed=4, scale=2.0)  # far outside the ranges
    targets = k.positions(q)
    res = solve_ik(m, targets, pts, qpos_init=q, iters=60)
    assert within_limits(m, res.qpos) <= 1e-12
    # The ball cone is reached, not just respected: the joint sits on it somewhere.
    a = m.jnt_qposadr[m.joint("d_ball").id]
    assert np.max(quat_angle(res.qpos[:, a : a + 4])) == pytest.approx(0.8, abs=1e-9)
    # Errors are reported per frame and point instead of raising.
    assert np.all(np.isfinite(res.error)) and np.max(res.error) > 1e-3
    shown = solve_ik(m, targets, pts, qpos_init=q, iters=60, progress=True)
    np.testing.assert_array_equal(shown.qpos, res.qpos)  # the progress bar changes nothing
    free = solve_ik(m, targets, pts, qpos_init=q, iters=60, joint_limits=False)
    assert np.max(free.error) < 1e-6  # the same targets without limits are reachable


def test_projector_matches_mujoco_ranges():
    m = hand_built()
    proj = JointLimitProjector(m)
    q = random_qpos(m, 50, seed=8, scale=3.0)
    qp = proj.project(q)
    assert within_limits(m, qp) <= 1e-12
    np.testing.assert_allclose(proj.violation(qp), 0.0, atol=1e-12)
    assert proj.violation(q).max() > 0.5
    inside = proj.project(qp)
    np.testing.assert_allclose(inside, qp, atol=1e-15)  # idempotent
    # Free and unlimited joints are untouched.
    np.testing.assert_array_equal(qp[:, :11], q[:, :11])


def test_missing_targets_and_weights():
    m = hand_built()
    pts = all_points(m)
    q_true, targets = trajectory(m, pts, 4, seed=6, amplitude=0.2)
    targets = targets.copy()
    targets[1, 2] = np.nan
    noisy = MujocoKinematics(m, pts).integrate(q_true, np.full(m.nv, 0.05))
    res = solve_ik(m, targets, pts, qpos_init=noisy, iters=100)
    assert np.isnan(res.error[1, 2]) and np.nanmax(res.error) < 1e-6
    # A zero weight lets a wrong target go; the others still fit.
    bad = targets.copy()
    bad[:, 0, 0] += 0.3
    w = np.ones(len(pts))
    w[0] = 0.0
    res_w = solve_ik(m, bad, pts, qpos_init=noisy, weights=w, iters=100)
    assert np.nanmax(res_w.error[:, 1:]) < 1e-6
    assert np.allclose(res_w.error[:, 0], 0.3, atol=1e-6)


def test_posture_resolves_redundancy():
    m = hand_built()
    tip = PointSet.from_sites(m, ["f_s"])  # one point, three dofs in its chain
    k = MujocoKinematics(m, tip)
    q0 = m.qpos0.copy()
    target = k.positions(q0)[None] + [0.0, 0.0, 0.02]
    res = solve_ik(m, target, tip, qpos_init=q0, posture_weight=1e-6, iters=200)
    assert res.error.max() < 1e-4
    # Of all solutions, the one near the reference moves the joints least.
    moved = np.abs(k.difference(q0, res.qpos[0])).max()
    assert moved < 0.5


def test_rejects_bad_input():
    m = hand_built()
    pts = all_points(m)
    with pytest.raises(InputError, match=r"targets must be \(T, 22, 3\)"):
        solve_ik(m, np.zeros((3, 5, 3)), pts)
    with pytest.raises(InputError, match="weights"):
        solve_ik(m, np.zeros((3, 22, 3)), pts, weights=np.ones(3))
    with pytest.raises(InputError, match="qpos_init"):
        solve_ik(m, np.zeros((3, 22, 3)), pts, qpos_init=np.zeros(5))
    with pytest.raises(InputError, match="backend"):
        solve_ik(m, np.zeros((3, 22, 3)), pts, backend="nope")


def test_mink_backend_agrees():
    pytest.importorskip("mink")
    m = hand_built()
    pts = all_points(m)
    q_true, targets = trajectory(m, pts, 5, seed=3, amplitude=0.3)
    init = m.qpos0.copy()
    init[:7] = q_true[0, :7]
    res = solve_ik(m, targets, pts, qpos_init=init, backend="mink", iters=200, damping=1e-9)
    assert res.backend == "mink"
    assert np.max(res.error) < 1e-6
    assert within_limits(m, res.qpos) <= 1e-12


def test_recovers_the_fox_walk():
    m, walk = fox_walk()
    pts = PointSet.from_bodies(m, list(range(1, m.nbody)))
    q_true = walk[:6]
    targets = MujocoKinematics(m, pts).positions(q_true)
    init = m.qpos0.copy()
    init[:7] = q_true[0, :7]
    res = solve_ik(m, targets, pts, qpos_init=init, iters=100)
    assert np.max(res.error) < 1e-6
    assert within_limits(m, res.qpos) <= 0.0
