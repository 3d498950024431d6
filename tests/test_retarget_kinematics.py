"""retarget.kinematics: PointSet, tangent-space integrate/difference and MujocoKinematics.

References are MuJoCo's own: data.xpos / site_xpos / geom_xpos after mj_forward,
mj_integratePos, mj_differentiatePos, mj_jac, and central finite differences taken with
mj_integratePos.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _retarget_models import hand_built, random_qpos, robot

from act_phys.errors import InputError, MappingError
from retarget.kinematics import MujocoKinematics, PointSet

CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE


def all_points(m: mujoco.MjModel) -> PointSet:
    """Every site, every body origin and both ends of every capsule."""
    sites = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite)]
    caps = [g for g in range(m.ngeom) if m.geom_type[g] == CAPSULE]
    return (
        PointSet.from_sites(m, sites)
        + PointSet.from_bodies(m, list(range(m.nbody)))
        + PointSet.from_geoms_capsule_ends(m, caps)
    )


@pytest.fixture(scope="module", params=["hand_built", "g1", "go1"])
def case(request):
    m = hand_built() if request.param == "hand_built" else robot(request.param)
    return m, all_points(m), random_qpos(m, 12, seed=3)


def mujoco_reference(m, q):
    """Sites, body origins and capsule ends from mj_forward, in all_points' order."""
    d = mujoco.MjData(m)
    caps = [g for g in range(m.ngeom) if m.geom_type[g] == CAPSULE]
    out = []
    for qt in q:
        d.qpos[:] = qt
        mujoco.mj_forward(m, d)
        ends = []
        for g in caps:
            half = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1]
            ends += [d.geom_xpos[g] - half, d.geom_xpos[g] + half]
        out.append(np.concatenate([d.site_xpos, d.xpos, np.reshape(ends, (-1, 3))]))
    return np.asarray(out)


# --------------------------------------------------------------------------- PointSet


def test_pointset_constructors_and_concatenation():
    m = hand_built()
    s = PointSet.from_sites(m, ["a_s", "d_s"])
    assert s.names == ("a_s", "d_s")
    assert s.bodies.tolist() == [m.body("a").id, m.body("d").id]
    np.testing.assert_array_equal(s.local, m.site_pos[[m.site("a_s").id, m.site("d_s").id]])
    b = PointSet.from_bodies(m, ["root", 5])
    np.testing.assert_array_equal(b.local, 0.0)
    c = PointSet.from_geoms_capsule_ends(m, ["a_g"])
    # a_g was given by fromto (0,0,0)-(0.02,0.01,-0.3): its ends are those points
    # (MuJoCo points the capsule's +z from 'to' to 'from').
    np.testing.assert_allclose(c.local, [[0.02, 0.01, -0.3], [0, 0, 0]], atol=1e-12)
    assert c.names == ("a_g:a", "a_g:b")
    both = s + b + c
    assert len(both) == 6 and both.names[2:4] == ("root", "d")
    np.testing.assert_array_equal(PointSet.concatenate([s, b]).bodies, both.bodies[:4])
    p = PointSet.from_body_points(m, ["b"], [[0.1, 0.2, 0.3]], names=["x"])
    assert p.names == ("x",) and p.local.tolist() == [[0.1, 0.2, 0.3]]
    assert len(PointSet.concatenate([])) == 0
    sub = both.select([4, 0])
    assert sub.names == (both.names[4], "a_s")
    np.testing.assert_array_equal(sub.local, both.local[[4, 0]])
    with pytest.raises(InputError, match="indices"):
        both.select([6])
    assert len({s, b}) == 2  # hashable
    with pytest.raises(ValueError):
        s.local[0, 0] = 1.0  # frozen arrays


