"""JointMap: Motion ↔ qpos both ways, MuJoCo FK agreement, qvel, JSON, names."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from act_phys.errors import FormatError, InputError, MappingError
from act_phys.motion import Motion
from act_phys.skeleton import Skeleton
from mjcf import synthetic
from mjcf.joint_map import JointMap, make_joint_map, sanitize_names

SKELETONS = {
    "chain": synthetic.chain,
    "biped": synthetic.biped,
    "snake": synthetic.snake,
    "dragon": synthetic.dragon,
}


def _quat_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference between quaternion arrays up to sign."""
    return float(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1)).max())


def _mujoco_positions(jm: JointMap, model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(model)
    ids = jm.body_ids(model)
    out = np.empty((len(qpos), len(ids), 3))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        out[t] = d.xpos[ids]
    return out


@pytest.mark.parametrize("joint_type", ["ball", "hinge3"])
@pytest.mark.parametrize("name", list(SKELETONS))
def test_round_trip_and_mujoco_fk(name: str, joint_type: str) -> None:
    sk = SKELETONS[name]()
    stretch = (3,) if sk.num_joints > 4 else ()
    # Large amplitudes: hinge angles wrap past ±π and cross gimbal lock.
    m = synthetic.random_motion(sk, 50, amplitude=2.8, seed=1, translations=stretch)
    slides = [j in stretch for j in range(sk.num_joints)]
    jm = make_joint_map(sk, joint_type, slides)
    q = jm.to_qpos(m)
    assert q.shape == (50, jm.nq)
    back = jm.to_motion(q, m.fps, name=m.name)
    assert _quat_err(back.rotations, m.rotations) < 1e-9
    np.testing.assert_allclose(back.root_pos, m.root_pos, rtol=0, atol=1e-12)
    if stretch:
        np.testing.assert_allclose(
            back.translations[:, 1:], m.translations[:, 1:], rtol=0, atol=1e-12
        )
    # MuJoCo's forward kinematics on the map's own model equals numpy FK.
    xpos = _mujoco_positions(jm, jm.kinematic_model, q)
    assert np.abs(xpos - m.positions()).max() < 1e-9 * sk.scale


def test_hinge_angles_are_continuous_in_time() -> None:
    sk = synthetic.chain(3)
    t = np.linspace(0, 1, 80)
    # One full turn about z of joint 1: its z hinge must run past π, not jump.
    q = np.zeros((80, 3, 4))
    q[..., 0] = 1.0
    q[:, 1] = np.stack([np.cos(np.pi * t), 0 * t, 0 * t, np.sin(np.pi * t)], -1)
    m = Motion(sk, 30.0, np.zeros((80, 3)), q)
    jm = make_joint_map(sk, "hinge3", [False] * 3)
    qpos = jm.to_qpos(m)
    z = qpos[:, jm.qpos_slice(1)][:, jm.orders[1].index("Z")]
    assert np.abs(np.diff(z)).max() < 0.1
    assert z[-1] == pytest.approx(2 * np.pi, abs=1e-9)
    assert _quat_err(jm.to_motion(qpos).rotations, m.rotations) < 1e-9


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
        min_size=4,
        max_size=4,
    ).filter(lambda qs: all(np.linalg.norm(q) > 0.1 for q in qs)),
    st.sampled_from(["ball", "hinge3"]),
)
def test_round_trip_any_rotation(quats: list[tuple[float, ...]], joint_type: str) -> None:
    sk = synthetic.chain(4)
    rot = np.array(quats, dtype=np.float64)[None]
    m = Motion(sk, 30.0, np.array([[0.1, -0.2, 0.3]]), rot)
    jm = make_joint_map(sk, joint_type, [False] * 4)
    back = jm.to_motion(jm.to_qpos(m))
    assert _quat_err(back.rotations, m.rotations) < 1e-9


def test_qpos0_is_the_rest_pose() -> None:
    sk = synthetic.dragon()
    for jt in ("ball", "hinge3"):
        jm = make_joint_map(sk, jt, [False] * sk.num_joints)
        q = jm.to_qpos(Motion.rest(sk))[0]
        q0 = jm.kinematic_model.qpos0.copy()
        q0[:7] = q[:7]  # the free joint's qpos0 is the body's spec pose, chosen by build
        np.testing.assert_allclose(q, q0, atol=1e-12)


