"""Synthetic tracks (the ACT protocol): on-surface positions, prior, noise, visibility,
dropout, distractors, storage and the ``act-phys tracks`` command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from act_phys.asset import SkinnedAsset
from act_phys.cli import main
from act_phys.errors import InputError
from act_phys.motion import Motion
from act_phys.rotations import axis_angle_to_quat, quat_mul
from act_phys.skeleton import Skeleton
from act_phys.synthetic_tracks import (
    Camera,
    DropoutSpec,
    load_synthetic,
    point_visibility,
    save_synthetic,
    synthesize_tracks,
)

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"

# ---------------------------------------------------------------------------- assets


def tube(radius=0.05, height=0.9, rings=19, seg=16) -> trimesh.Trimesh:
    """A closed cylinder along +Z, outward (counter-clockwise) winding."""
    z = np.linspace(0, height, rings)
    a = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    V = np.array([[radius * np.cos(t), radius * np.sin(t), zz] for zz in z for t in a])
    F = []
    for r in range(rings - 1):
        for s in range(seg):
            i0, i1 = r * seg + s, r * seg + (s + 1) % seg
            F += [[i0, i1, i1 + seg], [i0, i1 + seg, i0 + seg]]
    bottom, top = len(V), len(V) + 1
    V = np.vstack([V, [0, 0, 0], [0, 0, height]])
    last = (rings - 1) * seg
    for s in range(seg):
        F.append([bottom, (s + 1) % seg, s])
        F.append([top, last + s, last + (s + 1) % seg])
    return trimesh.Trimesh(V, np.array(F), process=False)


def inverse_bind(sk: Skeleton) -> np.ndarray:
    R, p = sk.rest_transforms()
    M = np.zeros((sk.num_joints, 4, 4))
    M[:, :3, :3], M[:, :3, 3], M[:, 3, 3] = R, p, 1.0
    return np.linalg.inv(M)


@pytest.fixture(scope="module")
def chain_asset() -> SkinnedAsset:
    """A tube skinned to a 3-joint chain (non-identity rest rotation on the middle joint),
    with a 12-frame clip bending every joint and moving the root."""
    rest = np.tile([1.0, 0, 0, 0], (3, 1))
    rest[1] = axis_angle_to_quat([0, 0, 0.5])
    sk = Skeleton(
        ("root", "mid", "tip"),
        np.array([-1, 0, 1]),
        np.array([[0, 0, 0], [0, 0, 0.3], [0, 0, 0.3]]),
        rest_rotations=rest,
    )
    mesh = tube()
    z = mesh.vertices[:, 2]
    W = np.maximum(0, 1 - np.abs(z[:, None] - np.array([0.15, 0.45, 0.75])) / 0.3)
    W[z < 0.15, 0] = 1
    W[z > 0.75, 2] = 1
    W /= W.sum(1, keepdims=True)
    joints = np.argsort(-W, 1)[:, :2]
    w = np.take_along_axis(W, joints, 1)
    joints = np.where(w > 0, joints, -1)
    w = w / w.sum(1, keepdims=True)
    T = 12
    t = np.linspace(0, 1, T)
    rot = np.empty((T, 3, 4))
    rot[:, 0] = axis_angle_to_quat(np.outer(0.3 * t, [0, 0, 1]))
    rot[:, 1] = quat_mul(rest[1], axis_angle_to_quat(np.outer(0.8 * np.sin(3 * t), [1, 0, 0])))
    rot[:, 2] = axis_angle_to_quat(np.outer(0.6 * t, [0, 1, 0]))
    m = Motion(sk, 30.0, np.column_stack([0.1 * t, 0 * t, 0.05 * t]), rot, name="bend")
    return SkinnedAsset(sk, mesh, joints, w, inverse_bind(sk), {"bend": m})


def quad(x0, x1, z0, z1, y, n=4, facing=-1):
    """An n×n grid of triangles in the plane y = const, normal along ``facing`` * Y."""
    xs, zs = np.linspace(x0, x1, n + 1), np.linspace(z0, z1, n + 1)
    V = np.array([[x, y, zz] for zz in zs for x in xs])
    F = []
    for i in range(n):
        for j in range(n):
            a, b = i * (n + 1) + j, i * (n + 1) + j + 1
            c, d = a + n + 1, b + n + 1
            # (b - a) x (c - a) = +X x +Z = -Y: counter-clockwise seen from -Y.
            F += [[a, b, c], [b, d, c]] if facing < 0 else [[a, c, b], [b, c, d]]
    return V, np.array(F)


@pytest.fixture(scope="module")
def occluder_asset() -> SkinnedAsset:
    """A static scene seen from -Y: a small plate at y = 0 in front of a large back plate
    at y = 1, and a third plate at y = 1 (x > 2) facing away from the camera."""
    parts = [
        quad(-0.2, 0.2, -0.2, 0.2, 0.0),
        quad(-1.0, 1.0, -1.0, 1.0, 1.0, n=8),
        quad(2.0, 2.5, -0.3, 0.3, 1.0, facing=+1),
    ]
    V, F, off = [], [], 0
    for v, f in parts:
        V.append(v)
        F.append(f + off)
        off += len(v)
    mesh = trimesh.Trimesh(np.vstack(V), np.vstack(F), process=False)
    sk = Skeleton(("root",), np.array([-1]), np.zeros((1, 3)))
    nv = len(mesh.vertices)
    m = Motion.rest(sk, frames=2)
    return SkinnedAsset(
        sk, mesh, np.zeros((nv, 1), int), np.ones((nv, 1)), inverse_bind(sk), {"still": m}
    )


def reference_skin(asset: SkinnedAsset, motion: Motion, vids: np.ndarray) -> np.ndarray:
    """Per-vertex LBS by explicit 4×4 matrices, frame by frame (independent of skin_points)."""
    R, p = motion.fk()
    out = np.zeros((motion.num_frames, len(vids), 3))
    for t in range(motion.num_frames):
        for i, v in enumerate(vids):
            x = np.append(asset.mesh.vertices[v], 1.0)
            for j, w in zip(asset.skin_joints[v], asset.skin_weights[v], strict=True):
                if j < 0:
                    continue
                M = np.eye(4)
                M[:3, :3], M[:3, 3] = R[t, j], p[t, j]
                out[t, i] += w * (M @ asset.inverse_bind[j] @ x)[:3]
    return out


# ---------------------------------------------------------------------------- surface and prior


def test_tracks_lie_on_animated_surface(chain_asset):
    m = chain_asset.clip()
    st = synthesize_tracks(chain_asset, m, n=300, seed=1, occlusion=False)
    vids = np.asarray(chain_asset.mesh.faces)[st.face_index]  # (K, 3)
    ref = reference_skin(chain_asset, m, vids.reshape(-1)).reshape(m.num_frames, -1, 3, 3)
    expected = np.einsum("ki,tkic->tkc", st.barycentric, ref)
    assert np.max(np.abs(st.gt_positions - expected)) < 1e-6
    np.testing.assert_array_equal(st.tracks.positions, st.gt_positions)  # no noise
    # And each point is on the animated mesh (closest-point distance), mid-clip.
    t = 7
    animated = trimesh.Trimesh(chain_asset.skin(m[t : t + 1])[0], chain_asset.mesh.faces)
    _, dist, _ = trimesh.proximity.closest_point(animated, st.gt_positions[t])
    assert dist.max() < 1e-6
    # Barycentrics are valid and the bind-pose points are on their faces.
    assert np.all(st.barycentric >= 0)
    np.testing.assert_allclose(st.barycentric.sum(1), 1.0, atol=1e-12)


def test_sampling_is_area_weighted(chain_asset):
    n = 4000
    st = synthesize_tracks(chain_asset, n=n, seed=2, occlusion=False)
    mesh = chain_asset.mesh
    # The caps' share of the samples matches their share of the area (binomial 4 sigma),
    # and so does each ring of side faces'.
    cap_faces = np.flatnonzero(np.abs(mesh.face_normals[:, 2]) > 0.5)
    share = mesh.area_faces[cap_faces].sum() / mesh.area
    got = np.isin(st.face_index, cap_faces).mean()
    assert abs(got - share) < 4 * np.sqrt(share * (1 - share) / n)
    counts = np.bincount(st.face_index, minlength=len(mesh.faces))
    first_ring = np.arange(32)  # 16 segments x 2 triangles: one ring of side faces
    share = mesh.area_faces[first_ring].sum() / mesh.area
    got = counts[first_ring].sum() / n
    assert abs(got - share) < 4 * np.sqrt(share * (1 - share) / n)
    # Uniform inside a triangle: mean barycentric is 1/3 per corner.
    np.testing.assert_allclose(st.barycentric.mean(0), 1 / 3, atol=0.02)


def test_prior_is_blended_weights_and_predicts_tracks(chain_asset):
    m = chain_asset.clip()
    st = synthesize_tracks(chain_asset, m, n=200, seed=3, occlusion=False)
    prior = st.skin_prior
    A = prior.routing_matrix()
    np.testing.assert_allclose(A.sum(1), 1.0, atol=1e-12)
    # Dense blend of the three vertices' weights, computed here independently.
    faces = np.asarray(chain_asset.mesh.faces)
    for k in range(0, 200, 17):
        dense = np.zeros(3)
        for b, v in zip(st.barycentric[k], faces[st.face_index[k]], strict=True):
            for j, w in zip(chain_asset.skin_joints[v], chain_asset.skin_weights[v], strict=True):
                if j >= 0:
                    dense[j] += b * w
        np.testing.assert_allclose(A[k], dense, atol=1e-12)
    assert not st.prior_truncated.any()  # at most 3 joints in this rig
    assert np.max(np.abs(prior.predict(m) - st.gt_positions)) < 1e-9
    # Truncating to one joint leaves an approximation, flagged where it matters.
    st1 = synthesize_tracks(chain_asset, m, n=200, seed=3, occlusion=False, max_influences=1)
    assert st1.prior_truncated.any()
    err = np.abs(st1.skin_prior.predict(m) - st1.gt_positions).max(axis=(0, 2))
    assert err[~st1.prior_truncated].max() < 1e-9 and err[st1.prior_truncated].max() > 1e-4


# ---------------------------------------------------------------------------- noise, seeds


def test_noise_std_and_seeded_determinism(chain_asset):
    a = synthesize_tracks(chain_asset, n=2000, seed=4, noise_mm=5.0, occlusion=False)
    err = a.tracks.positions - a.gt_positions
    assert abs(err.std() / 5e-3 - 1) < 0.1  # 72 000 samples per coordinate
    for c in range(3):
        assert abs(err[..., c].std() / 5e-3 - 1) < 0.1
    assert abs(err.mean()) < 1e-4
    b = synthesize_tracks(chain_asset, n=2000, seed=4, noise_mm=5.0, occlusion=False)
    np.testing.assert_array_equal(a.tracks.positions, b.tracks.positions)
    np.testing.assert_array_equal(a.skin_prior.anchors, b.skin_prior.anchors)
    c = synthesize_tracks(chain_asset, n=2000, seed=5, noise_mm=5.0, occlusion=False)
    assert not np.array_equal(a.face_index, c.face_index)
    # The noise stream is separate: other noise, same surface points.
    d = synthesize_tracks(chain_asset, n=2000, seed=4, noise_mm=1.0, occlusion=False)
    np.testing.assert_array_equal(a.face_index, d.face_index)
    np.testing.assert_array_equal(a.gt_positions, d.gt_positions)


# ---------------------------------------------------------------------------- visibility


def test_point_visibility_single_triangle():
    V = np.array([[-1.0, 0, -1], [1.0, 0, -1], [0.0, 0, 1]])  # normal -Y
    F = np.array([[0, 1, 2]])
    cam = Camera(np.array([0.0, -5, 0]), np.zeros(3))
    pts = np.array([[0, 1.0, 0], [0, -1.0, 0], [0, 1.0, 2.0], [0, 0.0, 0]])
    vis = point_visibility(V, F, pts, cam, point_faces=np.array([-1, -1, -1, 0]))
    # behind the triangle: hidden; in front: seen; above it: seen; on it, facing: seen.
    assert vis.tolist() == [False, True, True, True]
    flipped = point_visibility(V, F[:, ::-1], pts, cam, point_faces=np.array([-1, -1, -1, 0]))
    assert flipped.tolist() == [False, True, True, False]  # back-facing
    behind_cam = Camera(np.array([0.0, 5, 0]), np.array([0.0, 10, 0]))
    assert not point_visibility(V, F, pts, behind_cam).any()  # all behind the camera


def test_occluder_scene(occluder_asset):
    cam = Camera(np.array([0.0, -4.0, 0.0]), np.array([0.5, 1.0, 0.0]), fov=np.deg2rad(60))
    st = synthesize_tracks(occluder_asset, n=1500, seed=6, camera=cam)
    X = st.gt_positions[0]
    vis = st.tracks.visibility[0]
    front = np.abs(X[:, 1]) < 1e-9
    back = (np.abs(X[:, 1] - 1) < 1e-9) & (X[:, 0] <= 1.0 + 1e-9)
    away = X[:, 0] >= 2.0 - 1e-9
    # Back-plate points: hidden iff the camera→point segment crosses the small plate.
    s = (0.0 - cam.position[1]) / (X[:, 1] - cam.position[1])
    hit = cam.position + s[:, None] * (X - cam.position)
    inside = (np.abs(hit[:, 0]) < 0.2) & (np.abs(hit[:, 2]) < 0.2)
    edge = (np.abs(np.abs(hit[:, 0]) - 0.2) < 1e-6) | (np.abs(np.abs(hit[:, 2]) - 0.2) < 1e-6)
    shadowed = back & inside & ~edge
    lit = back & ~inside & ~edge
    assert shadowed.sum() > 10 and lit.sum() > 100 and front.sum() > 10 and away.sum() > 10
    assert np.all(vis[shadowed] == 0)
    assert np.all(vis[lit] == 1)
    assert np.all(vis[front] == 1)
    assert np.all(vis[away] == 0)  # facing away from the camera
    np.testing.assert_array_equal(st.tracks.visibility[1], vis)  # static scene


def test_visibility_matches_trimesh_ray_casting(chain_asset):
    """The culled Möller–Trumbore against trimesh's ray–triangle intersector."""
    m = chain_asset.clip()
    cam = Camera(np.array([0.6, -1.5, 0.8]), np.array([0.0, 0.0, 0.4]))
    st = synthesize_tracks(chain_asset, m, n=400, seed=7, camera=cam)
    for t in (0, 6, 11):
        mesh = trimesh.Trimesh(chain_asset.skin(m[t : t + 1])[0], chain_asset.mesh.faces)
        X = st.gt_positions[t]
        d = X - cam.position
        dist = np.linalg.norm(d, axis=1)
        loc, ray, tri = mesh.ray.intersects_location(
            np.broadcast_to(cam.position, X.shape), d / dist[:, None], multiple_hits=True
        )
        hd = np.linalg.norm(loc - cam.position, axis=1)
        blocked = np.zeros(len(X), bool)
        np.logical_or.at(blocked, ray, (tri != st.face_index[ray]) & (hd < dist[ray] * (1 - 1e-6)))
        normals = mesh.face_normals[st.face_index]
        facing = np.einsum("ij,ij->i", normals, cam.position - X) > 0
        ref = facing & ~blocked & cam.in_view(X)
        assert 0.2 < ref.mean() < 0.8
        agree = (ref == (st.tracks.visibility[t] > 0)).mean()
        assert agree >= 0.995  # grazing rays may differ between the two intersectors


