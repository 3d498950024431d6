"""Rotation conversions against scipy and analytic identities."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from act_phys import rotations as rot

quats = arrays(
    np.float64, (4,), elements=st.floats(-1, 1, allow_nan=False, allow_infinity=False)
).filter(lambda q: np.linalg.norm(q) > 0.1)


def _same_rotation(a, b, tol=1e-9):
    a = rot.quat_normalize(a)
    b = rot.quat_normalize(b)
    d = np.abs(np.sum(a * b, axis=-1))
    assert np.all(np.abs(d - 1.0) < tol), d


@given(quats)
def test_matrix_matches_scipy(q):
    m = rot.quat_to_matrix(q)
    ref = Rotation.from_quat(q / np.linalg.norm(q), scalar_first=True).as_matrix()
    np.testing.assert_allclose(m, ref, atol=1e-12)
    _same_rotation(rot.matrix_to_quat(m), q)


@given(quats, quats)
def test_mul_matches_scipy_composition(a, b):
    ra = Rotation.from_quat(a / np.linalg.norm(a), scalar_first=True)
    rb = Rotation.from_quat(b / np.linalg.norm(b), scalar_first=True)
    ref = (ra * rb).as_quat(scalar_first=True)
    _same_rotation(rot.quat_mul(rot.quat_normalize(a), rot.quat_normalize(b)), ref)


@given(quats, arrays(np.float64, (3,), elements=st.floats(-10, 10)))
def test_rotate_matches_matrix(q, v):
    qn = rot.quat_normalize(q)
    np.testing.assert_allclose(rot.quat_rotate(qn, v), rot.quat_to_matrix(qn) @ v, atol=1e-10)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_is_intrinsic_in_listed_order(order):
    rng = np.random.default_rng(0)
    ang = rng.uniform(-1.2, 1.2, size=(20, 3))
    q = rot.euler_to_quat(ang, order)
    # BVH: R = R_axis0(a0) @ R_axis1(a1) @ R_axis2(a2)
    for k in range(20):
        m = np.eye(3)
        for axis, a in zip(order, ang[k], strict=True):
            m = m @ Rotation.from_euler(axis.lower(), a).as_matrix()
        np.testing.assert_allclose(rot.quat_to_matrix(q[k]), m, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_euler(q, order), ang, atol=1e-9)


def test_euler_degrees_and_bad_order():
    q = rot.euler_to_quat([90.0, 0, 0], "ZYX", degrees=True)
    np.testing.assert_allclose(rot.quat_rotate(q, [1.0, 0, 0]), [0, 1.0, 0], atol=1e-12)
    with pytest.raises(ValueError):
        rot.euler_to_quat([0, 0, 0], "XXY")


@given(arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0)))
def test_axis_angle_round_trip(v):
    q = rot.axis_angle_to_quat(v)
    ref = Rotation.from_rotvec(v).as_quat(scalar_first=True)
    _same_rotation(q, ref)
    back = rot.quat_to_axis_angle(q)
    np.testing.assert_allclose(
        Rotation.from_rotvec(back).as_matrix(), Rotation.from_rotvec(v).as_matrix(), atol=1e-9
    )


def test_axis_angle_tiny_rotation_is_exact():
    v = np.array([1e-12, -2e-12, 3e-12])
    np.testing.assert_allclose(rot.quat_to_axis_angle(rot.axis_angle_to_quat(v)), v, rtol=1e-9)


@given(quats)
def test_sixd_round_trip_and_layout(q):
    m = rot.quat_to_matrix(q)
    d = rot.matrix_to_sixd(m)
    np.testing.assert_allclose(d[:3], m[:, 0])
    np.testing.assert_allclose(d[3:], m[:, 1])
    np.testing.assert_allclose(rot.sixd_to_matrix(d), m, atol=1e-10)
    _same_rotation(rot.sixd_to_quat(d), q)


def test_xyzw_round_trip():
    q = np.array([0.5, 0.5, -0.5, 0.5])
    np.testing.assert_array_equal(rot.quat_to_xyzw(q), [0.5, -0.5, 0.5, 0.5])
    np.testing.assert_array_equal(rot.xyzw_to_quat(rot.quat_to_xyzw(q)), q)


def test_slerp_halfway_and_short_path():
    q0 = rot.quat_identity()
    q1 = rot.axis_angle_to_quat([0, 0, np.pi / 2])
    mid = rot.quat_slerp(q0, q1, 0.5)
    _same_rotation(mid, rot.axis_angle_to_quat([0, 0, np.pi / 4]), tol=1e-12)
    # -q1 is the same rotation; slerp must not take the long way.
    _same_rotation(rot.quat_slerp(q0, -q1, 0.5), mid, tol=1e-12)
    np.testing.assert_allclose(rot.quat_angle(rot.quat_slerp(q0, q1, 0.25)), np.pi / 8)
