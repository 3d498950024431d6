"""Track fidelity and ground-truth errors: exact tracks, known offsets, known transforms."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from act_phys.checks import track_fidelity as tf
from act_phys.checks.base import CheckContext
from act_phys.errors import InputError
from act_phys.tracks import SkinPrior, Tracks

FPS = 30.0
RNG = np.random.default_rng(0)
# three joints: pelvis (free), thigh (ball), shin (ball); four tracks, two joints each
JOINTS = np.array([[0, 1], [1, 2], [2, -1], [1, 0]])
WEIGHTS = np.array([[0.7, 0.3], [0.5, 0.5], [1.0, 0.0], [0.9, 0.1]])
ANCHORS = RNG.normal(scale=0.05, size=(4, 2, 3))


def leg_model() -> tuple[mujoco.MjModel, list[int]]:
    """A leg whose bodies carry one site per (track, slot) at that slot's anchor, so
    MuJoCo itself computes the points the prior blends."""
    spec = mujoco.MjSpec()
    pelvis = spec.worldbody.add_body(name="pelvis", pos=[0, 0, 1])
    pelvis.add_freejoint()
    thigh = pelvis.add_body(name="thigh", pos=[0.1, 0, -0.1], quat=[0.9, 0.1, 0.3, 0.0])
    thigh.add_joint(type=mujoco.mjtJoint.mjJNT_BALL)
    shin = thigh.add_body(name="shin", pos=[0, 0, -0.4])
    shin.add_joint(type=mujoco.mjtJoint.mjJNT_BALL)
    bodies = [pelvis, thigh, shin]
    for b in bodies:
        b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0, 0])
    for k in range(4):
        for s in range(2):
            if JOINTS[k, s] >= 0:
                bodies[JOINTS[k, s]].add_site(name=f"t{k}s{s}", pos=ANCHORS[k, s])
    m = spec.compile()
    return m, [m.body(n).id for n in ("pelvis", "thigh", "shin")]


def random_qpos(m: mujoco.MjModel, T: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(T) / FPS
    q = np.tile(m.qpos0, (T, 1))
    q[:, :3] = np.array([0, 0, 1.0]) + np.outer(t, [0.5, 0.1, 0.0])
    for adr in (3, 7, 11):
        rv = np.outer(np.sin(2 * np.pi * 0.8 * t), rng.normal(size=3)) * 0.6
        q[:, adr : adr + 4] = Rotation.from_rotvec(rv).as_quat(scalar_first=True)
    return q


def site_tracks(m: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """(T, 4, 3) the prior's blend of the MuJoCo site positions (independent of the
    check's body-frame arithmetic)."""
    d = mujoco.MjData(m)
    out = np.zeros((q.shape[0], 4, 3))
    for t in range(q.shape[0]):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        for k in range(4):
            for s in range(2):
                if JOINTS[k, s] >= 0:
                    out[t, k] += WEIGHTS[k, s] * d.site(f"t{k}s{s}").xpos
    return out


@pytest.fixture(scope="module")
def scene():
    m, bids = leg_model()
    q = random_qpos(m, 40)
    skin = SkinPrior(JOINTS, WEIGHTS, 3, ANCHORS)
    return m, bids, q, skin, site_tracks(m, q)


def test_exact_tracks_have_no_error(scene):
    m, bids, q, skin, x = scene
    r = tf.run(CheckContext(m, q, FPS), Tracks(x, fps=FPS), skin, body_ids=bids)
    assert r.summary["track_error_max_mm"] < 1e-9
    assert r.summary["tracks_observed"] == 4 and r.summary["observed_frac"] == 1.0
    np.testing.assert_allclose(r.series["predicted"], x, atol=1e-12)


