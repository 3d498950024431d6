"""Fitting a Motion to joint positions: exact recovery, noise-level error, conventions."""

import numpy as np
import pytest

import act_phys as ap
from act_phys import InputError, Motion, Skeleton
from act_phys.io.positions import fit_positions, fit_rotations
from act_phys.rotations import (
    axis_angle_to_quat,
    quat_angle,
    quat_conj,
    quat_mul,
    quat_rotate,
)
from act_phys.units import Y_UP_TO_Z_UP


def random_tree(rng, J=14, rest_rotations=False):
    """A random root-first tree with some branch joints and bones of 0.1-0.4 m."""
    parents = [-1]
    for j in range(1, J):
        # Bias towards recent joints so chains form, with occasional branching.
        parents.append(int(rng.integers(max(0, j - 3), j)))
    dirs = rng.normal(size=(J, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    offsets = dirs * rng.uniform(0.1, 0.4, size=(J, 1))
    offsets[0] = (0.0, 0.0, 1.0)
    rest = None
    if rest_rotations:
        rest = axis_angle_to_quat(rng.normal(size=(J, 3)) * 0.7)
    names = tuple(f"j{i}" for i in range(J))
    return Skeleton(names, np.array(parents), offsets, rest_rotations=rest)


def twist_free_motion(rng, sk, T=40):
    """Rotations without twist ambiguity: a joint with one child turns by a swing about
    an axis perpendicular to that child's bone (in the parent's frame); a joint with two
    or more children turns arbitrarily; leaves stay at rest."""
    J = sk.num_joints
    rest = sk.rest_local_rotations
    q = np.broadcast_to(rest, (T, J, 4)).copy()
    ts = np.linspace(0, 1, T)[:, None]
    for j in range(J):
        kids = sk.children[j]
        if len(kids) >= 2:
            w = rng.normal(size=3) * 1.2 + np.sin(6 * ts) * rng.normal(size=3) * 0.5
            q[:, j] = quat_mul(axis_angle_to_quat(w), rest[j])
        elif len(kids) == 1:
            bone = quat_rotate(rest[j], sk.offsets[kids[0]])
            axis = np.cross(bone, rng.normal(size=3))
            axis /= np.linalg.norm(axis)
            angle = rng.uniform(-1.5, 1.5) + 0.8 * np.sin(5 * ts + rng.uniform(0, 6))
            q[:, j] = quat_mul(axis_angle_to_quat(axis * angle), rest[j])
    root = np.cumsum(rng.normal(size=(T, 3)) * 0.02, axis=0) + sk.offsets[0]
    return Motion(sk, 30.0, root, q)


def rot_err(qa, qb):
    return quat_angle(quat_mul(qa, quat_conj(qb)))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("rest_rotations", [False, True])
def test_exact_recovery_with_offsets(seed, rest_rotations):
    rng = np.random.default_rng(seed)
    sk = random_tree(rng, rest_rotations=rest_rotations)
    m = twist_free_motion(rng, sk)
    P = m.positions()
    if rest_rotations:
        fit = fit_positions(P, skeleton=sk, fps=m.fps)
    else:
        fit = fit_positions(P, sk.parents, names=sk.names, offsets=sk.offsets, fps=m.fps)
    assert fit.max_error < 1e-8
    np.testing.assert_allclose(fit.motion.positions(), P, atol=1e-8)
    np.testing.assert_allclose(fit.motion.root_pos, m.root_pos, atol=1e-12)
    # Every joint with a child has its full local rotation back (twist-free by
    # construction for single children; determined by Kabsch for branch joints).
    inner = [j for j in range(sk.num_joints) if sk.children[j]]
    err = rot_err(fit.motion.rotations[:, inner], m.rotations[:, inner])
    assert err.max() < 1e-7
    np.testing.assert_allclose(fit.bone_lengths, sk.bone_lengths, atol=1e-12)


def test_branch_joints_recover_arbitrary_rotation_including_twist():
    # A joint with two non-collinear children: any rotation, twist included, is observed.
    sk = Skeleton(
        ("root", "a", "b", "c"),
        np.array([-1, 0, 1, 1]),
        np.array([[0, 0, 1.0], [0, 0, 0.3], [0.2, 0, 0.1], [0, 0.25, 0.05]]),
    )
    rng = np.random.default_rng(7)
    T = 25
    q = np.zeros((T, 4, 4))
    q[..., 0] = 1
    q[:, 1] = axis_angle_to_quat(rng.normal(size=(T, 3)) * 1.5)  # large twists too
    m = Motion(sk, 30.0, np.zeros((T, 3)), q)
    fit = fit_positions(m.positions(), skeleton=sk)
    assert rot_err(fit.motion.rotations[:, 1], q[:, 1]).max() < 1e-9


def test_median_lengths_and_noise_give_noise_level_error():
    """Gaussian noise σ = 2 mm per coordinate, 300 frames, no offsets given.

    Tolerances: each bone length within 1 mm of the truth (the median of 300 noisy
    lengths has a standard error of ~0.15 mm); mean fit error against the noisy targets
    below 2σ (measured 1.3-1.5σ over seeds) and against the clean positions below 2.5σ
    (measured 1.6-1.8σ: only the along-bone part of a parent's error passes to its
    child, so errors do not random-walk down a chain)."""
    rng = np.random.default_rng(3)
    sk = random_tree(rng, J=14)
    m = twist_free_motion(rng, sk, T=300)
    clean = m.positions()
    sigma = 0.002
    noisy = clean + rng.normal(scale=sigma, size=clean.shape)
    fit = fit_positions(noisy, sk.parents, names=sk.names)
    np.testing.assert_allclose(fit.bone_lengths, sk.bone_lengths, atol=1e-3)
    assert fit.errors.shape == clean.shape[:2]
    assert fit.mean_error < 2 * sigma
    assert fit.max_error < 10 * sigma
    err_clean = np.linalg.norm(fit.motion.positions() - clean, axis=-1)
    assert err_clean.mean() < 2.5 * sigma
    # The reported error is what it says: FK of the result against the targets.
    np.testing.assert_allclose(
        fit.errors, np.linalg.norm(fit.motion.positions() - noisy, axis=-1), atol=1e-12
    )
    # Rest pose = frame 0's directions at the median lengths.
    d0 = noisy[0, 1:] - noisy[0, sk.parents[1:]]
    d0 /= np.linalg.norm(d0, axis=1, keepdims=True)
    np.testing.assert_allclose(
        fit.motion.skeleton.offsets[1:], d0 * fit.bone_lengths[1:, None], atol=1e-12
    )


def test_translations_make_any_positions_exact():
    rng = np.random.default_rng(4)
    sk = random_tree(rng)
    m = twist_free_motion(rng, sk)
    noisy = m.positions() + rng.normal(scale=0.01, size=(m.num_frames, sk.num_joints, 3))
    fit = fit_positions(noisy, skeleton=sk, translations=True)
    assert fit.motion.translations is not None
    assert fit.max_error < 1e-10


def test_carry_twist_moves_by_the_minimal_swing_each_frame():
    """A single bone sweeping through 200° relative to its rest direction: with
    twist="carry" the local rotation changes between frames by exactly the angle the
    bone direction moves (the minimal swing), so it stays smooth past the antipode;
    positions are exact either way."""
    sk = Skeleton(("a", "b"), np.array([-1, 0]), np.array([[0, 0, 0], [0.5, 0, 0]]))
    T = 81
    ang = np.radians(np.linspace(0, 200, T))
    # The bone moves in a tilted plane so the path is not a single-axis rotation.
    d = np.stack((np.cos(ang), np.sin(ang) * 0.8, np.sin(ang) * 0.6), axis=1) * 0.5
    P = np.stack((np.zeros((T, 3)), d), axis=1)
    for twist in ("rest", "carry"):
        fit = fit_positions(P, skeleton=sk, twist=twist)
        assert fit.max_error < 1e-12
    fit = fit_positions(P, skeleton=sk, twist="carry")
    q = fit.motion.rotations[:, 0]
    step = rot_err(q[1:], q[:-1])
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    moved = np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=1), -1, 1))
    np.testing.assert_allclose(step, moved, atol=1e-9)


