"""Tracks, SkinPrior (routing, LBS prediction, anchor fitting) and the tracker-output reader."""

from __future__ import annotations

import numpy as np
import pytest

from act_phys.errors import FormatError, InputError
from act_phys.io.npz import write_tracks_npz
from act_phys.io.tracks import CAMERA_TO_Z_UP, describe_tracks_file, detect_layout, read_tracks
from act_phys.motion import Motion
from act_phys.rotations import axis_angle_to_quat, quat_to_matrix
from act_phys.skeleton import Skeleton
from act_phys.tracks import SkinPrior, Tracks, normalize_weights
from act_phys.units import Y_UP_TO_Z_UP

# ---------------------------------------------------------------------------- fixtures


def chain(J: int = 4) -> Skeleton:
    offs = np.zeros((J, 3))
    offs[1:, 2] = 0.25
    rest = axis_angle_to_quat(np.column_stack([np.zeros(J), np.zeros(J), np.linspace(0, 1, J)]))
    return Skeleton(tuple(f"j{i}" for i in range(J)), np.arange(J) - 1, offs, rest_rotations=rest)


def random_motion(sk: Skeleton, T: int = 40, seed: int = 0, amp: float = 1.0) -> Motion:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, T)[:, None, None]
    # Each rotation-vector component has its own frequency and phase: the axes vary in
    # time, as in a ball joint (a fixed hinge axis leaves anchor shifts along it unseen).
    freq = rng.uniform(1, 4, size=(1, sk.num_joints, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, sk.num_joints, 3))
    rot = axis_angle_to_quat(amp * np.sin(freq * 2 * np.pi * t + phase))
    root = np.column_stack([np.linspace(0, 1, T), 0.1 * np.sin(np.arange(T)), np.zeros(T)])
    return Motion(sk, 30.0, root, rot)


def lbs(motion: Motion, joints, weights, anchors) -> np.ndarray:
    """Reference LBS by explicit loops: sum_s w (R_j a + p_j)."""
    R, p = motion.fk()
    T, K = motion.num_frames, joints.shape[0]
    out = np.zeros((T, K, 3))
    for t in range(T):
        for k in range(K):
            for s in range(joints.shape[1]):
                j = joints[k, s]
                if j >= 0:
                    out[t, k] += weights[k, s] * (R[t, j] @ anchors[k, s] + p[t, j])
    return out


# ---------------------------------------------------------------------------- Tracks


def test_tracks_defaults_views_and_slicing():
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(10, 5, 3))
    tr = Tracks(pos, fps=20)
    assert (tr.num_frames, tr.num_tracks) == (10, 5)
    assert np.all(tr.visibility == 1) and tr.valid.all()
    assert tr.duration == pytest.approx(9 / 20)
    s = tr.slice(2, 8, 2)
    assert s.num_frames == 3 and s.fps == 10
    np.testing.assert_array_equal(s.positions, pos[2:8:2])
    np.testing.assert_array_equal(tr[3:5].positions, pos[3:5])
    sel = tr.replace(names=tuple("abcde")).select([4, 0])
    assert sel.names == ("e", "a")
    np.testing.assert_array_equal(sel.positions, pos[:, [4, 0]])
    m = tr.select(np.array([True, False, True, False, False]))
    assert m.num_tracks == 2
    with pytest.raises(InputError):
        tr.select([7])


def test_tracks_nan_only_where_unobserved():
    pos = np.zeros((4, 3, 3))
    vis = np.ones((4, 3))
    pos[1, 0] = np.nan
    vis[1, 0] = 0.0  # invisible: NaN allowed
    pos[:, 2] = np.nan  # whole track NaN but invalid: allowed
    tr = Tracks(pos, vis, np.array([True, True, False]), 30.0)
    w = tr.weights()
    assert w[1, 0] == 0 and np.all(w[:, 2] == 0) and w[0, 0] == 1
    f = tr.filled(-1.0)
    assert np.all(np.isfinite(f)) and f[1, 0, 0] == -1 and np.all(f[:, 2] == -1)
    pos[2, 1] = np.nan  # visible and valid: error naming track and frame
    with pytest.raises(InputError, match="track 1 at frame 2"):
        Tracks(pos, vis, np.array([True, True, False]), 30.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"positions": np.zeros((3, 2))}, r"\(T, K, 3\)"),
        ({"visibility": np.full((4, 2), 1.5)}, r"expected \[0, 1\]"),
        ({"visibility": np.ones((4, 3))}, "visibility must have shape"),
        ({"valid": np.ones(3, bool)}, "valid must have shape"),
        ({"fps": 0.0}, "fps"),
        ({"names": ("a",)}, "names"),
    ],
)
def test_tracks_validation(kwargs, match):
    args = {"positions": np.zeros((4, 2, 3)), "fps": 30.0, **kwargs}
    with pytest.raises(InputError, match=match):
        Tracks(**args)