def test_known_offset_on_visible_tracks_only(scene):
    m, bids, q, skin, x = scene
    T = q.shape[0]
    d = 0.012  # 12 mm along a random direction per entry
    u = RNG.normal(size=x.shape)
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    y = x + d * u
    vis = np.ones((T, 4))
    vis[5:15, 2] = 0.0  # track 2 hidden for 10 frames, and far off (NaN) there
    y[5:15, 2] = np.nan
    y[:, 3] += 5.0  # track 3 is invalid: its 5 m error must not count
    tracks = Tracks(y, vis, valid=[True, True, True, False], fps=FPS)
    r = tf.run(CheckContext(m, q, FPS), tracks, skin, body_ids=bids)
    assert r.summary["track_error_mm"] == pytest.approx(12.0, rel=1e-9)
    assert r.summary["track_error_max_mm"] == pytest.approx(12.0, rel=1e-9)
    assert r.summary["tracks_observed"] == 3
    assert r.summary["observed_frac"] == pytest.approx((3 * T - 10) / (3 * T))
    assert np.isnan(r.series["error_mm"][5:15, 2]).all()
    np.testing.assert_allclose(r.series["track_error_mm"], 12.0, rtol=1e-9)
    assert r.details["per_track_mm"][3] is None
    assert r.summary["track_error_scale"] == pytest.approx(0.012 / CheckContext(m, q, FPS).scale)


def test_visibility_weights_the_mean(scene):
    m, bids, q, skin, x = scene
    y = x.copy()
    y[:, 0, 0] += 0.010  # track 0 off by 10 mm, fully visible
    y[:, 1, 1] += 0.040  # track 1 off by 40 mm, visibility 0.25
    vis = np.ones((q.shape[0], 4))
    vis[:, 1] = 0.25
    r = tf.run(CheckContext(m, q, FPS), Tracks(y, vis, fps=FPS), skin, body_ids=bids)
    # (1 * 10 + 0.25 * 40 + 1 * 0 + 1 * 0) / (1 + 0.25 + 1 + 1)
    assert r.summary["track_error_mm"] == pytest.approx(20.0 / 3.25, rel=1e-9)
    np.testing.assert_allclose(r.details["per_track_mm"][:2], [10.0, 40.0], rtol=1e-9)
    assert next(iter(r.details["worst_tracks"])) == "track1"


def test_track_input_errors(scene):
    m, bids, q, skin, x = scene
    ctx = CheckContext(m, q, FPS)
    with pytest.raises(InputError, match="frames"):
        tf.run(ctx, Tracks(x[:-1], fps=FPS), skin, body_ids=bids)
    with pytest.raises(InputError, match="fps"):
        tf.run(ctx, Tracks(x, fps=25.0), skin, body_ids=bids)
    with pytest.raises(InputError, match="one body per joint"):
        tf.run(ctx, Tracks(x, fps=FPS), skin, body_ids=bids[:2])
    with pytest.raises(InputError, match="not a body"):
        tf.run(ctx, Tracks(x, fps=FPS), skin, body_ids=[1, 2, 99])
    with pytest.raises(InputError, match="anchors"):
        tf.run(ctx, Tracks(x, fps=FPS), SkinPrior(JOINTS, WEIGHTS, 3), body_ids=bids)


# ------------------------------------------------------------------ ground truth


def test_translated_copy(scene):
    m, bids, q, _, _ = scene
    ctx = CheckContext(m, q, FPS)
    c = np.array([0.03, -0.04, 0.12])
    r = tf.run_gt(ctx, gt_positions=ctx.xpos[:, bids] + c, body_ids=bids)
    assert r.summary["mpjpe_mm"] == pytest.approx(1000 * np.linalg.norm(c), rel=1e-12)
    assert r.summary["mpjpe_root_mm"] < 1e-9
    assert r.summary["pa_mpjpe_mm"] < 1e-9
    assert r.summary["accel_error_mm_s2"] < 1e-6
    # the same through a ground-truth qpos on the model
    gq = q.copy()
    gq[:, :3] += c
    r2 = tf.run_gt(ctx, gt_qpos=gq, body_ids=bids)
    assert r2.summary["mpjpe_mm"] == pytest.approx(1000 * np.linalg.norm(c), rel=1e-9)
    assert r2.details["columns"]["joint_error_mm"] == ["pelvis", "thigh", "shin"]


