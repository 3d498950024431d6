"""retarget.casadi_kinematics: symbolic FK of any MjModel against MuJoCo's own kinematics.

Positions are checked against mj_forward (1e-9 m) at random configurations, the tangent
parametrisation against mj_integratePos, Jacobians against MuJoCo-based central finite
differences and mj_jac, and the compiled library against the SX virtual machine.
"""

from __future__ import annotations

import casadi as ca
import mujoco
import numpy as np
import pytest
from _retarget_models import fox_walk, hand_built, random_qpos, robot
from test_retarget_kinematics import all_points, finite_difference_jacobian, mujoco_reference

from retarget.casadi_kinematics import CasadiKinematics, cache_dir, model_hash, points_hash
from retarget.kinematics import MujocoKinematics, PointSet


@pytest.fixture(scope="module", params=["hand_built", "g1", "go1"])
def case(request):
    m = hand_built() if request.param == "hand_built" else robot(request.param)
    pts = all_points(m)
    return m, pts, CasadiKinematics(m, pts, compile=False), random_qpos(m, 10, seed=7)


def test_positions_match_mujoco(case):
    m, _, ck, q = case
    ref = mujoco_reference(m, q)
    np.testing.assert_allclose(ck.positions(q), ref, atol=1e-9, rtol=0)
    p, _ = ck.jacobians(q)
    np.testing.assert_allclose(p, ref, atol=1e-9, rtol=0)
    np.testing.assert_allclose(ck.positions(q[3]), ref[3], atol=1e-9, rtol=0)
    # The symbolic Function on plain DM arguments agrees too.
    p3 = np.asarray(ck.fk(q[3], np.zeros(m.nv))).reshape(-1, 3)
    np.testing.assert_allclose(p3, ref[3], atol=1e-9, rtol=0)


def test_unnormalised_quaternions_are_normalised_like_mujoco():
    m = hand_built()
    pts = all_points(m)
    ck = CasadiKinematics(m, pts, compile=False)
    q = random_qpos(m, 3, seed=2)
    q[:, 3:7] *= 3.0
    q[:, 7:11] *= 0.2
    np.testing.assert_allclose(ck.positions(q), mujoco_reference(m, q), atol=1e-9, rtol=0)


def test_fk_of_delta_is_mj_integratePos(case):
    m, _, ck, q = case
    rng = np.random.default_rng(3)
    for t, scale in enumerate([1.0, 1e-2, 1e-4, 1e-9]):  # big and Taylor-branch rotations
        delta = rng.normal(size=m.nv) * scale
        qi = q[t].copy()
        mujoco.mj_integratePos(m, qi, delta, 1.0)
        p = np.asarray(ck.fk(q[t], delta)).reshape(-1, 3)
        np.testing.assert_allclose(p, mujoco_reference(m, qi[None])[0], atol=1e-9, rtol=0)


def test_jacobians_match_finite_differences_and_mujoco(case):
    m, pts, ck, q = case
    _, J = ck.jacobians(q[:2])
    assert np.all(np.isfinite(J))
    for t in range(2):
        fd = finite_difference_jacobian(m, pts, q[t])
        np.testing.assert_allclose(J[t], fd, atol=1e-6 * max(1.0, np.abs(fd).max()), rtol=0)
    _, Jm = MujocoKinematics(m, pts).jacobians(q)
    np.testing.assert_allclose(ck.jacobians(q)[1], Jm, atol=1e-10, rtol=0)


def test_fk_jac_away_from_zero_matches_finite_differences():
    m = hand_built()
    pts = all_points(m)
    ck = CasadiKinematics(m, pts, compile=False)
    q = random_qpos(m, 1, seed=9)[0]
    delta = np.random.default_rng(4).normal(size=m.nv) * 0.7
    _, J = ck.fk_jac(q, delta)
    J = np.asarray(ca.densify(J))
    eps = 1e-6
    fd = np.zeros_like(J)
    for i in range(m.nv):
        e = np.zeros(m.nv)
        e[i] = eps
        fd[:, i] = np.asarray(ck.fk(q, delta + e) - ck.fk(q, delta - e)).ravel() / (2 * eps)
    np.testing.assert_allclose(J, fd, atol=1e-6 * np.abs(fd).max(), rtol=0)


def test_symbolic_use_inside_mx_graph():
    m = hand_built()
    pts = PointSet.from_sites(m, ["d_s", "f_s"])
    ck = CasadiKinematics(m, pts, compile=False)
    q = ca.MX.sym("q", m.nq)
    d = ca.MX.sym("d", m.nv)
    cost = ca.sumsqr(ck.symbolic(q, d))
    g = ca.Function("g", [q, d], [cost, ca.gradient(cost, d)])
    q0 = random_qpos(m, 1, seed=1)[0]
    c, grad = g(q0, np.zeros(m.nv))
    p, J = MujocoKinematics(m, pts).jacobians(q0)
    assert float(c) == pytest.approx(np.sum(p**2), abs=1e-12)
    expected = 2 * np.einsum("pk,pkv->v", p, J)
    np.testing.assert_allclose(np.asarray(grad).ravel(), expected, atol=1e-10)