# ---------------------------------------------------------------------------- SkinPrior


def test_top_k_routing_rows_sum_to_one():
    rng = np.random.default_rng(2)
    W = rng.random((50, 9)) * (rng.random((50, 9)) < 0.5)
    W[:, 0] += 1e-3  # every track has a weight
    prior = SkinPrior.top_k(W, 4)
    A = prior.routing_matrix()
    assert A.shape == (50, 9)
    np.testing.assert_allclose(A.sum(axis=1), 1.0, atol=1e-12)
    for k in range(50):
        nz = np.flatnonzero(W[k])
        keep = nz[np.argsort(-W[k, nz], kind="stable")][:4]
        np.testing.assert_allclose(A[k, keep], W[k, keep] / W[k, keep].sum(), rtol=1e-12)
        assert np.count_nonzero(A[k]) == len(keep)
        assert set(prior.joints[k][prior.joints[k] >= 0]) == set(keep)
    # Fewer non-zero weights than k: padded with -1 and zero weight.
    one = SkinPrior.top_k(np.array([[0.0, 2.0, 0.0]]), 4)
    np.testing.assert_array_equal(one.joints, [[1, -1, -1, -1]])
    np.testing.assert_array_equal(one.weights, [[1.0, 0, 0, 0]])
    assert one.dominant_joint().tolist() == [1]


def test_prior_validation_and_normalisation():
    j = np.array([[0, 2, -1], [1, -1, -1]])
    with pytest.raises(InputError, match=r"weights of track 0 sum to 0\.9"):
        SkinPrior(j, np.array([[0.5, 0.4, 0.0], [1.0, 0, 0]]), 3)
    SkinPrior(j, np.array([[0.6, 0.4 + 5e-7, 0.0], [1.0, 0, 0]]), 3)  # within 1e-6
    with pytest.raises(InputError, match="padded"):
        SkinPrior(j, np.array([[0.5, 0.4, 0.1], [1.0, 0, 0]]), 3)
    with pytest.raises(InputError, match="joint index 5"):
        SkinPrior(np.array([[0, 5]]), np.array([[0.5, 0.5]]), 3)
    with pytest.raises(InputError, match="twice"):
        SkinPrior(np.array([[1, 1]]), np.array([[0.5, 0.5]]), 3)
    with pytest.raises(InputError, match="no joint"):
        SkinPrior(np.array([[-1, -1]]), np.array([[0.0, 0.0]]), 3)
    p = SkinPrior.normalized(j, np.array([[2.0, 2.0, 7.0], [3.0, 1.0, 0]]), 3)
    np.testing.assert_allclose(p.weights, [[0.5, 0.5, 0], [1, 0, 0]])
    with pytest.raises(InputError, match="track 1"):
        normalize_weights(j, np.array([[1.0, 0, 0], [0, 0, 0]]))


def test_validate_for_names_missing_joint():
    prior = SkinPrior(np.array([[0, 3], [1, -1]]), np.array([[0.5, 0.5], [1, 0]]), 4)
    prior.validate_for(chain(4))
    with pytest.raises(InputError, match=r"track 0 routes to joint index 3.*3 joints"):
        prior.validate_for(chain(3))
    with pytest.raises(InputError, match="built for 4 joints"):
        prior.validate_for(chain(5))


def test_predict_analytic_single_joint():
    # One joint rotated 90° about Z at frame 1: anchor (1, 0, 0) goes to (0, 1, 0) + root.
    sk = Skeleton(("r",), np.array([-1]), np.zeros((1, 3)))
    rot = axis_angle_to_quat(np.array([[0.0, 0, 0], [0, 0, np.pi / 2]]))
    m = Motion(sk, 10.0, np.array([[0.0, 0, 0], [1.0, 2.0, 3.0]]), rot[:, None])
    prior = SkinPrior(np.array([[0]]), np.array([[1.0]]), 1, np.array([[[1.0, 0.0, 0.0]]]))
    np.testing.assert_allclose(prior.predict(m)[:, 0], [[1, 0, 0], [1, 3, 3]], atol=1e-15)
    with pytest.raises(InputError, match="no anchors"):
        SkinPrior(np.array([[0]]), np.array([[1.0]]), 1).predict(m)


