"""Joint-limit inference, TOML overrides and read-back from a MuJoCo model.

Angles are recomputed here with scipy directly (not through act_phys.rotations) so
the containment checks are independent of the code under test.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from act_phys.errors import FormatError, InputError, MotionError
from act_phys.motion import Motion
from act_phys.skeleton import Skeleton
from mjcf.limits import (
    JointLimits,
    infer_limits,
    limits_for_model,
    merge,
    read_limits_toml,
    resolve_limits,
    to_toml,
)

NAMES = ("Hips", "mixamorig:Spine", "LeftKnee", "Tail.1", "Still")
ORDERS = ("ZXY", "ZXY", "XYZ", "ZYX", "YZX")


def _skeleton() -> Skeleton:
    rng = np.random.default_rng(0)
    rest = Rotation.random(len(NAMES), random_state=1).as_quat(scalar_first=True)
    offsets = rng.normal(size=(len(NAMES), 3)) * 0.2
    return Skeleton(
        names=NAMES,
        parents=np.array([-1, 0, 1, 1, 0]),
        offsets=offsets,
        rest_rotations=rest,
        rotation_orders=ORDERS,
    )


def _motion(skel: Skeleton, seed: int, T: int = 60, amp: float = 0.8) -> Motion:
    """Smooth random rotations about the rest pose; the last joint never moves."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, T)[:, None, None]
    freq = rng.uniform(0.5, 2.0, size=(1, len(NAMES), 3))
    phase = rng.uniform(0, 2 * np.pi, size=(1, len(NAMES), 3))
    rotvec = amp * np.sin(freq * t + phase)
    rotvec[:, -1] = 0.0
    rel = Rotation.from_rotvec(rotvec.reshape(-1, 3))
    rest = Rotation.from_quat(np.tile(skel.rest_local_rotations, (T, 1)), scalar_first=True)
    local = (rest * rel).as_quat(scalar_first=True).reshape(T, len(NAMES), 4)
    return Motion(skel, 30.0, np.zeros((T, 3)), local, name=f"clip{seed}")


def _rel_scipy(skel: Skeleton, motion: Motion, j: int) -> Rotation:
    rest = Rotation.from_quat(skel.rest_local_rotations[j], scalar_first=True)
    local = Rotation.from_quat(motion.rotations[:, j], scalar_first=True)
    return rest.inv() * local


def _euler_scipy(skel: Skeleton, motion: Motion, j: int) -> np.ndarray:
    # Upper-case order = intrinsic in scipy, the BVH convention.
    return np.unwrap(_rel_scipy(skel, motion, j).as_euler(ORDERS[j]), axis=0)


# ---------------------------------------------------------------------- inference


def test_ball_limits_contain_every_frame_and_honour_margin():
    skel = _skeleton()
    motions = [_motion(skel, s) for s in (1, 2, 3)]
    lim = infer_limits(skel, motions, joint_type="ball", margin_deg=7.0, min_range_deg=5.0)
    assert set(lim.ball) == set(NAMES[1:]) and not lim.hinge
    margin = math.radians(7.0)
    for j, name in enumerate(NAMES[1:-1], start=1):
        peak = max(_rel_scipy(skel, m, j).magnitude().max() for m in motions)
        assert peak > math.radians(5.0)  # moving joints: the margin rule applies
        assert lim.ball[name] == pytest.approx(min(math.pi, peak + margin), abs=1e-9)
        for m in motions:
            assert np.all(_rel_scipy(skel, m, j).magnitude() <= lim.ball[name])
    # The joint that never moves gets the minimum range, not just the margin.
    assert lim.ball["Still"] == pytest.approx(math.radians(7.0), abs=1e-9)
    lim2 = infer_limits(skel, motions, margin_deg=7.0, min_range_deg=25.0)
    assert lim2.ball["Still"] == pytest.approx(math.radians(25.0), abs=1e-12)


def test_ball_limit_capped_at_pi():
    skel = _skeleton()
    m = _motion(skel, 4, amp=3.1)
    lim = infer_limits(skel, m, margin_deg=30.0)
    assert max(lim.ball.values()) == math.pi
    assert all(0.0 <= a <= math.pi for a in lim.ball.values())