def test_qvel_integrates_back_to_qpos() -> None:
    sk = synthetic.biped()
    m = synthetic.random_motion(sk, 20, seed=3, translations=(5,))
    jm = make_joint_map(sk, "ball", [j == 5 for j in range(sk.num_joints)])
    q = jm.to_qpos(m)
    v = jm.qvel(q, m.fps)
    assert v.shape == (20, jm.nv)
    model = jm.kinematic_model
    # One-sided at the start: qpos[0] integrated by qvel[0] over dt is qpos[1].
    q1 = q[0].copy()
    mujoco.mj_integratePos(model, q1, v[0], 1.0 / m.fps)
    back = jm.to_motion(np.stack((q1, q[1])))
    assert _quat_err(back.rotations[0], back.rotations[1]) < 1e-9
    assert np.abs(back.positions()[0] - back.positions()[1]).max() < 1e-9
    # Central differences inside: the root's linear velocity is (p[t+1] − p[t−1]) / 2dt.
    lin = (m.root_pos[2:] - m.root_pos[:-2]) * m.fps / 2
    np.testing.assert_allclose(v[1:-1, 0:3], lin, atol=1e-9)
    assert np.all(jm.qvel(q[:1], m.fps) == 0)


def test_json_round_trip(tmp_path) -> None:
    sk = synthetic.dragon()
    jm = make_joint_map(
        sk, "hinge3", [j in (4, 9) for j in range(sk.num_joints)], translation_tol=1e-4
    )
    path = jm.save(tmp_path / "jm.json")
    back = JointMap.load(path)
    a, b = jm.to_dict(), back.to_dict()
    # Skeleton re-normalises rest quaternions on construction: equal to the last bit
    # or two; everything else is exact.
    ra, rb = a["skeleton"].pop("rest_rotations"), b["skeleton"].pop("rest_rotations")
    assert a == b
    np.testing.assert_allclose(rb, ra, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(back.skeleton.offsets, sk.offsets)
    assert back.skeleton.rotation_orders == sk.rotation_orders
    m = synthetic.random_motion(sk, 5, translations=(4, 9))
    np.testing.assert_allclose(back.to_qpos(m), jm.to_qpos(m), rtol=0, atol=1e-14)
    back.check_model(jm.kinematic_model)
    with pytest.raises(FormatError):
        JointMap.from_json('{"format": "something else"}')
    with pytest.raises(FormatError, match="line"):
        JointMap.from_json("{not json")


def test_untranslatable_motion_is_refused() -> None:
    sk = synthetic.biped()
    m = synthetic.random_motion(sk, 10, translations=(7,))
    jm = make_joint_map(sk, "ball", [False] * sk.num_joints, translation_tol=1e-6)
    assert jm.translation_residual(m) > 1e-3
    with pytest.raises(MappingError, match="slide"):
        jm.to_qpos(m)
    lenient = make_joint_map(sk, "ball", [False] * sk.num_joints)
    assert lenient.to_qpos(m).shape == (10, lenient.nq)
    other = synthetic.chain(5)
    with pytest.raises(MappingError, match="different skeleton"):
        jm.to_qpos(synthetic.random_motion(other, 3))
    with pytest.raises(InputError, match="nq"):
        jm.to_motion(np.zeros((2, jm.nq + 1)))


def test_names_are_sanitised_and_unique() -> None:
    names = ("world", "a:b c", "tab\x01", "world_2")
    assert sanitize_names(names) == ("world_3", "a:b c", "tab_", "world_2")
    # A skeleton joint named like a generated hinge keeps its name; the hinge yields.
    sk = Skeleton(("B_x", "B", "C"), np.array([-1, 0, 1]), np.eye(3) * 0.1)
    jm = make_joint_map(sk, "hinge3", [False, False, True])
    flat = [n for js in jm.joint_names for n in js]
    assert len(flat) == len(set(flat))
    assert jm.joint_names[0] == ("B_x",)
    assert "B_x_2" in jm.joint_names[1]
    assert jm.joint_names[2][:3] == ("C_tx", "C_ty", "C_tz")
    assert jm.index("B") == 1
    assert jm.kinematic_model.njnt == 1 + 3 + 6  # MuJoCo accepts the names