def test_predict_matches_loop_lbs():
    sk = chain(5)
    m = random_motion(sk, T=7)
    rng = np.random.default_rng(3)
    prior = SkinPrior.top_k(rng.random((20, 5)), 3)
    prior = prior.replace(anchors=rng.normal(size=(20, 3, 3)))
    ref = lbs(m, prior.joints, prior.weights, prior.anchors)
    np.testing.assert_allclose(prior.predict(m), ref, atol=1e-13)


def test_estimate_anchors_rigid_per_joint_is_exact():
    """Tracks rigidly attached to single joints: anchors recovered and predict exact."""
    sk = chain(4)
    m = random_motion(sk, T=50, seed=4)
    rng = np.random.default_rng(5)
    K = 30
    joints = np.full((K, 2), -1)
    joints[:, 0] = rng.integers(0, 4, K)
    weights = np.zeros((K, 2))
    weights[:, 0] = 1.0
    true = np.zeros((K, 2, 3))
    true[:, 0] = rng.normal(scale=0.2, size=(K, 3))
    x = lbs(m, joints, weights, true)
    vis = (rng.random((50, K)) > 0.3).astype(float)
    vis[:, 0] = 0.0
    vis[10, 0] = 1.0  # a track observed in one frame only
    x[vis == 0] = np.nan  # hidden positions are not used
    tracks = Tracks(x, vis, fps=30.0)
    fitted = SkinPrior(joints, weights, 4).estimate_anchors(m, tracks)
    np.testing.assert_allclose(fitted.anchors, true, atol=1e-12)
    clean = lbs(m, joints, weights, true)
    assert np.max(np.abs(fitted.predict(m) - clean)) < 1e-9


def test_estimate_anchors_multi_joint_lbs_is_exact():
    """Tracks generated by LBS over 2-3 joints: the joint least squares recovers them."""
    sk = chain(4)
    m = random_motion(sk, T=60, seed=6)
    rng = np.random.default_rng(7)
    K = 25
    prior = SkinPrior.top_k(rng.random((K, 4)) + 0.1, 3)
    true = rng.normal(scale=0.2, size=(K, 3, 3))
    x = lbs(m, prior.joints, prior.weights, true)
    fitted = prior.estimate_anchors(m, Tracks(x, fps=30.0))
    assert np.max(np.abs(fitted.predict(m) - x)) < 1e-9
    # The motion excites every joint relative to the others: anchors are identifiable.
    np.testing.assert_allclose(fitted.anchors, true, atol=1e-8)


def test_estimate_anchors_is_least_squares_with_noise():
    """Against an independent dense lstsq of one track's stacked equations."""
    sk = chain(3)
    m = random_motion(sk, T=40, seed=8)
    rng = np.random.default_rng(9)
    prior = SkinPrior(np.array([[0, 2]]), np.array([[0.3, 0.7]]), 3)
    x = lbs(m, prior.joints, prior.weights, rng.normal(size=(1, 2, 3)))
    x += rng.normal(scale=0.01, size=x.shape)
    vis = rng.random((40, 1))
    fitted = prior.estimate_anchors(m, Tracks(x, vis, fps=30.0))
    R, p = m.fk()
    rows, rhs = [], []
    for t in range(40):
        sw = np.sqrt(vis[t, 0])
        rows.append(sw * np.hstack([0.3 * R[t, 0], 0.7 * R[t, 2]]))
        rhs.append(sw * (x[t, 0] - 0.3 * p[t, 0] - 0.7 * p[t, 2]))
    ref = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    np.testing.assert_allclose(fitted.anchors.reshape(-1), ref, atol=1e-9)