def test_compiled_library_matches_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("ACT_PHYS_CACHE", str(tmp_path))
    assert cache_dir() == tmp_path / "casadi"
    m = hand_built()
    pts = all_points(m)
    q = random_qpos(m, 40, seed=11)
    sx = CasadiKinematics(m, pts, compile=False)
    c1 = CasadiKinematics(m, pts, compile=True, cflags=("-O1",))
    assert c1.compiled and "compile" in c1.setup_seconds
    assert c1.library.parent == tmp_path / "casadi" and c1.library.exists()
    assert c1.library.name.startswith(f"{model_hash(m)}_{points_hash(pts)}_")
    p_sx, J_sx = sx.jacobians(q)
    p_c, J_c = c1.jacobians(q)
    np.testing.assert_allclose(p_c, p_sx, atol=1e-12, rtol=0)
    np.testing.assert_allclose(J_c, J_sx, atol=1e-12, rtol=0)
    np.testing.assert_allclose(c1.positions(q), p_sx, atol=1e-12, rtol=0)
    # A second instance loads the library instead of compiling; auto mode uses it too.
    c2 = CasadiKinematics(m, pts, compile=None, cflags=("-O1",))
    assert c2.compiled and "compile" not in c2.setup_seconds
    np.testing.assert_array_equal(c2.jacobians(q)[1], J_c)
    # Only the cached library and nothing half-written is left behind.
    assert [f.name for f in (tmp_path / "casadi").iterdir()] == [c1.library.name]


def test_hash_tracks_the_model_and_points():
    m = hand_built()
    h = model_hash(m)
    m.body_pos[3, 0] += 1e-9
    assert model_hash(m) != h
    m.body_pos[3, 0] -= 1e-9
    m.qpos0[12] += 0.1  # a hinge's ref changes the FK
    assert model_hash(m) != h
    a = PointSet.from_sites(m, ["a_s"])
    b = PointSet(a.bodies, a.local + 1e-12)
    assert points_hash(a) != points_hash(b)


def test_derivatives_at_zero_are_finite_in_every_ad_mode():
    m = hand_built()
    pts = all_points(m)
    ck = CasadiKinematics(m, pts, compile=False)
    q0 = random_qpos(m, 1, seed=1)[0]
    zero = np.zeros(m.nv)
    _, J_ref = MujocoKinematics(m, pts).jacobians(q0)
    J_ref = J_ref.reshape(-1, m.nv)
    # Numeric evaluation of the general Jacobian at exactly delta = 0 (no folding).
    _, J = ck.fk_jac(q0, zero)
    np.testing.assert_allclose(np.asarray(ca.densify(J)), J_ref, atol=1e-10)
    # Forward and reverse mode through an MX graph.
    q = ca.MX.sym("q", m.nq)
    d = ca.MX.sym("d", m.nv)
    p = ck.symbolic(q, d)
    for mode in ("jacobian", "reverse"):
        if mode == "jacobian":
            expr = ca.jacobian(p, d)
        else:
            expr = ca.jtimes(p, d, ca.DM.ones(p.shape[0]), True)
        val = np.asarray(ca.Function("f", [q, d], [expr])(q0, zero))
        want = J_ref if mode == "jacobian" else J_ref.sum(axis=0)[:, None]
        np.testing.assert_allclose(val, want, atol=1e-10)


def test_mjcf_built_fox_matches_mujoco():
    m, walk = fox_walk()
    assert (
        m.njnt
        == 1
        + (m.jnt_type == mujoco.mjtJoint.mjJNT_BALL).sum()
        + (m.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE).sum()
    )
    pts = all_points(m)
    q = np.concatenate([walk[::6], random_qpos(m, 3, seed=5, scale=0.5)])
    ref = mujoco_reference(m, q)
    ck = CasadiKinematics(m, pts, compile=False)
    mk = MujocoKinematics(m, pts)
    np.testing.assert_allclose(ck.positions(q), ref, atol=1e-9, rtol=0)
    np.testing.assert_allclose(mk.positions(q), ref, atol=1e-9, rtol=0)
    _, Jc = ck.jacobians(q[:2])
    _, Jm = mk.jacobians(q[:2])
    np.testing.assert_allclose(Jc, Jm, atol=1e-10, rtol=0)
    fd = finite_difference_jacobian(m, pts, q[0])
    np.testing.assert_allclose(Jc[0], fd, atol=1e-6 * max(1.0, np.abs(fd).max()), rtol=0)


def test_world_fixed_points_and_single_point_sets():
    m = hand_built()
    pts = PointSet([0, m.body("f").id], [[0.3, 0.2, 0.1], [0.0, 0.0, 0.0]])
    ck = CasadiKinematics(m, pts, compile=False)
    q = random_qpos(m, 3, seed=13)
    p, J = ck.jacobians(q)
    np.testing.assert_array_equal(p[:, 0], [[0.3, 0.2, 0.1]] * 3)
    np.testing.assert_array_equal(J[:, 0], 0.0)
    np.testing.assert_allclose(p, MujocoKinematics(m, pts).positions(q), atol=1e-12)