def test_occlusion_stride_holds_visibility(chain_asset):
    m = chain_asset.clip()
    full = synthesize_tracks(chain_asset, m, n=100, seed=8)
    strided = synthesize_tracks(chain_asset, m, n=100, seed=8, occlusion_stride=4)
    for t in range(m.num_frames):
        np.testing.assert_array_equal(
            strided.tracks.visibility[t], full.tracks.visibility[t - t % 4]
        )
    assert not np.array_equal(strided.tracks.visibility, full.tracks.visibility)


def test_camera_fit_and_views():
    cam = Camera.fit(np.array([-1.0, -1, 0]), np.array([1.0, 1, 2]), "front")
    np.testing.assert_allclose(cam.target, [0, 0, 1])
    assert cam.position[1] < -1 and abs(cam.position[0]) < 1e-12
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [0, 2])).reshape(3, -1).T
    assert cam.in_view(corners).all()
    side = Camera.fit(np.zeros(3), np.ones(3), "side")
    assert side.position[0] > 1
    np.testing.assert_allclose(Camera.from_array(cam.to_array()).position, cam.position)
    with pytest.raises(InputError, match="unknown camera view"):
        Camera.fit(np.zeros(3), np.ones(3), "above")
    with pytest.raises(InputError, match="coincide"):
        Camera(np.zeros(3), np.zeros(3))