def test_hinge_limits_contain_every_frame_and_honour_margin():
    skel = _skeleton()
    motions = [_motion(skel, s) for s in (5, 6)]
    lim = infer_limits(skel, motions, joint_type="hinge3", margin_deg=10.0, min_range_deg=2.0)
    assert set(lim.hinge) == set(NAMES[1:]) and not lim.ball
    margin = math.radians(10.0)
    for j, name in enumerate(NAMES[1:-1], start=1):
        assert lim.orders[name] == ORDERS[j]
        angles = [_euler_scipy(skel, m, j) for m in motions]
        lo = np.min([a.min(axis=0) for a in angles], axis=0)
        hi = np.max([a.max(axis=0) for a in angles], axis=0)
        rows = lim.hinge[name]
        np.testing.assert_allclose(rows[:, 0], lo - margin, atol=1e-9)
        np.testing.assert_allclose(rows[:, 1], hi + margin, atol=1e-9)
        for a in angles:
            assert np.all(a >= rows[:, 0]) and np.all(a <= rows[:, 1])
    # Never moving: centre ± min_range (the margin alone would give ±10°, larger here).
    still = lim.hinge["Still"]
    np.testing.assert_allclose(still, [[-margin, margin]] * 3, atol=1e-9)
    wide = infer_limits(skel, motions, joint_type="hinge3", min_range_deg=30.0)
    np.testing.assert_allclose(wide.hinge["Still"], [[-np.pi / 6, np.pi / 6]] * 3, atol=1e-9)


def _single_hinge_motion(angles_z: np.ndarray) -> Motion:
    skel = Skeleton(names=("root", "j"), parents=np.array([-1, 0]), offsets=np.eye(3)[:2])
    e = np.zeros((len(angles_z), 3))
    e[:, 0] = angles_z  # ZXY: Z first
    q = np.tile(np.array([1.0, 0, 0, 0]), (len(angles_z), 2, 1))
    q[:, 1] = Rotation.from_euler("ZXY", e).as_quat(scalar_first=True)
    return Motion(skel, 30.0, np.zeros((len(angles_z), 3)), q)


def test_hinge_wraparound_is_unwrapped():
    # Oscillates 170° → 190° → 170°: crosses ±π; the naive range would be ~[-180, 180].
    z = np.radians(180.0 - 10.0 * np.cos(np.linspace(0, 4 * np.pi, 81)))
    m = _single_hinge_motion(z)
    lim = infer_limits(m.skeleton, m, joint_type="hinge3", margin_deg=5.0, min_range_deg=1.0)
    lo, hi = lim.hinge["j"][0]
    assert hi - lo == pytest.approx(math.radians(20.0 + 2 * 5.0), abs=1e-9)
    assert lo == pytest.approx(math.radians(165.0), abs=1e-9)
    principal = Rotation.from_quat(m.rotations[:, 1], scalar_first=True).as_euler("ZXY")[:, 0]
    assert np.ptp(principal) > math.radians(300)  # a naive min/max would be nearly free
    # The motion is contained in the unwrapped space a continuous hinge uses.
    unwrapped = np.unwrap(
        Rotation.from_quat(m.rotations[:, 1], scalar_first=True).as_euler("ZXY")[:, 0]
    )
    assert np.all((unwrapped >= lo) & (unwrapped <= hi))
    # The X and Y axes never move: ± the margin around 0 (5° dominates min_range 1°).
    r = math.radians(5.0)
    np.testing.assert_allclose(lim.hinge["j"][1:], [[-r, r], [-r, r]], atol=1e-9)


def test_hinge_full_turn_axis_is_free():
    z = np.linspace(0.0, 2.2 * np.pi, 120)
    m = _single_hinge_motion(z)
    lim = infer_limits(m.skeleton, m, joint_type="hinge3", margin_deg=10.0)
    assert tuple(lim.hinge["j"][0]) == (-math.inf, math.inf)
    assert np.all(np.isfinite(lim.hinge["j"][1:]))


def test_inference_rejects_bad_input():
    skel = _skeleton()
    m = _motion(skel, 1)
    with pytest.raises(InputError, match="at least one"):
        infer_limits(skel, [])
    with pytest.raises(InputError, match="joint_type"):
        infer_limits(skel, m, joint_type="slide")
    other = _single_hinge_motion(np.zeros(3))
    with pytest.raises(MotionError, match="different skeleton"):
        infer_limits(skel, [m, other])


