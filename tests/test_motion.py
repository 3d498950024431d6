"""Motion validation and forward kinematics against hand-derived cases."""

import numpy as np
import pytest

from act_phys import EndSite, Motion, MotionError, Skeleton
from act_phys.rotations import axis_angle_to_quat, quat_angle, quat_identity, quat_mul


def two_bone():
    # root at origin, joint b 1 m along +x from the root, joint c 0.5 m along +x from b.
    return Skeleton(
        ("a", "b", "c"),
        np.array([-1, 0, 1]),
        np.array([[0, 0, 0], [1.0, 0, 0], [0.5, 0, 0]]),
        end_sites=(EndSite("tip", 2, np.array([0.25, 0, 0])),),
    )


def test_two_bone_fk_hand_derived():
    sk = two_bone()
    a, b = 0.3, -0.7
    q = np.stack(
        [
            axis_angle_to_quat([0, 0, a]),
            axis_angle_to_quat([0, 0, b]),
            quat_identity(),
        ]
    )[None]
    m = Motion(sk, 30.0, np.array([[1.0, 2.0, 3.0]]), q)
    p = m.positions()[0]
    base = np.array([1.0, 2.0, 3.0])
    pb = base + np.array([np.cos(a), np.sin(a), 0])
    pc = pb + 0.5 * np.array([np.cos(a + b), np.sin(a + b), 0])
    tip = pc + 0.25 * np.array([np.cos(a + b), np.sin(a + b), 0])
    np.testing.assert_allclose(p, [base, pb, pc], atol=1e-12)
    np.testing.assert_allclose(m.end_site_positions()[0, 0], tip, atol=1e-12)
    R = m.world_rotations()[0]
    np.testing.assert_allclose(R[2] @ [1, 0, 0], [np.cos(a + b), np.sin(a + b), 0], atol=1e-12)


def test_translations_replace_offsets():
    sk = two_bone()
    q = np.broadcast_to(quat_identity((3,)), (2, 3, 4))
    tr = np.broadcast_to(sk.offsets, (2, 3, 3)).copy()
    tr[1, 1] = [2.0, 0, 0]
    m = Motion(sk, 10.0, np.zeros((2, 3)), q, translations=tr)
    p = m.positions()
    np.testing.assert_allclose(p[0, 2], [1.5, 0, 0])
    np.testing.assert_allclose(p[1, 2], [2.5, 0, 0])


def test_rest_rotations_enter_rest_pose():
    q90 = axis_angle_to_quat([0, 0, np.pi / 2])
    sk = Skeleton(
        ("a", "b", "c"),
        np.array([-1, 0, 1]),
        np.array([[0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]]),
        rest_rotations=np.stack([quat_identity(), q90, quat_identity()]),
    )
    m = Motion.rest(sk)
    np.testing.assert_allclose(m.positions()[0, 2], [1, 1, 0], atol=1e-12)
    np.testing.assert_allclose(sk.rest_positions, m.positions()[0], atol=1e-12)


def test_validation_names_frame_and_joint():
    sk = two_bone()
    q = np.broadcast_to(quat_identity((3,)), (4, 3, 4)).copy()
    root = np.zeros((4, 3))
    root[2, 1] = np.nan
    with pytest.raises(MotionError, match="frame 2"):
        Motion(sk, 30, root, q)
    q[3, 1] = 0
    with pytest.raises(MotionError, match="'b' at frame 3"):
        Motion(sk, 30, np.zeros((4, 3)), q)
    with pytest.raises(MotionError, match="shape"):
        Motion(sk, 30, np.zeros((3, 3)), np.ones((4, 3, 4)))
    with pytest.raises(MotionError, match="fps"):
        Motion(sk, 0, np.zeros((4, 3)), np.ones((4, 3, 4)))


def test_rotations_are_normalised():
    sk = two_bone()
    m = Motion(sk, 30, np.zeros((1, 3)), 2 * np.ones((1, 3, 4)))
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0)