# ---------------------------------------------------------------------------- dropout, distractors


def test_dropout_segments():
    spec = DropoutSpec(0.2, min_frames=5, max_frames=15)
    mask = spec.mask(300, 40, np.random.default_rng(9))
    np.testing.assert_array_equal(mask.sum(0), 60)  # exactly round(0.2 * 300) per track
    for k in range(40):
        col = np.concatenate(([0], mask[:, k].astype(int), [0]))
        starts, stops = np.flatnonzero(np.diff(col) == 1), np.flatnonzero(np.diff(col) == -1)
        short = (stops - starts < 5) & (stops < 300)
        assert short.sum() <= 1  # only the trimmed last segment, or one cut by the clip end
    with pytest.raises(InputError):
        DropoutSpec(1.5)


def test_dropout_and_distractors_in_tracks(chain_asset):
    m = chain_asset.clip()
    st = synthesize_tracks(
        chain_asset, m, n=150, seed=10, dropout=DropoutSpec(0.25, 2, 4), distractors=12
    )
    K = 162
    assert st.tracks.num_tracks == K and st.is_distractor.sum() == 12
    assert st.tracks.valid.all()  # a method is not told
    assert not st.is_distractor[-12:].all()  # shuffled in
    assert np.all(st.tracks.visibility[st.dropout] == 0)
    np.testing.assert_array_equal(st.dropout.sum(0), 3)  # round(0.25 * 12)
    d = st.is_distractor
    assert np.all(st.face_index[d] == -1) and np.all(st.face_index[~d] >= 0)
    np.testing.assert_array_equal(st.skin_prior.joints[d, 0], 0)
    np.testing.assert_array_equal(st.skin_prior.weights[d, 0], 1.0)
    # Distractors stay in the clip's animated bounding box and move.
    verts = chain_asset.skin(m).reshape(-1, 3)
    g = st.gt_positions[:, d]
    assert np.all(g >= verts.min(0) - 1e-12) and np.all(g <= verts.max(0) + 1e-12)
    assert np.linalg.norm(np.diff(g, axis=0), axis=-1).mean() > 1e-4
    # Their anchor is the first position in the root frame.
    pred0 = st.skin_prior.select(d).predict(m[0:1])[0]
    np.testing.assert_allclose(pred0, g[0], atol=1e-12)
    # Surface tracks are still predicted exactly by the prior.
    assert np.abs(st.skin_prior.select(~d).predict(m) - st.gt_positions[:, ~d]).max() < 1e-9