def test_joint_limits_validation():
    with pytest.raises(InputError, match="lower limit"):
        JointLimits(hinge={"a": [[0.2, 0.1], [0, 0], [0, 0]]})
    with pytest.raises(InputError, match=r"\[0, π\]"):
        JointLimits(ball={"a": 4.0})
    with pytest.raises(InputError, match="both"):
        JointLimits(ball={"a": 1.0}, hinge={"a": np.zeros((3, 2))})
    with pytest.raises(InputError, match="shape"):
        JointLimits(hinge={"a": np.zeros((2, 2))})


# ---------------------------------------------------------------------- TOML


def test_toml_round_trip_ball_and_hinge(tmp_path):
    skel = _skeleton()
    motions = [_motion(skel, 7)]
    for jt in ("ball", "hinge3"):
        lim = infer_limits(skel, motions, joint_type=jt, margin_deg=3.5)
        if jt == "hinge3":
            rows = np.array(lim.hinge["Tail.1"])
            rows[1] = (-math.inf, math.inf)
            lim = JointLimits(
                hinge={**lim.hinge, "Tail.1": rows}, orders=lim.orders, margin_deg=3.5
            )
        path = to_toml(lim, tmp_path / f"{jt}.toml")
        back = read_limits_toml(path, skel)
        assert back.margin_deg == 3.5
        assert set(back.ball) == set(lim.ball) and set(back.hinge) == set(lim.hinge)
        for n, a in lim.ball.items():
            assert back.ball[n] == pytest.approx(a, abs=1e-12)
        for n, rows in lim.hinge.items():
            np.testing.assert_allclose(back.hinge[n], rows, atol=1e-12)
            assert back.orders[n] == lim.orders[n]
        # Merged onto nothing it is the same set of limits.
        merged = merge(JointLimits(), back, joint_type=jt)
        assert set(merged.joints) == set(lim.joints)
    # Nothing half-written beside the target.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ball.toml", "hinge3.toml"]


def test_overrides_merge_onto_inferred(tmp_path):
    skel = _skeleton()
    motions = [_motion(skel, 8)]
    f = tmp_path / "limits.toml"
    f.write_text(
        "[defaults]\nmargin_deg = 4\nfree = ['Tail*']\n\n"
        '[joints."mixamorig:Spine"]\nz = [-10, 150]\nx = "free"\n\n'
        "[joints.LeftKnee]\nmax_deg = 30\n"
    )
    lim = resolve_limits(skel, motions, f, joint_type="hinge3")
    auto = infer_limits(skel, motions, joint_type="hinge3", margin_deg=4)
    assert "Tail.1" not in lim.hinge and "Tail.1" in lim.free
    spine = lim.hinge["mixamorig:Spine"]  # ZXY rows: z, x, y
    np.testing.assert_allclose(spine[0], np.radians([-10, 150]), atol=1e-12)
    assert tuple(spine[1]) == (-math.inf, math.inf)
    np.testing.assert_allclose(spine[2], auto.hinge["mixamorig:Spine"][2], atol=1e-12)
    # A cone override on a hinge model becomes ±max on each axis.
    np.testing.assert_allclose(lim.hinge["LeftKnee"], [np.radians([-30, 30])] * 3, atol=1e-12)
    np.testing.assert_allclose(lim.hinge["Still"], auto.hinge["Still"], atol=1e-12)
    # The same file on a ball model: per-axis entries cannot be a cone.
    with pytest.raises(InputError, match="hinge3"):
        resolve_limits(skel, motions, f, joint_type="ball")
    # auto = false: only the listed joints are limited.
    f.write_text("[defaults]\nauto = false\n[joints.LeftKnee]\nmax_deg = 30\n")
    only = resolve_limits(skel, motions, f, joint_type="ball")
    assert dict(only.ball) == {"LeftKnee": pytest.approx(math.radians(30))}
    assert resolve_limits(skel, motions, "none") is None
    assert resolve_limits(skel, [], "auto") is None
    assert resolve_limits(skel, motions, "auto").ball.keys() == auto.hinge.keys()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[joints.Nope]\nmax_deg = 10\n", "joints.Nope"),
        ("[joints.Hips]\nmax_deg = 10\n", "joints.Hips"),
        ("[joints.LeftKnee]\nmax_deg = 'lots'\n", "joints.LeftKnee.max_deg"),
        ("[joints.LeftKnee]\nmax_deg = 200\n", "joints.LeftKnee.max_deg"),
        ("[joints.LeftKnee]\nx = [20, 10]\n", "joints.LeftKnee.x"),
        ("[joints.LeftKnee]\nx = [1, 2, 3]\n", "joints.LeftKnee.x"),
        ("[joints.LeftKnee]\nw = [1, 2]\n", "joints.LeftKnee.w"),
        ("[joints.LeftKnee]\nmax_deg = 10\nx = [0, 1]\n", "joints.LeftKnee"),
        ("[defaults]\nmargin_deg = -1\n", "defaults.margin_deg"),
        ("[defaults]\nfree = ['Wing*']\n", "defaults.free[0]"),
        ("[defaults]\nspeed = 3\n", "defaults.speed"),
        ("[limits]\n", "limits"),
    ],
)
def test_bad_toml_names_file_and_key(tmp_path, text, key):
    skel = _skeleton()
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(FormatError) as err:
        read_limits_toml(f, skel)
    msg = str(err.value)
    assert str(f) in msg and key in msg
    if "Nope" in key:
        assert "LeftKnee" in msg and "valid joints" in msg


