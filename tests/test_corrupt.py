"""Tests for act_phys.corrupt: every artifact's labels are exact on a hand-built capsule
biped, checked against MuJoCo itself (mj_geomDistance to the floor plane, mj_collision,
joint ranges, FK of the dragged foot), plus seeds, JSON round trips, errors and the CLI.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

import act_phys
from act_phys.cli import main
from act_phys.corrupt import ARTIFACTS, Labels, envelope, inject, inject_motion
from act_phys.errors import FormatError, InputError

FPS = 30.0
T = 40
_J = mujoco.mjtJoint
_G = mujoco.mjtGeom
_LIM = mujoco.mjtLimited.mjLIMITED_TRUE
BEND = float(np.arccos(0.75 / 0.8))  # knee bend that puts the pelvis 5 cm below leg length


def _biped() -> mujoco.MjModel:
    """Capsule biped: free pelvis with a torso capsule, legs (ball hip, limited ball knee,
    ball ankle, horizontal foot capsule), arms (ball shoulder, limited hinge elbow, ball
    wrist, sphere hand); a floor plane at z = 0."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    wb = spec.worldbody
    wb.add_geom(name="floor", type=_G.mjGEOM_PLANE, size=[5, 5, 0.1])
    pel = wb.add_body(name="pelvis", pos=[0, 0, 0.85])
    pel.add_freejoint(name="root")
    pel.add_geom(
        name="torso", type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, 0.5], size=[0.1, 0, 0]
    )
    for side, y in (("l", 0.1), ("r", -0.1)):
        th = pel.add_body(name=f"thigh_{side}", pos=[0, y, 0])
        th.add_joint(name=f"hip_{side}", type=_J.mjJNT_BALL)
        th.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.4], size=[0.05, 0, 0])
        sh = th.add_body(name=f"shin_{side}", pos=[0, 0, -0.4])
        sh.add_joint(name=f"knee_{side}", type=_J.mjJNT_BALL, limited=_LIM, range=[0, 2.0])
        sh.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.4], size=[0.04, 0, 0])
        ft = sh.add_body(name=f"foot_{side}", pos=[0, 0, -0.4])
        ft.add_joint(name=f"ankle_{side}", type=_J.mjJNT_BALL)
        ft.add_geom(
            name=f"foot_{side}",
            type=_G.mjGEOM_CAPSULE,
            fromto=[-0.05, 0, 0, 0.15, 0, 0],
            size=[0.05, 0, 0],
        )
        ua = pel.add_body(name=f"uarm_{side}", pos=[0, 2 * y, 0.45])
        ua.add_joint(name=f"shoulder_{side}", type=_J.mjJNT_BALL)
        ua.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.3], size=[0.04, 0, 0])
        fa = ua.add_body(name=f"farm_{side}", pos=[0, 0, -0.3])
        fa.add_joint(
            name=f"elbow_{side}", type=_J.mjJNT_HINGE, axis=[0, 1, 0], limited=_LIM, range=[-2, 0.1]
        )
        fa.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.25], size=[0.035, 0, 0])
        ha = fa.add_body(name=f"hand_{side}", pos=[0, 0, -0.25])
        ha.add_joint(name=f"wrist_{side}", type=_J.mjJNT_BALL)
        ha.add_geom(name=f"hand_{side}", type=_G.mjGEOM_SPHERE, size=[0.04, 0, 0])
    return spec.compile()


def _adr(m: mujoco.MjModel, joint: str) -> int:
    return int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)])


def _clip(m: mujoco.MjModel) -> np.ndarray:
    """Standing on bent knees (both feet flat on the floor, clearance exactly 0), the
    left foot lifted in frames 22..31, the left elbow swinging."""
    q = np.tile(m.qpos0, (T, 1))
    t = np.arange(T)
    lift = np.where((t >= 22) & (t < 32), np.sin(np.pi * (t - 21) / 11) ** 2, 0.0) * 0.5
    q[:, 2] -= 0.05

    def ball(joint: str, angle: np.ndarray) -> None:
        a = _adr(m, joint)
        q[:, a] = np.cos(angle / 2)
        q[:, a + 2] = np.sin(angle / 2)  # about y

    for side, extra in (("l", lift), ("r", 0 * lift)):
        ball(f"hip_{side}", -(BEND + extra))
        ball(f"knee_{side}", 2 * (BEND + extra))
        ball(f"ankle_{side}", -(BEND + extra))
    q[:, _adr(m, "elbow_l")] = -0.5 - 0.3 * np.sin(2 * np.pi * t / T)
    q[:, _adr(m, "elbow_r")] = -0.4
    return q


