"""Family 1 (contact, foot skating): analytic lowest points and known slides."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _checks_models import G, biped, box_mesh_model, free_qpos, single_geom

from act_phys.checks import contact
from act_phys.checks.base import CheckContext, CheckOptions
from act_phys.errors import InputError
from act_phys.rotations import axis_angle_to_quat, quat_to_matrix


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _low(model, qpos, fps=30.0):
    ctx = CheckContext(model, qpos, fps)
    return ctx, contact.lowest_geometry(ctx, [1])


def test_sphere_heights_exact():
    m = single_geom(G.mjGEOM_SPHERE, [0.1])
    z = np.array([0.5, 0.1, 0.05, 0.12])
    q = free_qpos(np.c_[np.zeros(4), np.zeros(4), z], _random_quats(4))
    ctx, low = _low(m, q)
    np.testing.assert_allclose(low.height[:, 0], z - 0.1, atol=1e-12)
    r = contact.run(ctx, bodies=[1])
    # scale 1 m -> contact height 3 cm: heights 0.4, 0, -0.05, 0.02
    assert r.series["in_contact"][:, 0].tolist() == [False, True, True, True]
    assert r.thresholds["contact_height_m"] == pytest.approx(0.03)


@pytest.mark.parametrize("theta", [0.0, 0.3, np.pi / 2, 2.0, np.pi])
def test_capsule_lowest_point_tilted(theta):
    r, h = 0.05, 0.2
    m = single_geom(G.mjGEOM_CAPSULE, [r, h])
    quat = axis_angle_to_quat([theta, 0, 0])
    q = free_qpos([[0.3, -0.2, 0.7]], quat)
    _, low = _low(m, q)
    assert low.height[0, 0] == pytest.approx(0.7 - h * abs(np.cos(theta)) - r, abs=1e-12)
    # the point lies on the capsule surface at the bottom: z equals the height
    assert low.point[0, 0, 2] == pytest.approx(low.height[0, 0], abs=1e-12)


def _box_corners(half, quat, pos):
    R = quat_to_matrix(quat)
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return pos + (c * half) @ R.T


def test_box_lowest_corner_matches_brute_force():
    half = np.array([0.1, 0.2, 0.05])
    m = single_geom(G.mjGEOM_BOX, half)
    quats = _random_quats(6, seed=3)
    pos = np.array([[0.1, 0.2, 0.9]] * 6)
    _, low = _low(m, free_qpos(pos, quats))
    for t in range(6):
        corners = _box_corners(half, quats[t], pos[t])
        k = np.argmin(corners[:, 2])
        assert low.height[t, 0] == pytest.approx(corners[k, 2], abs=1e-12)
        np.testing.assert_allclose(low.point[t, 0], corners[k], atol=1e-12)


def test_mesh_box_equals_analytic_box():
    half = np.array([0.12, 0.07, 0.2])
    mb = single_geom(G.mjGEOM_BOX, half)
    mm = box_mesh_model(half)
    quats = _random_quats(5, seed=7)
    q = free_qpos(np.tile([0.0, 0.0, 1.0], (5, 1)), quats)
    _, lb = _low(mb, q)
    _, lm = _low(mm, q)
    # MuJoCo stores mesh vertices in float32: agreement to ~1e-8 m
    np.testing.assert_allclose(lm.height, lb.height, atol=5e-8)
    np.testing.assert_allclose(lm.point, lb.point, atol=5e-8)


def test_cylinder_lowest_point_against_sampled_rim():
    r, h = 0.08, 0.15
    m = single_geom(G.mjGEOM_CYLINDER, [r, h])
    quats = _random_quats(5, seed=11)
    pos = np.tile([0.0, 0.0, 1.0], (5, 1))
    _, low = _low(m, free_qpos(pos, quats))
    phi = np.linspace(0, 2 * np.pi, 200001)
    rim = np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros_like(phi)], axis=1)
    for t in range(5):
        R = quat_to_matrix(quats[t])
        zmin = min(((rim + np.array([0, 0, s * h])) @ R.T)[:, 2].min() for s in (-1, 1)) + 1.0
        assert low.height[t, 0] == pytest.approx(zmin, abs=1e-9)
        assert low.point[t, 0, 2] == pytest.approx(low.height[t, 0], abs=1e-12)


def test_ellipsoid_lowest_point_is_on_surface_with_downward_normal():
    s = np.array([0.1, 0.2, 0.05])
    m = single_geom(G.mjGEOM_ELLIPSOID, s)
    quats = _random_quats(5, seed=5)
    pos = np.tile([0.2, 0.1, 1.0], (5, 1))
    _, low = _low(m, free_qpos(pos, quats))
    for t in range(5):
        R = quat_to_matrix(quats[t])
        u = R.T @ (low.point[t, 0] - pos[t])  # local coordinates
        assert np.sum((u / s) ** 2) == pytest.approx(1.0, abs=1e-12)
        n = R @ (u / s**2)  # outward normal, world
        np.testing.assert_allclose(n / np.linalg.norm(n), [0, 0, -1], atol=1e-9)


def test_sliding_feet_known_skating():
    m = biped()
    T, v, fps = 31, 0.3, 30.0
    q = np.tile(m.qpos0, (T, 1))
    q[:, 0] += v * np.arange(T) / fps  # the whole body slides along x, feet on the floor
    ctx = CheckContext(m, q, fps)
    bodies, src = contact.resolve_contact_bodies(m)
    assert src == "contact sites"
    r = contact.run(ctx, bodies=bodies)
    np.testing.assert_allclose(r.series["height"], 0.0, atol=1e-12)
    np.testing.assert_allclose(r.series["slide_speed"], v, rtol=1e-9)
    assert r.summary["foot_skating_mm"] == pytest.approx(v / fps * 1000.0, rel=1e-9)  # 10 mm
    assert r.summary["foot_skating_scale"] == pytest.approx(0.010 / 0.9, rel=1e-9)
    assert r.summary["foot_skating_ratio"] == 1.0  # 0.3 m/s > 0.2 * 0.9 m/s
    # raise the skate threshold above the slide: nothing skates, contact unchanged
    r2 = contact.run(ctx, bodies=bodies, options=CheckOptions(skate_speed=0.31))
    assert r2.summary["foot_skating_ratio"] == 0.0
    assert r2.summary["contact_frames_pct"] == 100.0


def test_half_the_frames_sliding_gives_ratio_one_half():
    m = biped()
    T, fps = 40, 30.0
    q = np.tile(m.qpos0, (T, 1))
    x = np.zeros(T)
    x[20:] = 0.5 * (np.arange(20) + 1) / fps  # still for 20 frames, then 0.5 m/s
    q[:, 0] = x
    r = contact.run(CheckContext(m, q, fps), bodies=contact.resolve_contact_bodies(m)[0])
    # frame 19's central difference sees half the step (0.25 m/s > 0.18): 21 of 40
    assert r.summary["foot_skating_ratio"] == pytest.approx(21 / 40)
    sp = r.series["slide_speed"][:, 0]
    np.testing.assert_allclose(sp[:19], 0.0, atol=1e-12)
    np.testing.assert_allclose(sp[20:], 0.5, rtol=1e-9)


def test_rolling_ball_does_not_skate_but_dragged_ball_does():
    rad, fps, T = 0.1, 60.0, 61
    m = single_geom(G.mjGEOM_SPHERE, [rad])
    t = np.arange(T) / fps
    v = 0.5
    x = v * t
    roll = np.stack([axis_angle_to_quat([0, xi / rad, 0]) for xi in x])  # no slip about y
    q = free_qpos(np.c_[x, np.zeros(T), np.full(T, rad)], roll)
    r = contact.run(CheckContext(m, q, fps), bodies=[1])
    # the material contact point of a rolling ball moves on a cycloid: ~0 at contact
    assert r.series["slide_speed"].max() < 0.01 * v
    q_drag = free_qpos(np.c_[x, np.zeros(T), np.full(T, rad)])
    r2 = contact.run(CheckContext(m, q_drag, fps), bodies=[1])
    np.testing.assert_allclose(r2.series["slide_speed"], v, rtol=1e-9)


def test_contact_by_height_not_speed():
    m = single_geom(G.mjGEOM_SPHERE, [0.05])
    T, fps = 10, 30.0
    x = 3.0 * np.arange(T) / fps  # 3 m/s, fast
    q = free_qpos(np.c_[x, np.zeros(T), np.full(T, 0.06)])  # 1 cm above the floor
    r = contact.run(CheckContext(m, q, fps), bodies=[1])
    assert r.series["in_contact"].all()
    assert r.summary["foot_skating_ratio"] == 1.0


def test_lift_off_through_the_band_is_not_skating():
    # a sphere (scale 1 m: contact band 3 cm, skate speed 0.2 m/s) moving forward at
    # 0.5 m/s while rising at 0.5 m/s out of the band: in contact, but stepping, not
    # sliding; the same forward motion at one height skates
    m = single_geom(G.mjGEOM_SPHERE, [0.05])
    T, fps = 12, 60.0
    t = np.arange(T) / fps
    x = 0.5 * t
    rise = free_qpos(np.c_[x, np.zeros(T), 0.05 + 0.5 * t])
    r = contact.run(CheckContext(m, rise, fps), bodies=[1])
    on = r.series["in_contact"][:, 0]
    assert on[:3].all() and not on[-1]  # the bottom leaves the 3 cm band after 0.06 s
    np.testing.assert_allclose(r.series["vertical_speed"][1:-1, 0], 0.5, rtol=1e-9)
    assert not r.series["planted"].any() and not r.series["skating"].any()
    assert r.summary["foot_skating_ratio"] == 0.0
    flat = free_qpos(np.c_[x, np.zeros(T), np.full(T, 0.05)])
    r2 = contact.run(CheckContext(m, flat, fps), bodies=[1])
    assert r2.series["planted"].all() and r2.summary["foot_skating_ratio"] == 1.0
    np.testing.assert_allclose(r2.series["slide_velocity"][..., 0], 0.5, rtol=1e-9)


def test_absolute_contact_height_override():
    m = single_geom(G.mjGEOM_SPHERE, [0.05], scale=2.0)
    q = free_qpos([[0, 0, 0.05 + 0.04]])
    ctx = CheckContext(m, q, 30.0)
    assert ctx.scale == 2.0
    assert contact.run(ctx, bodies=[1]).series["in_contact"][0, 0]  # 4 cm < 6 cm
    r = contact.run(ctx, bodies=[1], options=CheckOptions(contact_height=0.03))
    assert not r.series["in_contact"][0, 0]
    assert r.thresholds["contact_height_m"] == 0.03


def _robot(names_with_geoms):
    spec = mujoco.MjSpec()
    base = spec.worldbody.add_body(name="base", pos=[0, 0, 1])
    base.add_freejoint()
    base.add_geom(type=G.mjGEOM_BOX, size=[0.1, 0.1, 0.1])
    for name, chain in names_with_geoms:
        parent = base
        for i, link in enumerate(chain):
            b = parent.add_body(name=f"{name}_{link}", pos=[0, 0.1 if name == "l" else -0.1, -0.3])
            b.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
            b.add_geom(type=G.mjGEOM_SPHERE, size=[0.03 + 0.01 * i, 0, 0])
            parent = b
    return spec.compile()


def test_default_contact_bodies_by_hints_then_lowest_leaves():
    m = _robot(
        [("l", ["hip", "ankle_pitch", "ankle_roll"]), ("r", ["hip", "ankle_pitch", "ankle_roll"])]
    )
    ids, src = contact.resolve_contact_bodies(m)
    assert src == "name hints"
    assert [m.body(int(i)).name for i in ids] == ["l_ankle_roll", "r_ankle_roll"]
    m2 = _robot([("l", ["thigh", "calf"]), ("r", ["thigh", "calf"])])
    ids2, src2 = contact.resolve_contact_bodies(m2)
    assert src2 == "lowest leaves"
    assert [m2.body(int(i)).name for i in ids2] == ["l_calf", "r_calf"]


def test_unknown_contact_body_lists_valid_names():
    m = biped()
    with pytest.raises(InputError, match=r"unknown contact body 'paw'.*l_foot"):
        contact.resolve_contact_bodies(m, ["paw"])
    ids, src = contact.resolve_contact_bodies(m, ["r_foot", "l_shin"])
    assert src == "given" and sorted(m.body(int(i)).name for i in ids) == ["l_shin", "r_foot"]