def test_toml_syntax_error_has_line(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("[defaults]\nmargin_deg = 3\n[joints.LeftKnee\n")
    with pytest.raises(FormatError) as err:
        read_limits_toml(f, _skeleton())
    assert err.value.line == 3 and err.value.path == str(f)


# ---------------------------------------------------------------------- MuJoCo read-back


def test_limits_for_model_reads_ball_and_hinge_ranges():
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    a = spec.worldbody.add_body(name="A")
    a.add_joint(type=mujoco.mjtJoint.mjJNT_FREE)
    a.add_geom(size=[0.1, 0, 0])
    b = a.add_body(name="B", pos=[0, 0, 0.3])
    b.add_joint(name="B", type=mujoco.mjtJoint.mjJNT_BALL, range=[0, 1.25], limited=True)
    b.add_geom(size=[0.1, 0, 0])
    c = b.add_body(name="C", pos=[0, 0, 0.3])
    ranges = {"z": (-0.5, 0.25), "x": None, "y": (-1.0, 2.0)}
    for ax, r in ranges.items():
        kw = {} if r is None else {"range": list(r), "limited": True}
        vec = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1]}[ax]
        c.add_joint(name=f"C_{ax}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=vec, **kw)
    c.add_geom(size=[0.1, 0, 0])
    model = spec.compile()
    lim = limits_for_model(model)
    assert dict(lim.ball) == {"B": pytest.approx(1.25)}
    assert lim.orders["C"] == "ZXY"
    np.testing.assert_allclose(lim.hinge["C"], [[-0.5, 0.25], [-np.inf, np.inf], [-1.0, 2.0]])


# ---------------------------------------------------------------------- built model


@pytest.mark.parametrize("joint_type", ["ball", "hinge3"])
def test_built_model_contains_every_clip_frame(bird, joint_type):
    """mjcf.build writes the inferred ranges; MuJoCo's own joint coordinates of every
    frame of every clip (JointMap.to_qpos) lie inside them, and they read back."""
    import mjcf

    clips = list(bird.clips.values())
    built = mjcf.build(
        bird.skeleton, asset=bird, motions=clips, options=mjcf.BuildOptions(joint_type=joint_type)
    )
    m = built.model
    limited = np.flatnonzero(m.jnt_limited)
    assert limited.size >= bird.skeleton.num_joints - 1
    for clip in clips:
        q = built.joint_map.to_qpos(clip)
        for j in limited:
            a = m.jnt_qposadr[j]
            lo, hi = m.jnt_range[j]
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
                angle = 2 * np.arctan2(np.linalg.norm(q[:, a + 1 : a + 4], axis=1), np.abs(q[:, a]))
                assert lo == 0 and np.all(angle <= hi + 1e-12)
            else:
                assert np.all((q[:, a] >= lo - 1e-12) & (q[:, a] <= hi + 1e-12))
    inferred = infer_limits(bird.skeleton, clips, joint_type=joint_type)
    back = limits_for_model(m)
    for name, angle in inferred.ball.items():
        assert back.ball[name] == pytest.approx(angle, abs=1e-12)
    for name, rows in inferred.hinge.items():
        got = back.hinge.get(name, np.full((3, 2), np.inf) * [-1, 1])
        np.testing.assert_allclose(got, rows, atol=1e-12)


@pytest.fixture(scope="module")
def bird():
    from act_phys.io import load_asset

    return load_asset("examples/data/bird-animations.glb")