def test_mask_invisible_and_storage(chain_asset, tmp_path):
    st = synthesize_tracks(
        chain_asset, n=80, seed=11, noise_mm=2, dropout=0.3, distractors=3, mask_invisible=True
    )
    hidden = st.tracks.visibility == 0
    assert hidden.any()
    assert np.all(np.isnan(st.tracks.positions[hidden]))
    assert np.all(np.isfinite(st.tracks.positions[~hidden]))
    path = save_synthetic(tmp_path / "s.npz", st, meta={"clip": "bend", "seed": 11})
    back = load_synthetic(path)
    np.testing.assert_array_equal(back.tracks.positions, st.tracks.positions)
    np.testing.assert_array_equal(back.skin_prior.anchors, st.skin_prior.anchors)
    for name in ("gt_positions", "is_distractor", "face_index", "barycentric", "dropout"):
        np.testing.assert_array_equal(getattr(back, name), getattr(st, name))
    np.testing.assert_array_equal(back.camera.to_array(), st.camera.to_array())


def test_input_errors(chain_asset):
    with pytest.raises(InputError, match="no clip"):
        synthesize_tracks(chain_asset, "walk")
    with pytest.raises(InputError, match="noise_mm"):
        synthesize_tracks(chain_asset, noise_mm=-1)
    with pytest.raises(InputError, match="n must be"):
        synthesize_tracks(chain_asset, n=0)