def test_estimate_anchors_rank_deficient_uses_joint_averages():
    """Joints that never move relative to each other: the fit is still exact and the
    unobservable split falls back to each joint's averaged local point."""
    sk = chain(3)
    T = 30
    rot = np.tile(sk.rest_local_rotations, (T, 1, 1))
    rot[:, 0] = axis_angle_to_quat(np.outer(np.linspace(0, 2, T), [0.3, 0.2, 1.0]))
    m = Motion(sk, 30.0, np.outer(np.linspace(0, 1, T), [1, 0.5, 0]), rot)
    rng = np.random.default_rng(10)
    x_local = rng.normal(scale=0.3, size=(6, 3))  # rigid in joint 1's frame
    R, p = m.fk()
    x = np.einsum("tab,kb->tka", R[:, 1], x_local) + p[:, 1, None]
    prior = SkinPrior(np.tile([[1, 2]], (6, 1)), np.tile([[0.5, 0.5]], (6, 1)), 3)
    fitted = prior.estimate_anchors(m, Tracks(x, fps=30.0))
    assert np.max(np.abs(fitted.predict(m) - x)) < 1e-9
    # Each joint's anchor is the track in that joint's (fixed relative) frame.
    np.testing.assert_allclose(fitted.anchors[:, 0], x_local, atol=1e-9)
    Rl = quat_to_matrix(sk.rest_local_rotations[2])
    expect2 = np.einsum("ba,kb->ka", Rl, x_local - sk.offsets[2])
    np.testing.assert_allclose(fitted.anchors[:, 1], expect2, atol=1e-9)


def test_estimate_anchors_checks_inputs():
    sk = chain(3)
    m = random_motion(sk, T=5)
    prior = SkinPrior(np.array([[0]]), np.array([[1.0]]), 3)
    with pytest.raises(InputError, match="frames"):
        prior.estimate_anchors(m, Tracks(np.zeros((4, 1, 3))))
    with pytest.raises(InputError, match="tracks"):
        prior.estimate_anchors(m, Tracks(np.zeros((5, 2, 3))))
    # Never observed: keeps zeros (no anchors before).
    out = prior.estimate_anchors(m, Tracks(np.zeros((5, 1, 3)), np.zeros((5, 1))))
    np.testing.assert_array_equal(out.anchors, 0.0)


# ---------------------------------------------------------------------------- read_tracks