def test_pointset_rejects_bad_input():
    m = hand_built()
    with pytest.raises(MappingError, match=r"Site 'nope' does not exist.*'a_s'"):
        PointSet.from_sites(m, ["nope"])
    with pytest.raises(MappingError, match=r"Body 'nope'.*'root'"):
        PointSet.from_bodies(m, ["nope"])
    with pytest.raises(MappingError, match="out of range"):
        PointSet.from_bodies(m, [99])
    with pytest.raises(InputError, match="expected a capsule"):
        PointSet.from_geoms_capsule_ends(m, ["b_g"])
    with pytest.raises(InputError, match=r"\(2, 3\)"):
        PointSet([1, 2], np.zeros((3, 3)))
    with pytest.raises(InputError, match="finite"):
        PointSet([1], [[np.nan, 0, 0]])
    with pytest.raises(InputError, match=">= 0"):
        PointSet([-1], [[0, 0, 0]])
    with pytest.raises(InputError, match="names"):
        PointSet([1], [[0, 0, 0]], names=("a", "b"))
    with pytest.raises(InputError, match="nbody"):
        MujocoKinematics(m, PointSet([m.nbody], [[0, 0, 0]]))


# --------------------------------------------------------------------------- integrate


@pytest.mark.parametrize("frames", [3, 40])  # MuJoCo per frame / vectorised numpy
def test_integrate_and_difference_match_mujoco(case, frames):
    m, points, q = case
    q = random_qpos(m, frames, seed=frames)
    k = MujocoKinematics(m, points)
    rng = np.random.default_rng(1)
    delta = rng.normal(size=(len(q), m.nv)) * 1.3
    q_int = k.integrate(q, delta)
    back = k.difference(q, q_int)
    for t in range(len(q)):
        ref = q[t].copy()
        mujoco.mj_integratePos(m, ref, delta[t], 1.0)
        np.testing.assert_allclose(q_int[t], ref, atol=1e-12)
        v = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, v, 1.0, q[t], q_int[t])
        np.testing.assert_allclose(back[t], v, atol=1e-10)
    # Round trip: difference inverts integrate, as configurations (quat sign aside).
    np.testing.assert_allclose(k.positions(k.integrate(q, back)), k.positions(q_int), atol=1e-12)
    # One delta broadcast over frames, and single frames in, single frames out.
    one = k.integrate(q, delta[0])
    np.testing.assert_allclose(one[2], k.integrate(q[2], delta[0]), atol=0)
    assert k.difference(q[0], q_int[0]).shape == (m.nv,)


def test_integrate_normalises_quaternions_like_mujoco():
    m = hand_built()
    k = MujocoKinematics(m, PointSet.from_bodies(m, ["d"]))
    q = random_qpos(m, 20, seed=5)  # enough frames for the vectorised path
    q[:, 3:7] *= 2.5  # free joint's quaternion, not unit
    q[:, 7:11] *= 0.3  # a_ball
    delta = np.random.default_rng(2).normal(size=(20, m.nv))
    out = k.integrate(q, delta)
    assert len(q) >= k.VECTORISE_FROM
    for t in range(20):
        ref = q[t].copy()
        mujoco.mj_integratePos(m, ref, delta[t], 1.0)
        np.testing.assert_allclose(out[t], ref, atol=1e-12)


def test_difference_takes_the_short_way():
    m = hand_built()
    k = MujocoKinematics(m, PointSet.from_bodies(m, ["a"]))
    q = random_qpos(m, 20, seed=1)
    q2 = q.copy()
    q2[:, 7:11] *= -1.0  # same rotation, other sign
    np.testing.assert_allclose(k.difference(q, q2), 0.0, atol=1e-12)
    np.testing.assert_allclose(k.difference(q[0], q2[0]), 0.0, atol=1e-12)


def test_integrate_rejects_bad_shapes():
    m = hand_built()
    k = MujocoKinematics(m, PointSet.from_bodies(m, ["a"]))
    q = random_qpos(m, 3)
    with pytest.raises(InputError, match=r"\(T, 20\)"):
        k.integrate(q, np.zeros((3, 19)))
    with pytest.raises(InputError, match="3 frames but delta has 2"):
        k.integrate(q, np.zeros((2, 20)))
    bad = q.copy()
    bad[1, 0] = np.inf
    with pytest.raises(InputError, match=r"frames \[1\]"):
        k.positions(bad)