# ---------------------------------------------------------------------------- bundled asset + CLI


def test_cli_argument_parsing():
    from act_phys.cli.tracks import parse_camera, parse_frames

    lo, hi = np.zeros(3), np.array([1.0, 2.0, 3.0])
    cam = parse_camera("0.5,-4,1", lo, hi)
    np.testing.assert_allclose(cam.position, [0.5, -4, 1])
    np.testing.assert_allclose(cam.target, [0.5, 1.0, 1.5])
    assert parse_camera("none", lo, hi) is None
    assert parse_camera("front", lo, hi).position[1] < 0
    with pytest.raises(InputError, match="--camera"):
        parse_camera("1,2", lo, hi)
    assert parse_frames("2:5", 10) == slice(2, 5)
    assert parse_frames(":3", 10) == slice(None, 3)
    with pytest.raises(InputError, match="selects no frame"):
        parse_frames("20:30", 10)
    with pytest.raises(InputError, match="START:STOP"):
        parse_frames("abc", 10)


def test_cli_on_bundled_fox(tmp_path, capsys):
    out = tmp_path / "fox.npz"
    code = main(
        [
            "tracks",
            str(DATA / "fox-animations.glb"),
            "--clip",
            "Walk",
            "-o",
            str(out),
            "--n",
            "128",
            "--frames",
            "0:4",
            "--noise-mm",
            "0",
            "--distractors",
            "4",
            "--camera",
            "side",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "132 (128 surface + 4 distractors)" in text and "mean" in text
    st = load_synthetic(out)
    assert st.tracks.num_frames == 4 and st.tracks.num_tracks == 132
    from act_phys import load_asset

    asset = load_asset(DATA / "fox-animations.glb")
    m = asset.clip("Walk")[0:4]
    surf = ~st.is_distractor
    vids = np.asarray(asset.mesh.faces)[st.face_index[surf]]
    sk = asset.skin(m, vids.reshape(-1)).reshape(4, -1, 3, 3)
    on_surface = np.einsum("ki,tkic->tkc", st.barycentric[surf], sk)
    assert np.abs(on_surface - st.gt_positions[:, surf]).max() < 1e-6
    assert 0.2 < st.tracks.mean_visibility() < 0.8
    assert main(["tracks", str(DATA / "fox-animations.glb"), "-o", str(tmp_path / "x.txt")]) == 2