def smooth_tracks(T=20, N=15, seed=0):
    """Points spread over a 1 m body moving a few mm per frame."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.5, 0.5, size=(1, N, 3))
    drift = np.cumsum(rng.normal(scale=0.003, size=(T, 1, 3)), axis=0)
    return base + drift + 0.002 * np.sin(np.arange(T))[:, None, None]


def test_read_tn_npz_with_visibility_and_fps(tmp_path):
    xyz = smooth_tracks()
    vis = (np.random.default_rng(1).random(xyz.shape[:2]) > 0.2).astype(np.float32)
    f = tmp_path / "t.npz"
    np.savez(f, tracks_3d=xyz, visibility=vis, fps=np.array(24.0))
    tr = read_tracks(f)
    assert tr.fps == 24.0 and tr.positions.shape == (20, 15, 3)
    np.testing.assert_array_equal(tr.positions, xyz)
    np.testing.assert_array_equal(tr.visibility, vis)
    info = describe_tracks_file(f)
    assert info["layout"] == "TN" and info["layout_detected"] is True
    assert info["positions_key"] == "tracks_3d" and info["visibility_key"] == "visibility"
    assert read_tracks(f, fps=60).fps == 60


def test_read_nt_layout_with_occlusion_inverted(tmp_path):
    xyz = smooth_tracks(T=25, N=12)
    occ = np.random.default_rng(2).random((12, 25)) > 0.7
    f = tmp_path / "tapir.npz"
    np.savez(f, points=xyz.transpose(1, 0, 2), occluded=occ)
    assert detect_layout(xyz.transpose(1, 0, 2)) == "NT"
    tr = read_tracks(f, fps=30)
    np.testing.assert_array_equal(tr.positions, xyz)
    np.testing.assert_array_equal(tr.visibility, (~occ.T).astype(float))
    info = describe_tracks_file(f)
    assert info["layout"] == "NT" and info["occlusion_inverted"] is True


def test_ambiguous_layout_needs_argument(tmp_path):
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(10, 10, 3))  # no temporal smoothness either way
    f = tmp_path / "amb.npz"
    np.savez(f, coords=xyz)
    with pytest.raises(InputError, match="layout="):
        read_tracks(f, fps=30)
    np.testing.assert_array_equal(read_tracks(f, fps=30, layout="NT").positions, xyz.swapaxes(0, 1))
    assert describe_tracks_file(f, layout="TN")["layout_detected"] is False


def test_batch_axis_npy_and_scale(tmp_path):
    xyz = smooth_tracks(T=8, N=30) * 1000.0  # millimetres
    f = tmp_path / "b.npz"
    np.savez(f, pred_tracks=xyz[None], pred_visibility=np.ones((1, 8, 30, 1)))
    tr = read_tracks(f, fps=30, scale=1e-3)
    np.testing.assert_allclose(tr.positions, xyz * 1e-3, rtol=1e-15)
    g = tmp_path / "a.npy"
    np.save(g, xyz)
    assert read_tracks(g, fps=30).positions.shape == (8, 30, 3)
    with pytest.raises(InputError, match="fps="):
        read_tracks(g)


def test_axis_conversion(tmp_path):
    # Two points at distinct axes, a few frames (layout given: too few points to detect).
    pts = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    xyz = np.broadcast_to(pts, (3, 2, 3)).copy()
    f = tmp_path / "p.npz"
    np.savez(f, positions=xyz)
    y = read_tracks(f, fps=30, up="Y", layout="TN").positions[0]
    np.testing.assert_allclose(y, pts @ Y_UP_TO_Z_UP.T)
    np.testing.assert_allclose(y, [[0, 0, 1], [0, -1, 0]], atol=1e-15)  # Y-up: +Y is up
    cam = read_tracks(f, fps=30, up="camera", layout="TN").positions[0]
    # OpenCV: +y (down in the image) becomes -Z; +z (forward) becomes +Y.
    np.testing.assert_allclose(cam, [[0, 0, -1], [0, 1, 0]], atol=1e-15)
    assert np.linalg.det(CAMERA_TO_Z_UP) == pytest.approx(1.0)
    with pytest.raises(InputError, match="up must be"):
        read_tracks(f, fps=30, up="X", layout="TN")


def test_nan_points_become_invisible_and_invalid(tmp_path):
    xyz = smooth_tracks(T=10, N=6)
    xyz[3, 1] = np.nan
    xyz[:, 4] = np.nan
    f = tmp_path / "n.npz"
    np.savez(f, tracks=xyz)
    tr = read_tracks(f, fps=30, layout="TN")
    assert tr.visibility[3, 1] == 0 and tr.visibility[2, 1] == 1
    assert tr.valid.tolist() == [True, True, True, True, False, True]


def test_visibility_scores_need_threshold(tmp_path):
    xyz = smooth_tracks(T=10, N=6)
    logits = np.linspace(-3, 3, 60).reshape(10, 6)
    f = tmp_path / "l.npz"
    np.savez(f, tracks=xyz, vis=logits)
    with pytest.raises(FormatError, match=r"l\.npz.*'vis'.*visibility_threshold"):
        read_tracks(f, fps=30, layout="TN")
    tr = read_tracks(f, fps=30, layout="TN", visibility_threshold=0.0)
    np.testing.assert_array_equal(tr.visibility, (logits >= 0).astype(float))


def test_errors_name_file_and_keys(tmp_path):
    f = tmp_path / "wrong.npz"
    np.savez(f, foo=np.zeros((3, 4, 3)), bar=np.zeros(2))
    with pytest.raises(FormatError) as e:
        read_tracks(f, fps=30)
    msg = str(e.value)
    assert "wrong.npz" in msg and "foo (3, 4, 3)" in msg and "bar (2,)" in msg
    assert read_tracks(f, fps=30, positions_key="foo", layout="TN").num_tracks == 4
    g = tmp_path / "twod.npz"
    np.savez(g, tracks=np.zeros((5, 4, 2)))
    with pytest.raises(FormatError, match="2D image tracks"):
        read_tracks(g, fps=30)
    h = tmp_path / "vis.npz"
    np.savez(h, tracks=smooth_tracks(), visibility=np.ones((20, 3)))
    with pytest.raises(FormatError, match=r"vis\.npz.*'visibility' has shape \(20, 3\)"):
        read_tracks(h, fps=30)
    p = tmp_path / "pickled.npy"
    np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FormatError, match=r"pickled\.npy.*pickle"):
        read_tracks(p, fps=30)
    with pytest.raises(FormatError, match="no such file"):
        read_tracks(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FormatError, match=r"junk\.npz"):
        read_tracks(tmp_path / "junk.npz")


def test_reads_native_npz(tmp_path):
    tr = Tracks(smooth_tracks(), fps=25.0)
    f = write_tracks_npz(tmp_path / "native.npz", tr)
    back = read_tracks(f)
    np.testing.assert_array_equal(back.positions, tr.positions)
    assert back.fps == 25.0
    with pytest.raises(InputError, match="already Z-up"):
        read_tracks(f, up="Y")