# --------------------------------------------------------------------------- positions


def test_positions_match_mujoco(case):
    m, points, q = case
    k = MujocoKinematics(m, points)
    ref = mujoco_reference(m, q)
    np.testing.assert_allclose(k.positions(q), ref, atol=1e-9, rtol=0)
    p, _ = k.jacobians(q)
    np.testing.assert_allclose(p, ref, atol=1e-9, rtol=0)
    np.testing.assert_allclose(k.positions(q[4]), ref[4], atol=1e-9, rtol=0)


def test_threads_give_identical_results():
    m = robot("g1")
    pts = all_points(m)
    q = random_qpos(m, 300, seed=4)
    p1, J1 = MujocoKinematics(m, pts, threads=1).jacobians(q)
    k2 = MujocoKinematics(m, pts, threads=2)
    p2, J2 = k2.jacobians(q)
    k2.close()
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(J1, J2)


# --------------------------------------------------------------------------- Jacobians


def finite_difference_jacobian(m, points, q, eps=1e-6):
    """Central differences of MuJoCo positions along each tangent direction."""
    k = MujocoKinematics(m, points)
    J = np.zeros((len(points), 3, m.nv))
    for i in range(m.nv):
        e = np.zeros(m.nv)
        e[i] = eps
        qp, qm = q.copy(), q.copy()
        mujoco.mj_integratePos(m, qp, e, 1.0)
        mujoco.mj_integratePos(m, qm, e, -1.0)
        J[:, :, i] = (k.positions(qp) - k.positions(qm)) / (2 * eps)
    return J


def test_jacobians_match_finite_differences_and_mj_jac(case):
    m, points, q = case
    k = MujocoKinematics(m, points)
    p, J = k.jacobians(q[:3])
    assert J.shape == (3, len(points), 3, m.nv)
    d = mujoco.MjData(m)
    for t in range(3):
        fd = finite_difference_jacobian(m, points, q[t])
        scale = max(1.0, np.abs(fd).max())
        np.testing.assert_allclose(J[t], fd, atol=1e-6 * scale, rtol=0)
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for i in range(len(points)):
            jp = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jp, None, p[t, i], int(points.bodies[i]))
            np.testing.assert_allclose(J[t, i], jp, atol=1e-12)
    _, J1 = k.jacobians(q[1])
    np.testing.assert_array_equal(J1, J[1])


def test_world_points_have_zero_jacobian():
    m = hand_built()
    k = MujocoKinematics(m, PointSet([0], [[0.3, 0.2, 0.1]]))
    p, J = k.jacobians(random_qpos(m, 2))
    np.testing.assert_array_equal(p, [[[0.3, 0.2, 0.1]]] * 2)
    np.testing.assert_array_equal(J, 0.0)


def test_body_frames_pin_orientation():
    m = hand_built()
    frames = PointSet.from_body_frames(m, ["b", "d"], length=0.2)
    assert frames.names == ("b:o", "b:x", "b:y", "d:o", "d:x", "d:y")
    q = random_qpos(m, 3, seed=12)
    p = MujocoKinematics(m, frames).positions(q)
    d = mujoco.MjData(m)
    for t in range(3):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        for k, body in enumerate(["b", "d"]):
            R = d.xmat[m.body(body).id].reshape(3, 3)
            np.testing.assert_allclose(p[t, 3 * k], d.xpos[m.body(body).id], atol=1e-12)
            np.testing.assert_allclose((p[t, 3 * k + 1] - p[t, 3 * k]) / 0.2, R[:, 0], atol=1e-12)
            np.testing.assert_allclose((p[t, 3 * k + 2] - p[t, 3 * k]) / 0.2, R[:, 1], atol=1e-12)
    with pytest.raises(InputError, match="positive"):
        PointSet.from_body_frames(m, ["b"], length=0.0)