@pytest.fixture(scope="module")
def biped() -> tuple[mujoco.MjModel, np.ndarray]:
    m = _biped()
    return m, _clip(m)


def _geom(m: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def _floor_distance(m: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """(T,) smallest signed distance of any foot / body geom to the floor plane, by
    MuJoCo's own narrow phase (independent of act-phys's lowest-geometry formulas)."""
    d = mujoco.MjData(m)
    floor = _geom(m, "floor")
    out = np.empty(q.shape[0])
    for t in range(q.shape[0]):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        out[t] = min(
            mujoco.mj_geomDistance(m, d, g, floor, 10.0, None) for g in range(m.ngeom) if g != floor
        )
    return out


# ---------------------------------------------------------------------- envelope


def test_envelope_ramps_and_plateau() -> None:
    w = envelope(20, 4, 16, 3)
    assert np.all(w[:4] == 0) and np.all(w[16:] == 0)
    assert np.allclose(w[7:13], 1.0)
    np.testing.assert_allclose(w[4:7], np.sin(np.pi / 2 * np.arange(1, 4) / 4) ** 2, atol=1e-15)
    np.testing.assert_allclose(w[4:16], w[4:16][::-1], atol=1e-15)  # symmetric
    assert np.all((w[4:7] > 0) & (w[4:7] < 1))
    # A range too short for two ramps gets shorter ramps, never an empty plateau.
    w = envelope(10, 2, 5, 3)
    np.testing.assert_allclose(w[2:5], [0.5, 1.0, 0.5], atol=1e-15)
    assert np.array_equal(envelope(6, 1, 4, 0), [0, 1, 1, 1, 0, 0])


# ---------------------------------------------------------------------- penetrate


def test_clean_clip_stands_on_the_floor(biped) -> None:
    m, q = biped
    d = _floor_distance(m, q)
    # The right foot is flat on the floor in every frame.
    np.testing.assert_allclose(d, 0.0, atol=1e-12)


def test_penetrate_depth_exact(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "penetrate", magnitude=0.03, frames=(10, 30))
    lab = out.labels
    w = envelope(T, 10, 30, 3)
    plateau = w == 1.0
    assert lab.artifact == "penetrate" and lab.unit == "m" and lab.series_name == "depth_m"
    np.testing.assert_allclose(lab.series[plateau], 0.03, atol=1e-9)
    np.testing.assert_allclose(lab.series, 0.03 * w, atol=1e-9)  # clean clearance is 0
    assert np.array_equal(lab.mask, w > 0)
    # Independent: MuJoCo's distance of the lowest geom to the floor plane.
    d = _floor_distance(m, out.qpos)
    np.testing.assert_allclose(np.maximum(-d, 0.0), lab.series, atol=1e-9)
    # Only the root height changed.
    diff = np.abs(out.qpos - q)
    diff[:, 2] = 0
    assert diff.max() == 0.0
    assert {"foot_l", "foot_r"} <= set(lab.bodies)
    # The check's ground family measures the same depth.
    r = act_phys.check(m, out.qpos, FPS)
    np.testing.assert_allclose(r.families["ground"].series["penetration"], lab.series, atol=1e-9)


def test_penetrate_depth_subtracts_clean_clearance(biped) -> None:
    m, q = biped
    lifted = q.copy()
    lifted[:, 2] += 0.01  # 1 cm clearance everywhere
    lab = inject(m, lifted, FPS, "penetrate", magnitude=0.03, frames=(10, 30)).labels
    w = envelope(T, 10, 30, 3)
    np.testing.assert_allclose(lab.series, np.maximum(0.03 * w - 0.01, 0.0), atol=1e-9)
    assert np.array_equal(lab.mask, 0.03 * w - 0.01 > 0)


# ---------------------------------------------------------------------- float


def test_float_gap_exact(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "float", magnitude=0.05)
    lab = out.labels
    assert lab.frames == (0, T)  # the longest grounded run: the whole clip
    w = envelope(T, 0, T, 3)
    np.testing.assert_allclose(lab.series, 0.05 * w, atol=1e-9)
    np.testing.assert_allclose(_floor_distance(m, out.qpos), 0.05 * w, atol=1e-9)
    assert lab.mask.all()


def test_float_labels_only_grounded_frames(biped) -> None:
    m, q = biped
    hop = q.copy()
    hop[15:20, 2] += 0.2  # airborne in the clean clip: not labelled as floating
    lab = inject(m, hop, FPS, "float", magnitude=0.05, frames=(5, 35)).labels
    assert not lab.mask[15:20].any()
    assert lab.mask[8:15].all() and lab.mask[20:32].all()


# ---------------------------------------------------------------------- limit


def test_limit_hinge_excess_exact(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "limit", magnitude=0.2, joint="elbow_l", frames=(10, 30))
    lab = out.labels
    w = envelope(T, 10, 30, 3)
    lo, hi = m.jnt_range[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "elbow_l")]
    x = out.qpos[:, _adr(m, "elbow_l")]
    excess = np.maximum(np.maximum(x - hi, lo - x), 0.0)  # independent, from the range
    np.testing.assert_allclose(excess[w == 1.0], 0.2, atol=1e-12)
    np.testing.assert_allclose(lab.series, excess, atol=1e-12)
    assert np.array_equal(lab.mask, excess > 0)
    assert lab.joints == ("elbow_l",) and lab.unit == "rad"
    r = act_phys.check(m, out.qpos, FPS)
    assert r.summary["joint_limit_max_deg"] == pytest.approx(np.degrees(0.2), abs=1e-9)


def test_limit_ball_cone_excess_exact(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "limit", magnitude=0.2, joint="knee_r", frames=(10, 30))
    lab = out.labels
    quat = out.qpos[:, _adr(m, "knee_r") : _adr(m, "knee_r") + 4]
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    angle = 2 * np.arccos(np.clip(np.abs(quat[:, 0]), 0, 1))
    excess = np.maximum(angle - 2.0, 0.0)
    w = envelope(T, 10, 30, 3)
    np.testing.assert_allclose(excess[w == 1.0], 0.2, atol=1e-9)
    np.testing.assert_allclose(lab.series, excess, atol=1e-9)
    # The clean rotation axis (y) is kept.
    np.testing.assert_allclose(quat[w > 0][:, [1, 3]], 0.0, atol=1e-12)


# ---------------------------------------------------------------------- jitter


def test_jitter_joint_std_and_zero_mean(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "jitter", magnitude=0.05, frames=(0, T), ramp=0, seed=3)
    lab = out.labels
    assert lab.unit == "rad" and lab.mask.all()
    v = np.empty((T, m.nv))
    for t in range(T):
        mujoco.mj_differentiatePos(m, v[t], 1.0, q[t], out.qpos[t])
    noise = v[:, 6:]  # every hinge and ball dof, root untouched
    np.testing.assert_allclose(v[:, :6], 0.0, atol=1e-12)
    assert noise.std() == pytest.approx(0.05, rel=0.1)
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(lab.details["realized_rms"], np.sqrt((noise**2).mean(axis=1)))


def test_jitter_root_translation_in_metres(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "jitter", magnitude=0.01, body="pelvis", frames=(0, T), ramp=0)
    lab = out.labels
    assert lab.unit == "m" and lab.joints == ("root",)
    d = out.qpos - q
    assert np.abs(d[:, 3:]).max() == 0.0
    assert d[:, :3].std() == pytest.approx(0.01, rel=0.1)
    np.testing.assert_allclose(lab.series, 0.01)


def test_seeds_reproducible(biped) -> None:
    m, q = biped
    a = inject(m, q, FPS, "jitter", magnitude=0.02, seed=7)
    b = inject(m, q, FPS, "jitter", magnitude=0.02, seed=7)
    c = inject(m, q, FPS, "jitter", magnitude=0.02, seed=8)
    assert np.array_equal(a.qpos, b.qpos) and a.labels == b.labels
    assert not np.array_equal(a.qpos, c.qpos)
    s1 = inject(m, q, FPS, "skate", magnitude=0.05, seed=1)
    s2 = inject(m, q, FPS, "skate", magnitude=0.05, seed=1)
    assert np.array_equal(s1.qpos, s2.qpos) and s1.labels == s2.labels


# ---------------------------------------------------------------------- skate


def _point(m: mujoco.MjModel, q: np.ndarray, body: str, local: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(m)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    out = np.empty((q.shape[0], 3))
    for t in range(q.shape[0]):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        out[t] = d.xpos[b] + d.xmat[b].reshape(3, 3) @ local
    return out


def test_skate_drags_only_that_foot(biped) -> None:
    m, q = biped
    D = 0.1
    out = inject(m, q, FPS, "skate", magnitude=D, body="foot_l", frames=(0, 22), seed=2)
    lab = out.labels
    det = lab.details
    # frame 21's central difference reaches frame 22, where the foot lifts faster than
    # the skate speed: not planted, so the phase ends at 21
    assert det["phase"] == [0, 21] and det["return"] is not None
    assert det["ik"] == "6-D pose" and det["ik_max_error_m"] < 1e-9
    point = np.asarray(det["contact_point_body_m"])
    p0 = _point(m, q, "foot_l", point)
    p1 = _point(m, out.qpos, "foot_l", point)
    disp = p1 - p0
    u = np.asarray(det["direction"])
    # Dragged by exactly D along the direction by the end of the phase, never vertically.
    np.testing.assert_allclose(disp[20], D * u, atol=1e-9)
    np.testing.assert_allclose(disp[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(disp[:, :2] @ u[:2], np.asarray(det["offset_m"]), atol=1e-9)
    # The foot is back in place after the swing; the other foot never moves.
    np.testing.assert_allclose(disp[det["return"][1] :], 0.0, atol=1e-9)
    np.testing.assert_allclose(_point(m, out.qpos, "foot_r", point), _point(m, q, "foot_r", point))
    # Series = per-frame slide by central differences, in contact frames only.
    c = np.linalg.norm(disp[2:, :2] - disp[:-2, :2], axis=1) / 2
    np.testing.assert_allclose(lab.series[1:-1], np.where(lab.mask[1:-1], c, 0.0), atol=1e-12)
    assert lab.mask[:21].all() and not lab.mask[22:31].any()  # the return is in the air
    assert lab.series[:21].sum() == pytest.approx(D, rel=0.02)
    assert lab.bodies[0] == "foot_l" and set(lab.joints) == {"hip_l", "knee_l", "ankle_l"}
    # Foot orientation kept: the foot's lowest point stays on the floor.
    np.testing.assert_allclose(_floor_distance(m, out.qpos)[:21], 0.0, atol=1e-9)


def test_skate_without_stance_phase_raises(biped) -> None:
    m, q = biped
    fly = q.copy()
    fly[:, 2] += 0.5
    with pytest.raises(InputError, match="no stance phase"):
        inject(m, fly, FPS, "skate", magnitude=0.05)


# ---------------------------------------------------------------------- selfpen


def test_selfpen_depth_exact_against_mj_collision(biped) -> None:
    m, q = biped
    out = inject(m, q, FPS, "selfpen", magnitude=0.02, frames=(10, 30))
    lab = out.labels
    assert lab.bodies[1] == "pelvis" and lab.bodies[0] in ("hand_l", "hand_r")
    w = envelope(T, 10, 30, 3)
    np.testing.assert_allclose(lab.series[w == 1.0], 0.02, atol=1e-9)
    # Independent: MuJoCo's collision pass on the corrupted poses finds the pair at
    # that depth, and no other pair as deep.
    hand, torso = _geom(m, lab.bodies[0]), _geom(m, "torso")
    d = mujoco.MjData(m)
    for t in np.flatnonzero(lab.mask):
        d.qpos[:] = out.qpos[t]
        mujoco.mj_forward(m, d)
        con = [d.contact[i] for i in range(d.ncon)]
        pair = [c.dist for c in con if {int(c.geom[0]), int(c.geom[1])} == {hand, torso}]
        assert pair and -min(pair) == pytest.approx(lab.series[t], abs=1e-9)
        others = [
            -c.dist
            for c in con
            if _geom(m, "floor") not in (c.geom[0], c.geom[1])
            and {int(c.geom[0]), int(c.geom[1])} != {hand, torso}
        ]
        assert max(others, default=0.0) < lab.series[t]
    # Only the limb's joints moved.
    moved = np.flatnonzero(np.abs(out.qpos - q).max(axis=0) > 0)
    side = lab.bodies[0][-1]
    allowed = set()
    for j in (f"shoulder_{side}", f"elbow_{side}", f"wrist_{side}"):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        n = 4 if m.jnt_type[jid] == _J.mjJNT_BALL else 1
        allowed |= set(range(_adr(m, j), _adr(m, j) + n))
    assert set(moved.tolist()) <= allowed
    r = act_phys.check(m, out.qpos, FPS)
    np.testing.assert_allclose(
        r.families["self_penetration"].series["depth"], lab.series, atol=1e-9
    )


# ---------------------------------------------------------------------- labels


def test_labels_json_round_trip(biped, tmp_path) -> None:
    m, q = biped
    for art, kw in (
        ("penetrate", {"magnitude": 0.03}),
        ("limit", {"magnitude": 0.2, "joint": "elbow_l"}),
        ("jitter", {"magnitude": 0.01, "seed": 5}),
        ("skate", {"magnitude": 0.05}),
    ):
        lab = inject(m, q, FPS, art, **kw).labels
        path = tmp_path / f"{art}.json"
        text = lab.to_json(path)
        back = Labels.from_json(path)
        assert back == lab and Labels.from_json(text) == lab
        assert np.array_equal(back.series, lab.series) and back.series.dtype == np.float64
        assert back.mask.dtype == bool and back.frames == lab.frames
        d = json.loads(path.read_text())
        assert d["format"] == "act-phys-labels" and len(d["mask"]) == T
    with pytest.raises(FormatError):
        Labels.from_json("{}")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(FormatError, match=r"bad\.json"):
        Labels.from_json(bad)


def test_labels_validate() -> None:
    with pytest.raises(InputError, match="frames"):
        Labels("float", 0.1, "m", 30.0, np.zeros(4, bool), np.zeros(5), "gap_m", (0, 4))
    with pytest.raises(InputError, match="artifacts"):
        Labels("teleport", 0.1, "m", 30.0, np.zeros(4, bool), np.zeros(4), "x", (0, 4))


# ---------------------------------------------------------------------- errors


def test_bad_inputs_name_the_valid_ones(biped) -> None:
    m, q = biped
    with pytest.raises(InputError) as e:
        inject(m, q, FPS, "teleport", magnitude=0.1)
    assert all(a in str(e.value) for a in ARTIFACTS)
    with pytest.raises(InputError) as e:
        inject(m, q, FPS, "skate", magnitude=0.1, body="tail")
    assert "'tail'" in str(e.value) and "foot_l" in str(e.value)
    with pytest.raises(InputError) as e:
        inject(m, q, FPS, "limit", magnitude=0.1, joint="hip_l")  # not limited
    assert "elbow_l" in str(e.value) and "knee_r" in str(e.value)
    with pytest.raises(InputError) as e:
        inject(m, q, FPS, "selfpen", magnitude=0.1, body="nose")
    assert "hand_l" in str(e.value)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="magnitude"):
            inject(m, q, FPS, "float", magnitude=bad)
    with pytest.raises(InputError, match="frames"):
        inject(m, q, FPS, "float", magnitude=0.1, frames=(10, 100))
    with pytest.raises(InputError, match="nq"):
        inject(m, q[:, :-1], FPS, "float", magnitude=0.1)
    nan = q.copy()
    nan[3, 5] = np.nan
    with pytest.raises(InputError, match="frame 3"):
        inject(m, nan, FPS, "float", magnitude=0.1)


def test_fixed_base_model_cannot_float() -> None:
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="arm", pos=[0, 0, 1])
    b.add_joint(name="j", type=_J.mjJNT_HINGE, limited=_LIM, range=[-1, 1])
    b.add_geom(type=_G.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -0.5], size=[0.05, 0, 0])
    m = spec.compile()
    q = np.zeros((10, 1))
    with pytest.raises(InputError, match="free joint"):
        inject(m, q, FPS, "penetrate", magnitude=0.1)
    # ... but a robot arm's joint can still be pushed past its limit.
    lab = inject(m, q, FPS, "limit", magnitude=0.1, ramp=0).labels
    np.testing.assert_allclose(lab.series[lab.mask], 0.1, atol=1e-12)


# ---------------------------------------------------------------------- Motion + CLI


@pytest.fixture(scope="module")
def cmu(tmp_path_factory):
    """A 1 s slice of the bundled CMU walk, written as BVH, and its built model."""
    import mjcf

    motion = act_phys.load("examples/data/cmu_01_01.bvh").slice(0, 120)
    path = tmp_path_factory.mktemp("cmu") / "cmu.bvh"
    act_phys.save(motion, path)
    motion = act_phys.load(path)
    return path, motion, mjcf.build(motion.skeleton, None, (motion,))


def test_inject_motion_lowers_the_root(cmu) -> None:
    _, motion, built = cmu
    out, lab = inject_motion(motion, built, "penetrate", magnitude=0.05, frames=(20, 100))
    assert out.skeleton is motion.skeleton and out.fps == motion.fps
    w = envelope(motion.num_frames, 20, 100, 3)
    np.testing.assert_allclose(motion.root_pos[:, 2] - out.root_pos[:, 2], 0.05 * w, atol=1e-9)
    np.testing.assert_allclose(out.root_pos[:, :2], motion.root_pos[:, :2], atol=1e-12)
    # skeleton joint names work through the joint map
    _, lab = inject_motion(motion, built, "jitter", magnitude=0.01, joint="LeftLeg")
    assert lab.bodies == (built.joint_map.body_name("LeftLeg"),)


def test_cli_writes_motion_and_labels(cmu, tmp_path) -> None:
    path, motion, _ = cmu
    before = path.read_bytes()
    out, labels = tmp_path / "pen.bvh", tmp_path / "pen.json"
    rc = main(
        [
            "corrupt",
            str(path),
            "--artifact",
            "penetrate",
            "--magnitude",
            "0.05",
            "--frames",
            "20:100",
            "-o",
            str(out),
            "--labels",
            str(labels),
        ]
    )
    assert rc == 0 and path.read_bytes() == before
    lab = Labels.from_json(labels)
    assert lab.artifact == "penetrate" and lab.frames == (20, 100)
    corrupted = act_phys.load(out)
    w = envelope(motion.num_frames, 20, 100, 3)
    np.testing.assert_allclose(
        motion.root_pos[:, 2] - corrupted.root_pos[:, 2], 0.05 * w, atol=1e-5
    )  # BVH text precision


def test_cli_qpos_npz_round_trip(cmu, tmp_path) -> None:
    _, motion, built = cmu
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "model.xml").write_text(built.spec.to_xml())
    built.joint_map.save(folder / "joint_map.json")
    src = tmp_path / "q.npz"
    q = built.joint_map.to_qpos(motion)
    np.savez(src, qpos=q, fps=motion.fps)
    out, labels = tmp_path / "lim.npz", tmp_path / "lim.json"
    rc = main(
        [
            "corrupt",
            str(src),
            "--model",
            str(folder),
            "--artifact",
            "limit",
            "--magnitude",
            "0.2",
            "--joint",
            "LeftLeg",
            "-o",
            str(out),
            "--labels",
            str(labels),
        ]
    )
    assert rc == 0
    lab = Labels.from_json(labels)
    with np.load(out) as z:
        q2 = z["qpos"]
        assert float(z["fps"]) == motion.fps
    # the same injection on the model as read back from the folder's XML
    reread = mujoco.MjModel.from_xml_path(str(folder / "model.xml"))
    direct = inject(
        reread,
        q,
        motion.fps,
        "limit",
        magnitude=0.2,
        joint="LeftLeg",
        joint_map=built.joint_map,
    )
    np.testing.assert_allclose(q2, direct.qpos, atol=1e-12)
    assert lab == direct.labels


def test_cli_refuses_to_overwrite_input(cmu, tmp_path, capsys) -> None:
    path, _, _ = cmu
    before = path.read_bytes()
    rc = main(
        [
            "corrupt",
            str(path),
            "--artifact",
            "float",
            "--magnitude",
            "0.1",
            "-o",
            str(path),
            "--labels",
            str(tmp_path / "l.json"),
        ]
    )
    assert rc == 2 and "never overwrites" in capsys.readouterr().err
    assert path.read_bytes() == before and not (tmp_path / "l.json").exists()
    rc = main(
        [
            "corrupt",
            str(path),
            "--artifact",
            "float",
            "--magnitude",
            "0.1",
            "--body",
            "x",
            "-o",
            str(tmp_path / "o.txt"),
            "--labels",
            str(tmp_path / "l.json"),
        ]
    )
    assert rc == 2 and ".bvh or .npz" in capsys.readouterr().err