def test_rotated_scaled_copy_aligns():
    rng = np.random.default_rng(4)
    T, J = 25, 15
    P = rng.normal(size=(T, J, 3))
    R = Rotation.random(T, random_state=5).as_matrix()
    s = rng.uniform(0.5, 2.0, size=T)
    t = rng.normal(size=(T, 1, 3))
    G = s[:, None, None] * np.einsum("tij,tkj->tki", R, P) + t
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="b")
    b.add_freejoint()
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    m = spec.compile()
    ctx = CheckContext(m, np.tile(m.qpos0, (T, 1)), FPS)
    r = tf.run_gt(ctx, gt_positions=G, positions=P)
    assert r.summary["pa_mpjpe_mm"] < 1e-9
    assert r.summary["mpjpe_mm"] > 100
    # a reflection is not a rotation: a mirrored copy does not align to zero
    r2 = tf.run_gt(ctx, gt_positions=G * [1, 1, -1], positions=P)
    assert r2.summary["pa_mpjpe_mm"] > 10


def test_acceleration_error_of_a_quadratic_drift(scene):
    m, bids, q, _, _ = scene
    ctx = CheckContext(m, q, FPS)
    a = np.array([0.5, -1.0, 2.0])  # m/s^2
    t = np.arange(q.shape[0]) / FPS
    G = ctx.xpos[:, bids] + 0.5 * t[:, None, None] ** 2 * a
    r = tf.run_gt(ctx, gt_positions=G, body_ids=bids)
    assert r.summary["accel_error_mm_s2"] == pytest.approx(1000 * np.linalg.norm(a), rel=1e-9)
    assert np.isnan(r.series["accel_error_mm_s2"][[0, -1]]).all()


def test_gt_input_errors(scene):
    m, bids, q, _, _ = scene
    ctx = CheckContext(m, q, FPS)
    with pytest.raises(InputError, match="exactly one"):
        tf.run_gt(ctx)
    with pytest.raises(InputError, match="expected"):
        tf.run_gt(ctx, gt_positions=np.zeros((q.shape[0], 2, 3)), body_ids=bids)
    with pytest.raises(InputError, match="gt_qpos"):
        tf.run_gt(ctx, gt_qpos=q[:-1], body_ids=bids)


def test_matches_skin_prior_predict_on_built_model():
    """On a model from mjcf.build the body frames are the skeleton's joint frames: the
    check's prediction equals SkinPrior.predict(motion) (pure numpy FK)."""
    mjcf = pytest.importorskip("mjcf")
    from act_phys.io import load

    mot = load("examples/data/cmu_01_01.bvh").slice(1, 60, 4)
    built = mjcf.build(mot.skeleton, motions=[mot])
    m, jm = built.model, built.joint_map
    J, K = mot.skeleton.num_joints, 40
    rng = np.random.default_rng(2)
    joints = np.stack([rng.choice(J, 3, replace=False) for _ in range(K)])
    skin = SkinPrior.normalized(
        joints, rng.random((K, 3)), J, rng.normal(scale=0.05, size=(K, 3, 3))
    )
    x = skin.predict(mot)
    ctx = CheckContext(m, jm.to_qpos(mot), mot.fps)
    r = tf.run(ctx, Tracks(x, fps=mot.fps), skin, body_ids=jm.body_ids(m))
    assert r.summary["track_error_max_mm"] < 1e-9
    # and the ground-truth errors of the motion against its own FK are zero
    g = tf.run_gt(ctx, gt_positions=mot.positions(), body_ids=jm.body_ids(m))
    assert g.summary["mpjpe_mm"] < 1e-9