def test_y_up_and_scale_conversion():
    rng = np.random.default_rng(5)
    sk = random_tree(rng, J=8)
    m = twist_free_motion(rng, sk, T=10)
    P = m.positions()
    # Express the same positions in Y-up centimetres.
    P_src = (P @ Y_UP_TO_Z_UP) / 0.01
    fit = fit_positions(P_src, sk.parents, up="Y", scale=0.01)
    np.testing.assert_allclose(fit.motion.positions(), P, atol=1e-9)
    src = fit.motion.skeleton.source
    assert (src.up, src.unit, src.format) == ("Y", "cm", "positions")


def test_unsorted_joint_order():
    rng = np.random.default_rng(6)
    sk = random_tree(rng, J=9)
    m = twist_free_motion(rng, sk, T=12)
    P = m.positions()
    perm = np.array([3, 0, 8, 1, 5, 2, 7, 4, 6])
    inv = np.argsort(perm)
    parents = np.array([-1 if sk.parents[o] < 0 else inv[sk.parents[o]] for o in perm])
    names = [sk.names[o] for o in perm]
    fit = fit_positions(P[:, perm], parents, names=names, offsets=sk.offsets[perm])
    out = fit.motion.skeleton
    assert out.names[0] == sk.names[0]
    idx = [out.index(n) for n in sk.names]
    np.testing.assert_allclose(fit.motion.positions()[:, idx], P, atol=1e-8)


def test_cmu_bvh_positions_refit_exactly():
    m = ap.load("examples/data/cmu_01_01.bvh")[200:440:2]
    fit = fit_positions(m.positions(), skeleton=m.skeleton, fps=m.fps)
    assert fit.max_error < 1e-9
    root, _quats, trans = fit_rotations(m.positions(), m.skeleton)
    assert trans is None
    np.testing.assert_allclose(root, m.root_pos, atol=1e-12)


def test_bad_input_raises_input_error():
    P = np.zeros((5, 3, 3))
    with pytest.raises(InputError, match=r"\(T, J, 3\)"):
        fit_positions(np.zeros((5, 3)), [-1, 0, 1])
    bad = P.copy()
    bad[3, 1, 2] = np.nan
    with pytest.raises(InputError, match="frame 3"):
        fit_positions(bad, [-1, 0, 1])
    with pytest.raises(InputError, match="one tree"):
        fit_positions(P, [-1, -1, 1])
    with pytest.raises(InputError, match="3 integers"):
        fit_positions(P, [-1, 0])
    with pytest.raises(InputError, match="up"):
        fit_positions(P, [-1, 0, 1], up="X")
    with pytest.raises(InputError, match="twist"):
        fit_positions(P, [-1, 0, 1], twist="spin")
    with pytest.raises(InputError, match="parents"):
        fit_positions(P)