def _spinning(T=31, fps=30.0):
    sk = two_bone()
    t = np.arange(T) / fps
    q = np.broadcast_to(quat_identity((3,)), (T, 3, 4)).copy()
    q[:, 1] = axis_angle_to_quat(np.stack([0 * t, 0 * t, t], axis=1))  # 1 rad/s about z
    root = np.stack([t, 0 * t, 0 * t], axis=1)
    return Motion(sk, fps, root, q, name="spin")


def test_slice_concat_resample_retime():
    m = _spinning()
    assert m.duration == pytest.approx(1.0)
    s = m[::2]
    assert s.fps == pytest.approx(15.0) and s.num_frames == 16
    c = Motion.concatenate([m[:10], m[10:]])
    np.testing.assert_array_equal(c.rotations, m.rotations)
    r = m.resample(60.0)
    assert r.num_frames == 61 and r.fps == 60.0
    # Slerp of a constant-rate rotation is exact; linear root is exact.
    np.testing.assert_allclose(quat_angle(r.rotations[:, 1]), np.arange(61) / 60.0, atol=1e-12)
    np.testing.assert_allclose(r.root_pos[:, 0], np.arange(61) / 60.0, atol=1e-12)
    fast = m.retime(2.0)
    assert fast.num_frames == 16
    np.testing.assert_allclose(quat_angle(fast.rotations[:, 1]), 2 * np.arange(16) / 30.0)
    with pytest.raises(MotionError):
        Motion.concatenate([m, m.replace(fps=60.0)])


def test_fk_composes_rotations_like_quaternions():
    rng = np.random.default_rng(1)
    sk = two_bone()
    q = axis_angle_to_quat(rng.normal(size=(5, 3, 3)))
    m = Motion(sk, 30, rng.normal(size=(5, 3)), q)
    R = m.world_rotations()
    from act_phys.rotations import quat_to_matrix

    ref = quat_to_matrix(quat_mul(quat_mul(q[:, 0], q[:, 1]), q[:, 2]))
    np.testing.assert_allclose(R[:, 2], ref, atol=1e-12)


def test_fold_translations_moves_static_root_with_its_child():
    # A static root with one child that translates (the Mesh2Motion layout).
    sk = Skeleton(
        ("root", "hips", "leg"),
        np.array([-1, 0, 1]),
        np.array([[0, 0, 0], [0, 0, 1.0], [0, 0, -0.5]]),
    )
    T = 5
    rng = np.random.default_rng(3)
    q = axis_angle_to_quat(rng.normal(size=(T, 3, 3)) * 0.3)
    q[:, 0] = axis_angle_to_quat([np.pi / 2, 0, 0])  # a rotated root (Y-up fix)
    tr = np.broadcast_to(sk.offsets, (T, 3, 3)).copy()
    tr[:, 1] += rng.normal(size=(T, 3)) * 0.1
    m = Motion(sk, 30, np.zeros((T, 3)), q, translations=tr)
    f = m.fold_translations()
    assert f.translations is None
    np.testing.assert_allclose(f.positions()[:, 1:], m.positions()[:, 1:], atol=1e-12)
    # The root now moves rigidly with the hips: their distance is the rest offset.
    d = np.linalg.norm(f.positions()[:, 1] - f.positions()[:, 0], axis=1)
    np.testing.assert_allclose(d, 1.0, atol=1e-12)
    # A joint that really translates is kept; noise under tol is snapped.
    tr2 = tr.copy()
    tr2[:, 2] += [0, 0, 1e-7]
    g = Motion(sk, 30, np.zeros((T, 3)), q, translations=tr2).fold_translations(tol=1e-6)
    assert g.translations is None
    h = Motion(sk, 30, np.zeros((T, 3)), q, translations=tr2).fold_translations()
    assert h.translations is not None
    np.testing.assert_allclose(h.positions()[:, 1:], m.positions()[:, 1:], atol=1e-6)
