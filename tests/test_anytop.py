"""AnyTop/ACT features: hand-derived values, AnyTop's pipeline, round trips, cond, files."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import act_phys as ap
from act_phys import FormatError, InputError, Motion, Skeleton
from act_phys.io import anytop as at
from act_phys.rotations import (
    axis_angle_to_quat,
    matrix_to_quat,
    quat_angle,
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_to_matrix,
)
from act_phys.units import Z_UP_TO_Y_UP

DATA = Path(__file__).parent / "data" / "anytop"
H = 0.05


# ---------------------------------------------------------------------- fixtures


def toy_skeleton():
    return Skeleton(("hips", "toe"), np.array([-1, 0]), np.array([[0.0, 0.0, H], [0.2, 0.0, 0.0]]))


def toy_motion():
    """Root at height h turned 90° about up (its rest faces AnyTop +Z = act-phys −Y, so
    it now faces +X), walking 0.4 m/s at 20 fps for 5 frames, then standing 4."""
    T = 10
    x = 0.02 * np.minimum(np.arange(T), 5)
    root = np.stack((x, np.zeros(T), np.full(T, H)), axis=1)
    q = np.zeros((T, 2, 4))
    q[:, 0] = axis_angle_to_quat([0, 0, np.pi / 2])
    q[:, 1] = (1, 0, 0, 0)
    return Motion(toy_skeleton(), 20.0, root, q, name="Toy_walk_1")


TOY_OPTIONS = dict(face_joints="root", foot_joints=["toe"], vel_thresh=1e-4, height_thresh=0.1)


def random_skeleton(rng, J=12, rest=True):
    parents = [-1] + [int(rng.integers(max(0, j - 3), j)) for j in range(1, J)]
    d = rng.normal(size=(J, 3))
    offs = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.05, 0.3, (J, 1))
    offs[0] = (0.1, -0.2, 0.8)
    rr = axis_angle_to_quat(rng.normal(size=(J, 3)) * 0.6) if rest else None
    return Skeleton(tuple(f"j{i}" for i in range(J)), np.array(parents), offs, rest_rotations=rr)


def random_motion(rng, sk, T=20, fps=30.0):
    J = sk.num_joints
    w = rng.normal(size=(1, J, 3)) * 0.8 + np.cumsum(rng.normal(size=(T, J, 3)) * 0.05, axis=0)
    q = quat_mul(axis_angle_to_quat(w), sk.rest_local_rotations)
    root = np.cumsum(rng.normal(size=(T, 3)) * 0.03, axis=0) + sk.offsets[0]
    return Motion(sk, fps, root, q, name="rand")


def inner_joints(sk):
    return [j for j in range(sk.num_joints) if sk.children[j]]


def assert_round_trip(m, feats, tol=1e-5):
    """Decoding reproduces the encoded frames: positions of the translation-free motion
    from the rotation slots (and every rotation that is stored), and the full motion's
    positions from the position slots."""
    n = feats.num_frames
    ref = m.replace(translations=None)[:n]
    d = at.decode(feats)
    np.testing.assert_allclose(d.positions(), ref.positions(), atol=tol)
    inner = inner_joints(m.skeleton)
    Rd = d.world_rotations()[:, inner]
    Rm = ref.world_rotations()[:, inner]
    np.testing.assert_allclose(Rd, Rm, atol=tol)
    dp = at.decode(feats, from_="positions", translations=m.translations is not None)
    np.testing.assert_allclose(dp.positions(), m[:n].positions(), atol=tol)


# ---------------------------------------------------------------------- hand-derived


def test_two_joint_walk_matches_hand_computed_features():
    m = toy_motion()
    f = at.encode(m, **TOY_OPTIONS)
    assert f.data.shape == (9, 2, 13)  # AnyTop drops the last frame
    d = f.data
    # Positions in the facing frame: root (0, h, 0); toe 0.2 to the character's left (+X
    # in a frame facing +Z with +Y up).
    np.testing.assert_allclose(d[:, 0, 0:3], np.tile([0, H, 0], (9, 1)), atol=1e-15)
    np.testing.assert_allclose(d[:, 1, 0:3], np.tile([0.2, H, 0], (9, 1)), atol=1e-15)
    # Root slot: the facing rotation Ry(-90°) taking world +X to +Z, columns 0 and 1.
    np.testing.assert_allclose(d[:, 0, 3:9], np.tile([0, 0, 1, 0, 1, 0], (9, 1)), atol=1e-15)
    # Toe slot: its parent's rotation relative to the T-pose, Ry(+90°) in Y-up.
    np.testing.assert_allclose(d[:, 1, 3:9], np.tile([0, 0, -1, 0, 1, 0], (9, 1)), atol=1e-15)
    # Velocity in the facing frame: 0.02 per frame straight ahead, then standing.
    dx = np.array([0.02] * 5 + [0.0] * 4)
    for j in range(2):
        np.testing.assert_allclose(d[:, j, 9:12], np.stack([0 * dx, 0 * dx, dx], 1), atol=1e-15)
    # Contact of frame t+1: the toe stands still from frame 5 on.
    np.testing.assert_array_equal(d[:, 1, 12], [0, 0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(d[:, 0, 12], 0)


def test_toy_matches_hand_built_golden_files():
    # tests/data/anytop/make_toy.py writes every number by hand, not through the encoder.
    golden = np.load(DATA / "Toy_walk_1.npy")
    cond = at.load_cond(DATA / "cond.npy")["Toy"]
    m = toy_motion()
    f = at.encode(m, **TOY_OPTIONS)
    np.testing.assert_allclose(f.data, golden, atol=1e-15)
    made = at.make_cond(m.skeleton, [m], object_type="Toy", **TOY_OPTIONS)
    assert sorted(made) == sorted(at.COND_KEYS)
    for k in ("tpos_first_frame", "joint_relations", "joints_graph_dist", "offsets", "mean"):
        np.testing.assert_allclose(made[k], cond[k], atol=1e-15, err_msg=k)
    np.testing.assert_allclose(made["std"], cond["std"], atol=1e-12)
    assert made["kinematic_chains"] == cond["kinematic_chains"]
    assert made["joints_names"] == cond["joints_names"]
    np.testing.assert_array_equal(made["parents"], cond["parents"])


def test_read_golden_file_gives_the_walk():
    m = ap.load(DATA / "Toy_walk_1.npy")  # cond.npy beside it, object type from the name
    assert (m.num_frames, m.fps, m.name) == (9, 20.0, "Toy_walk_1")
    assert m.skeleton.names == ("hips", "toe")
    x = 0.02 * np.minimum(np.arange(9), 5)
    expect = np.stack(
        [np.stack((x, 0 * x, 0 * x + H), 1), np.stack((x, 0 * x + 0.2, 0 * x + H), 1)], 1
    )
    np.testing.assert_allclose(m.positions(), expect, atol=1e-15)
    mp = at.read_anytop(DATA / "Toy_walk_1.npy", from_="positions")
    np.testing.assert_allclose(mp.positions(), expect, atol=1e-15)


# ---------------------------------------------------------------------- AnyTop's pipeline


def _anytop_reference(m, face, feet, vel_thresh, height_thresh):
    """AnyTop's feature pipeline written out frame-wise with quaternions, as its
    motion_process.py computes it: compute_rots_from_tpos (rotations relative to the
    T-pose), positions_global on the T-pose offsets, get_root_quat, the parent-slot
    reordering of get_bvh_cont6d_params, get_rifke, the local velocity and
    get_foot_contact, then get_motion_features dropping the last frame."""
    sk = m.skeleton
    T, J, par = m.num_frames, sk.num_joints, sk.parents
    qa = matrix_to_quat(Z_UP_TO_Y_UP)
    dest = quat_mul(quat_mul(qa, m.rotations), quat_conj(qa))
    tq = np.broadcast_to(quat_mul(quat_mul(qa, sk.rest_local_rotations), quat_conj(qa)), (T, J, 4))
    tp = sk.rest_positions @ Z_UP_TO_Y_UP.T
    offsets = tp.copy()
    offsets[1:] = tp[1:] - tp[par[1:]]
    new = dest.copy()
    new[:, 0] = quat_mul(dest[:, 0], quat_conj(tq[:, 0]))
    cum = tq.copy()
    for j in range(1, J):
        p = par[j]
        cum[:, j] = quat_mul(cum[:, p], tq[:, j])
        new[:, j] = quat_mul(
            quat_mul(quat_mul(cum[:, p], dest[:, j]), quat_conj(tq[:, j])), quat_conj(cum[:, p])
        )
    G = np.empty_like(new)
    P = np.empty((T, J, 3))
    G[:, 0] = new[:, 0]
    P[:, 0] = m.root_pos @ Z_UP_TO_Y_UP.T
    for j in range(1, J):
        G[:, j] = quat_mul(G[:, par[j]], new[:, j])
        P[:, j] = P[:, par[j]] + quat_rotate(G[:, par[j]], np.broadcast_to(offsets[j], (T, 3)))
    rh, lh, rs, ls = face
    across = (P[:, rh] - P[:, lh]) + (P[:, rs] - P[:, ls])
    across /= np.linalg.norm(across, axis=-1, keepdims=True)
    fwd = np.cross([0.0, 1.0, 0.0], across)
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    z = np.broadcast_to([0.0, 0.0, 1.0], fwd.shape)
    w = np.sqrt(np.sum(fwd**2, -1) * np.sum(z**2, -1)) + np.sum(fwd * z, -1)
    r = np.concatenate((w[:, None], np.cross(fwd, z)), -1)
    r /= np.linalg.norm(r, axis=-1, keepdims=True)

    def six(q):
        M = quat_to_matrix(q)
        return np.concatenate((M[..., :, 0], M[..., :, 1]), -1)

    c6 = six(new)
    rot = np.zeros_like(c6)
    for j in range(1, J):
        rot[:, j] = c6[:, par[j]]
    rot[:, 0] = six(r)
    pos = P.copy()
    pos[..., 0] -= P[:, 0:1, 0]
    pos[..., 2] -= P[:, 0:1, 2]
    pos = quat_rotate(np.repeat(r[:, None], J, 1), pos)
    vel = quat_rotate(np.repeat(r[1:, None], J, 1), P[1:] - P[:-1])
    fv = np.sum((P[1:, feet] - P[:-1, feet]) ** 2, -1)
    fc = np.zeros((T - 1, J))
    fc[:, feet] = ((fv <= vel_thresh) & (np.abs(P[1:, feet, 1]) <= height_thresh)).astype(int)
    return np.concatenate((pos[:-1], rot[:-1], vel, fc[..., None]), -1), P


def test_encoder_matches_anytop_pipeline_on_cmu():
    m = ap.load("examples/data/cmu_01_01.bvh")[300:700:4]
    face = at.guess_face_joints(m.skeleton)
    names = [m.skeleton.names[i] for i in face]
    assert names == ["RightUpLeg", "LeftUpLeg", "RightArm", "LeftArm"]
    feet = list(at.guess_foot_joints(m.skeleton))
    assert [m.skeleton.names[i] for i in feet] == [
        "LeftFoot",
        "LeftToeBase",
        "RightFoot",
        "RightToeBase",
    ]
    f = at.encode(m, face_joints=face, vel_thresh=4e-4, height_thresh=0.12)
    ref, P = _anytop_reference(m, face, feet, 4e-4, 0.12)
    assert 0 < ref[..., 12].sum() < ref[..., 12].size  # some contacts, not all
    np.testing.assert_allclose(f.data, ref, atol=1e-12)
    # AnyTop's own recovery from positions (recover_from_bvh_ric_np) gives the clip
    # back up to its starting horizontal position.
    dec = at.decode(f.data, f.cond, from_="positions", skeleton=m.skeleton)
    start = P[0, 0] * [1, 0, 1]
    np.testing.assert_allclose(dec.positions() @ Z_UP_TO_Y_UP.T, P[:-1] - start, atol=1e-9)


def test_default_contact_thresholds_are_anytops_rescaled():
    sk = toy_skeleton()
    k = at.anytop_scale(sk)
    assert k == pytest.approx(0.2 / at.HML_AVG_BONELEN)
    h, v = at._contact_thresholds(sk, 1.0, 20.0, None, None)
    assert h == pytest.approx(0.3 * k) and v == pytest.approx(0.002 * k**2)
    # In AnyTop units (scale = anytop_scale) at 20 fps they are AnyTop's constants.
    h, v = at._contact_thresholds(sk, k, 20.0, None, None)
    assert (h, v) == (pytest.approx(0.3), pytest.approx(0.002))
    _, v40 = at._contact_thresholds(sk, k, 40.0, None, None)
    assert v40 == pytest.approx(0.002 / 4)


# ---------------------------------------------------------------------- round trips


@pytest.mark.parametrize(
    ("asset", "clip"),
    [("fox", "Walk"), ("horse", "Walk"), ("bird", "Flap"), ("spider", "Walk"), ("snake", "Bite")],
)
def test_round_trip_bundled_gltf_clips(asset, clip):
    m = ap.load(f"examples/data/{asset}-animations.glb", clip=clip)[:30]
    f = at.encode(m)
    assert f.data.shape == (m.num_frames - 1, m.skeleton.num_joints, 13)
    assert_round_trip(m, f)


def test_round_trip_cmu_bvh_and_canonical_placement():
    m = ap.load("examples/data/cmu_01_01.bvh")[1000:1400:8]
    assert_round_trip(m, at.encode(m))
    f = at.encode(m, canonicalize=True)
    # Canonical features face +Z with the root at the origin in frame 0 …
    np.testing.assert_allclose(f.data[0, 0, 3:9], [1, 0, 0, 0, 1, 0], atol=1e-12)
    # … and decoding restores the original placement.
    assert_round_trip(m, f)
    # A bare array decodes to the clip moved to start at x = z = 0 (Y-up), as AnyTop.
    bare = at.decode(f.data, f.cond, skeleton=m.skeleton, scale=f.scale)
    p0 = m.positions()[0, 0]
    assert np.hypot(bare.root_pos[0, 0], bare.root_pos[0, 1]) < 1e-12
    assert bare.root_pos[0, 2] == pytest.approx(p0[2])


def test_round_trip_keep_last_frame_scale_and_translations():
    rng = np.random.default_rng(11)
    sk = random_skeleton(rng)
    m = random_motion(rng, sk, T=15)
    f = at.encode(m, drop_last=False, scale=0.25)
    assert f.num_frames == 15
    np.testing.assert_allclose(f.data[-1, :, 9:13], f.data[-2, :, 9:13])
    assert_round_trip(m, f)
    # Features in units of 0.25 m: positions are four times the metric ones.
    g = at.encode(m)
    np.testing.assert_allclose(f.data[:-1, :, :3], g.data[:, :, :3] * 4, atol=1e-12)
    # Per-frame translations: kept in the position slots, dropped on request.
    tr = np.broadcast_to(sk.offsets, (15, sk.num_joints, 3)) * (
        1 + 0.2 * np.sin(np.arange(15))[:, None, None]
    )
    mt = m.replace(translations=tr)
    assert_round_trip(mt, at.encode(mt))
    dropped = at.encode(mt, translations="drop")
    np.testing.assert_allclose(dropped.data, g.data, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    J=st.integers(2, 10),
    T=st.integers(2, 12),
    rest=st.booleans(),
)
def test_round_trip_property(seed, J, T, rest):
    rng = np.random.default_rng(seed)
    sk = random_skeleton(rng, J=J, rest=rest)
    m = random_motion(rng, sk, T=T)
    assert_round_trip(m, at.encode(m, canonicalize=bool(seed % 2)), tol=1e-8)


def test_decode_from_positions_alone_of_ric_data():
    # Positions alone (rotation slots destroyed) still give the original positions back.
    m = ap.load("examples/data/fox-animations.glb", clip="Run")[:20].replace(translations=None)
    f = at.encode(m)
    broken = f.data.copy()
    broken[:, 1:, 3:9] = (1, 0, 0, 0, 1, 0)
    d = at.decode(broken, f.cond, from_="positions", skeleton=m.skeleton)
    P = m.positions()[:-1]
    start = P[0, 0] * [1, 1, 0]
    np.testing.assert_allclose(d.positions(), P - start, atol=1e-8)


def test_decode_onto_cond_skeleton_and_chordal_mean():
    rng = np.random.default_rng(2)
    sk = random_skeleton(rng, J=10)
    m = random_motion(rng, sk)
    f = at.encode(m)
    d = at.decode(f.data, f.cond, scale=f.scale)  # no source skeleton: the cond's T-pose
    assert d.skeleton.names == sk.names and d.skeleton.rest_rotations is None
    P = m.positions()[:-1]
    np.testing.assert_allclose(d.positions(), P - P[0, 0] * [1, 1, 0], atol=1e-9)
    # A branch joint's rotation is the mean of its children's slots: perturbing one
    # copy of it moves the decoded rotation by a fraction of the perturbation only.
    branch = next(j for j in range(sk.num_joints) if len(sk.children[j]) >= 2)
    k = len(sk.children[branch])
    c = sk.children[branch][0]
    data = f.data.copy()
    R = at.sixd_to_matrix(data[:, c, 3:9])
    tilt = quat_to_matrix(axis_angle_to_quat([0.09, 0, 0]))
    data[:, c, 3:9] = np.concatenate(((R @ tilt)[..., :, 0], (R @ tilt)[..., :, 1]), -1)
    q0 = at.decode(f).rotations[:, branch]
    q1 = at.decode(data, f.cond, skeleton=sk).rotations[:, branch]
    moved = quat_angle(quat_mul(q1, quat_conj(q0)))
    np.testing.assert_allclose(moved, 0.09 / k, rtol=0.02)


# ---------------------------------------------------------------------- cond


def test_graph_distances_relations_and_chains_on_a_small_tree():
    #      0
    #     / \
    #    1   4
    #   / \   \
    #  2   3   5
    #          |
    #          6 - 7 - 8 - 9 - 10
    parents = [-1, 0, 1, 1, 0, 4, 5, 6, 7, 8, 9]
    rel, dist = at.joint_relations(parents)
    expect = np.array(
        [
            [0, 1, 2, 2, 1, 2, 3, 4, 5, 5, 5],
            [1, 0, 1, 1, 2, 3, 4, 5, 5, 5, 5],
            [2, 1, 0, 2, 3, 4, 5, 5, 5, 5, 5],
            [2, 1, 2, 0, 3, 4, 5, 5, 5, 5, 5],
            [1, 2, 3, 3, 0, 1, 2, 3, 4, 5, 5],
            [2, 3, 4, 4, 1, 0, 1, 2, 3, 4, 5],
            [3, 4, 5, 5, 2, 1, 0, 1, 2, 3, 4],
            [4, 5, 5, 5, 3, 2, 1, 0, 1, 2, 3],
            [5, 5, 5, 5, 4, 3, 2, 1, 0, 1, 2],
            [5, 5, 5, 5, 5, 4, 3, 2, 1, 0, 1],
            [5, 5, 5, 5, 5, 5, 4, 3, 2, 1, 0],
        ]
    )
    np.testing.assert_array_equal(dist, expect)
    _, unclipped = at.joint_relations(parents, max_path_len=100)
    assert unclipped[2, 10] == 9 and unclipped[3, 10] == 9
    e = at.EDGE_TYPES
    assert rel[0, 0] == e["self"] and rel[2, 2] == e["end_effector"]
    assert rel[1, 2] == e["child"] and rel[2, 1] == e["parent"]
    assert rel[2, 3] == e["sibling"] and rel[1, 4] == e["sibling"]
    assert rel[2, 4] == e["no_relation"] and rel[0, 5] == e["no_relation"]
    assert rel[10, 10] == e["end_effector"] and rel[9, 9] == e["self"]
    assert at.kinematic_chains(parents) == [[0, 4, 5, 6, 7, 8, 9, 10], [0, 1, 3], [1, 2]]
    assert at.kinematic_chains(parents, "l_first") == [[0, 1, 2], [1, 3], [0, 4, 5, 6, 7, 8, 9, 10]]


def test_feature_stats_groups_std_like_anytop():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 3, 13))
    d[:, :, 12] = 0
    d[::3, 2, 12] = 1
    mean, std = at.feature_stats(d)
    raw = d.std(axis=0)
    np.testing.assert_allclose(mean, d.mean(axis=0))
    np.testing.assert_allclose(std[0, 0:3], raw[0, 0:3].mean())
    np.testing.assert_allclose(std[0, 3:9], raw[0, 3:9].mean())
    np.testing.assert_allclose(std[1:, 9:12], raw[1:, 9:12].mean())
    np.testing.assert_allclose(std[1:, 0:3], raw[1:, 0:3].mean())
    assert std[2, 12] == pytest.approx(raw[2, 12])  # the one non-zero contact std
    assert std[0, 12] == 1.0 and std[1, 12] == 1.0  # zero stds become one


# ---------------------------------------------------------------------- normalisation


def test_normalize_denormalize_inverse_and_anytop_form():
    m = toy_motion()
    cond = at.make_cond(m.skeleton, [m], **TOY_OPTIONS)
    f = at.encode(m, cond=cond, **TOY_OPTIONS)
    n = at.normalize(f.data, cond)
    mean, std = cond["mean"], cond["std"]
    with np.errstate(divide="ignore", invalid="ignore"):
        np.testing.assert_allclose(n, np.nan_to_num((f.data - mean) / (std + 1e-6)))
    np.testing.assert_allclose(at.denormalize(n, cond), f.data, atol=1e-15)
    np.testing.assert_allclose(at.denormalize(n, cond, eps=0.0), n * std + mean)
    # Normalised frames of the toy have zero mean per joint and feature.
    np.testing.assert_allclose(n.mean(axis=0), 0, atol=1e-9)


def test_track_root_normalisation():
    pts = np.array([[[0.0, 0, 0], [2, 0, 0]], [[0, 2, 0], [2, 2, 0]]])  # mean (1, 1, 0)
    root = np.array([[1.0, 1, 0], [3, 1, 0]])
    out, stats = at.track_root_normalize(root, pts, eps=0.0)
    np.testing.assert_allclose(stats.mu, [1, 1, 0])
    assert stats.sigma == pytest.approx(np.sqrt(2.0))  # every point is √2 from the mean
    np.testing.assert_allclose(out, [[0, 0, 0], [2 / np.sqrt(2), 0, 0]])
    np.testing.assert_allclose(at.track_root_denormalize(out, stats), root)
    # Masked points do not count; eps stabilises.
    far = np.concatenate((pts, np.full((2, 1, 3), 100.0)), axis=1)
    mask = np.array([[True, True, False], [True, True, False]])
    out2, s2 = at.track_root_normalize(root, far, 1e-6, mask=mask)
    np.testing.assert_allclose(s2.mu, [1, 1, 0])
    np.testing.assert_allclose(out2, (root - s2.mu) / (np.sqrt(2) + 1e-6))
    np.testing.assert_allclose(at.track_root_denormalize(out2, s2), root)
    with pytest.raises(InputError):
        at.track_root_normalize(root, np.zeros((2, 2, 3)), eps=0.0)


def test_offset_normalisation():
    parents = [-1, 0, 1, 1]
    o = np.array([[5.0, 5, 5], [0, 1, 0], [0, 0, 2], [3, 0, 0]])
    p = np.array([[0.0, 0, 0], [0, 1.1, 0], [0, 1, 2], [3, 1, 0.5]])
    n = at.offset_normalize(p, o, parents)
    np.testing.assert_allclose(n[0], p[0])  # the root row passes through
    np.testing.assert_allclose(n[1], p[1] - o[1])  # parent is the root: its offset is 0
    np.testing.assert_allclose(n[2], p[2] - (o[2] + o[1]))
    np.testing.assert_allclose(n[3], p[3] - (o[3] + o[1]))
    batch = np.stack((p, p * 2))
    np.testing.assert_allclose(
        at.offset_denormalize(at.offset_normalize(batch, o, parents), o, parents), batch
    )


# ---------------------------------------------------------------------- files


def test_write_read_npy_and_cond_dict(tmp_path):
    m = ap.load("examples/data/bird-animations.glb", clip="Walk")[:20]
    path = ap.save(m, tmp_path / "Bird_walk_1.npy")
    cond_file = tmp_path / "cond.npy"
    raw = np.load(cond_file, allow_pickle=True).item()  # AnyTop's own way of reading it
    assert list(raw) == ["Bird"] and sorted(raw["Bird"]) == sorted(at.COND_KEYS)
    n = m.num_frames - 1
    assert np.load(path).shape == (n, m.skeleton.num_joints, 13)
    # A second character merges into the same cond.npy.
    fox = ap.load("examples/data/fox-animations.glb", clip="Walk")[:10]
    at.write_anytop(fox, tmp_path / "Fox_walk_2.npy")
    assert sorted(at.load_cond(cond_file)) == ["Bird", "Fox"]
    back = ap.load(path)
    f = at.encode(m)
    expect = at.decode(f.data, f.cond)  # a file keeps no placement: starts at x = z = 0
    np.testing.assert_allclose(back.positions(), expect.positions(), atol=1e-12)
    assert back.skeleton.source.format == "anytop" and back.skeleton.source.up == "Y"
    # Onto the bird's own skeleton the file reproduces the clip (without its
    # translation channels, which the rotation slots do not carry), moved to start at
    # the origin horizontally.
    on_bird = at.read_anytop(path, skeleton=m.skeleton)
    ref = m.replace(translations=None)[:n].positions()
    ref -= ref[0, 0] * [1, 1, 0]
    np.testing.assert_allclose(on_bird.positions(), ref, atol=1e-9)
    # fps and scale through act_phys.load.
    half = ap.load(path, fps=10.0, scale=0.5)
    assert half.fps == 10.0
    np.testing.assert_allclose(half.positions(), back.positions() * 0.5, atol=1e-12)


def test_read_normalised_and_model_layout(tmp_path):
    cond = at.load_cond(DATA / "cond.npy")
    golden = np.load(DATA / "Toy_walk_1.npy")
    ref = at.read_anytop(DATA / "Toy_walk_1.npy")
    # Normalised features are recognised (their 6D columns are not unit vectors).
    norm = at.normalize(golden, cond["Toy"])
    np.save(tmp_path / "pred.npy", norm)
    got = at.read_anytop(tmp_path / "pred.npy", cond=cond, object_type="Toy")
    np.testing.assert_allclose(got.positions(), ref.positions(), atol=1e-12)
    # A network's raw output (6D columns only nearly unit) is read as unnormalised.
    fox = ap.load("examples/data/fox-animations.glb", clip="Run")[:20]
    f = at.encode(fox)
    noisy = f.data + np.random.default_rng(0).normal(scale=0.05, size=f.data.shape)
    np.save(tmp_path / "Fox_gen.npy", noisy)
    auto = at.read_anytop(tmp_path / "Fox_gen.npy", cond=f.cond)
    plain = at.decode(noisy, f.cond, fps=20.0)
    np.testing.assert_allclose(auto.positions(), plain.positions(), atol=1e-12)
    # The model's (J, 13, N) layout.
    np.save(tmp_path / "Toy_x.npy", np.transpose(golden, (1, 2, 0)))
    got = at.read_anytop(tmp_path / "Toy_x.npy", cond_path=DATA / "cond.npy")
    np.testing.assert_allclose(got.positions(), ref.positions(), atol=1e-15)


def test_file_errors(tmp_path):
    np.save(tmp_path / "Toy_a.npy", np.zeros((4, 2, 13)))
    with pytest.raises(FormatError, match=r"cond\.npy"):
        at.read_anytop(tmp_path / "Toy_a.npy")
    np.save(tmp_path / "bad.npy", np.zeros((4, 2, 12)))
    with pytest.raises(FormatError, match=r"\(N, J, 13\)"):
        at.read_anytop(tmp_path / "bad.npy", cond_path=DATA / "cond.npy")
    np.save(tmp_path / "Cat_a.npy", np.zeros((4, 2, 13)))
    with pytest.raises(FormatError, match="object type"):
        at.read_anytop(tmp_path / "Cat_a.npy", cond_path=DATA / "cond.npy", object_type="Cat")
    np.save(tmp_path / "Toy_b.npy", np.zeros((4, 3, 13)))
    with pytest.raises(FormatError, match="joints"):
        at.read_anytop(tmp_path / "Toy_b.npy", cond_path=DATA / "cond.npy")
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(FormatError):
        at.read_anytop(tmp_path / "junk.npy", cond_path=DATA / "cond.npy")
    with pytest.raises(ap.MotionError, match="2 frames"):
        at.encode(toy_motion()[:1])
    with pytest.raises(InputError, match="face_joints"):
        at.encode(toy_motion(), face_joints=["hips", "toe"])
