"""Dynamics check: analytic cases and a MuJoCo forward simulation as reference."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from act_phys.checks import dynamics
from act_phys.checks.base import CheckContext
from act_phys.errors import InputError

G = 9.81
M_BODY = 2.0  # kg of the ball
M_ARM = 1.0  # kg of the rigid arm
FOOT_DROP = 0.5  # contact point below the body origin, m


def ball_model(*, arm: bool = False, offset: float = 0.0, free: bool = True) -> mujoco.MjModel:
    """A ball on a free joint with a contact site ``FOOT_DROP`` below it, shifted by
    ``offset`` along x; with ``arm`` a hinged capsule that moves the centre of mass off
    the root origin."""
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, -G]
    body = spec.worldbody.add_body(name="ball", pos=[0, 0, 1.0])
    if free:
        body.add_freejoint(name="root")
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], mass=M_BODY)
    body.add_site(name="contact:ball", pos=[offset, 0.0, -FOOT_DROP])
    if arm:
        a = body.add_body(name="arm", pos=[0.1, 0, 0])
        a.add_joint(name="elbow", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
        a.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0.4, 0, 0],
            size=[0.03, 0, 0],
            mass=M_ARM,
        )
    return spec.compile()


def still(model: mujoco.MjModel, T: int = 12, xyz=(0.0, 0.0, 1.0)) -> np.ndarray:
    q = np.tile(model.qpos0, (T, 1))
    q[:, :3] = xyz
    return q


def test_free_fall_needs_no_wrench():
    m = ball_model()
    fps, T = 60.0, 40
    t = np.arange(T) / fps
    q = np.tile(m.qpos0, (T, 1))
    q[:, :3] = np.array([0.1, -0.2, 3.0]) + np.outer(t, [1.5, -0.5, 2.0])
    q[:, 2] -= 0.5 * G * t**2
    # constant spin of an isotropic ball is torque-free
    w = np.array([0.3, -1.1, 2.0])
    for i, ti in enumerate(t):
        mujoco.mju_axisAngle2Quat(q[i, 3:7], w / np.linalg.norm(w), np.linalg.norm(w) * ti)
    r = dynamics.run(CheckContext(m, q, fps))
    assert r.summary["residual_force_ratio_max"] < 1e-6
    assert r.summary["residual_torque_ratio_max"] < 1e-6
    assert r.summary["support_frames"] == 0


def test_root_armature_and_damping_are_ignored():
    # simulation padding on the free joint is no force the ground must supply
    m = ball_model()
    m.dof_armature[:6] = 0.5
    m.dof_damping[:6] = 3.0
    fps, T = 60.0, 20
    t = np.arange(T) / fps
    q = np.tile(m.qpos0, (T, 1))
    q[:, :3] = np.outer(t, [1.0, 0.0, 2.0]) + np.array([0, 0, 3.0])
    q[:, 2] -= 0.5 * G * t**2
    r = dynamics.run(CheckContext(m, q, fps))
    assert r.summary["residual_force_ratio_max"] < 1e-6
    assert m.dof_armature[0] == 0.5  # the caller's model is untouched


def test_free_fall_articulated_rigid():
    # centre of mass off the root origin: the torque transfer to the CoM must be right
    m = ball_model(arm=True)
    fps, T = 30.0, 20
    t = np.arange(T) / fps
    q = np.tile(m.qpos0, (T, 1))
    q[:, 7] = 0.7  # elbow held bent
    q[:, :3] = np.outer(t, [0.4, 0.0, 1.0]) + np.array([0, 0, 2.0])
    q[:, 2] -= 0.5 * G * t**2
    r = dynamics.run(CheckContext(m, q, fps))
    assert r.summary["residual_force_ratio_max"] < 1e-6
    assert r.summary["residual_torque_ratio_max"] < 1e-6
    assert r.summary["mass_kg"] == pytest.approx(M_BODY + M_ARM)


def test_standing_over_contact_is_explained():
    m = ball_model()
    q = still(m)
    body = m.body("ball").id
    r = dynamics.run(
        CheckContext(m, q, 30.0),
        contact_bodies=[body],
        in_contact=np.ones((12, 1)),
        point_source="site",
    )
    assert r.summary["residual_force_ratio_max"] < 1e-9
    assert r.summary["residual_torque_ratio_max"] < 1e-9
    np.testing.assert_allclose(r.series["grf"][:, 0], [[0, 0, M_BODY * G]] * 12, atol=1e-9)
    assert r.summary["com_outside_support_mm_max"] == pytest.approx(0.0, abs=1e-9)


def test_standing_rigid_arm_contact_under_com():
    m = ball_model(arm=True)
    q = still(m)
    q[:, 7] = 0.4
    d = mujoco.MjData(m)
    d.qpos[:] = q[0]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    c = d.subtree_com[1].copy()
    pts = np.tile([c[0], c[1], 0.0], (12, 1, 1))
    r = dynamics.run(
        CheckContext(m, q, 30.0),
        contact_bodies=[1],
        in_contact=np.ones((12, 1), bool),
        contact_points=pts,
    )
    assert r.summary["residual_force_ratio_max"] < 1e-9
    assert r.summary["residual_torque_ratio_max"] < 1e-9


@pytest.mark.parametrize("offset", [0.05, 0.2])
def test_offset_contact_leaves_analytic_torque(offset):
    m = ball_model(offset=offset)
    q = still(m)
    ctx = CheckContext(m, q, 30.0)
    r = dynamics.run(
        ctx, contact_bodies=[1], in_contact=np.ones((12, 1), bool), point_source="site"
    )
    tau = r.series["residual_torque"]
    # gravity's moment about the contact point is m g d about -y; its complement remains
    np.testing.assert_allclose(np.linalg.norm(tau, axis=1), M_BODY * G * offset, rtol=1e-6)
    assert r.summary["residual_torque_ratio_mean"] == pytest.approx(offset / ctx.scale, rel=1e-6)
    assert r.summary["residual_force_ratio_max"] < 1e-6
    assert r.summary["com_outside_support_mm_mean"] == pytest.approx(1000 * offset)


def test_hovering_needs_full_weight():
    m = ball_model()
    q = still(m)
    r = dynamics.run(
        CheckContext(m, q, 30.0),
        contact_bodies=[1],
        in_contact=np.zeros((12, 1)),
        point_source="site",
    )
    np.testing.assert_allclose(r.series["residual_force_ratio"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(r.series["residual_force"], [[0, 0, M_BODY * G]] * 12, rtol=1e-12)
    assert r.summary["residual_torque_ratio_max"] < 1e-12
    assert r.summary["support_frames"] == 0
    assert r.summary["com_outside_support_mm_mean"] is None


def sliding(a: float, heading: float = 0.0, T: int = 20, fps: float = 30.0):
    m = ball_model()
    t = np.arange(T) / fps
    q = still(m, T)
    q[:, 0] = 0.5 * a * t**2 * np.cos(heading)
    q[:, 1] = 0.5 * a * t**2 * np.sin(heading)
    return dynamics.run(
        CheckContext(m, q, fps),
        contact_bodies=[1],
        in_contact=np.ones((T, 1)),
        mu=0.8,
        point_source="site",
    )


def test_sliding_within_friction_is_explained():
    a = 0.5 * G  # below mu g
    r = sliding(a)
    assert r.summary["residual_force_ratio_max"] < 1e-6
    # friction m a at the point FOOT_DROP below the CoM pitches the ball: m a h remains
    np.testing.assert_allclose(
        np.linalg.norm(r.series["residual_torque"], axis=1), M_BODY * a * FOOT_DROP, rtol=1e-6
    )


def test_sliding_beyond_friction_leaves_cone_distance():
    mu, a = 0.8, 1.2 * G
    r = sliding(a)
    # distance from (m a, 0, m g) to the pyramid edge (mu, 0, 1) / sqrt(1 + mu^2)
    expect = M_BODY * (a - mu * G) / np.sqrt(1 + mu**2)
    np.testing.assert_allclose(
        np.linalg.norm(r.series["residual_force"], axis=1), expect, rtol=1e-6
    )
    e = np.array([mu, 0, 1]) / np.sqrt(1 + mu**2)
    f = (np.array([a, 0, G]) @ e) * e * M_BODY
    np.testing.assert_allclose(r.series["grf"][:, 0], np.tile(f, (20, 1)), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(
        np.linalg.norm(r.series["residual_torque"], axis=1), f[0] * FOOT_DROP, rtol=1e-6
    )


def test_pyramid_tolerance_between_edges():
    # midway between two of the 8 edges the pyramid admits mu cos(pi/8) = 0.924 mu only
    mu = 0.8
    ok = sliding(0.9 * mu * G, heading=np.pi / 8)
    assert ok.summary["residual_force_ratio_max"] < 1e-6
    short = sliding(0.95 * mu * G, heading=np.pi / 8)
    # the face's plane: distance = m g (a/g - mu cos(pi/8)) cos(phi) with tan(phi) = mu cos(pi/8)
    mc = mu * np.cos(np.pi / 8)
    expect = M_BODY * G * (0.95 * mu - mc) / np.sqrt(1 + mc**2)
    assert short.summary["residual_force_ratio_mean"] == pytest.approx(
        expect / (M_BODY * G), rel=1e-6
    )


def _pushed_errors(sub: int, T: int) -> tuple[float, float]:
    """Max error of the recovered residual force and torque on a passive articulated
    body pushed by a known external wrench, integrated by MuJoCo (RK4, 0.2 ms steps)
    and sampled every ``sub`` steps."""
    m = ball_model(arm=True)
    m.opt.timestep = 2e-4
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    d.qpos[:3] = [0, 0, 2]
    d.qvel[:] = [0.2, 0.1, 0.5, 0.3, -0.4, 0.2, 2.0]
    F = np.array([3.0, -2.0, 25.0])
    tau = np.array([0.5, 1.0, -0.3])
    d.xfrc_applied[1, :3] = F  # acts at the ball's centre of mass (its origin)
    d.xfrc_applied[1, 3:] = tau
    q = np.empty((T, m.nq))
    applied_about_com = np.empty((T, 3))
    for t in range(T):
        mujoco.mj_forward(m, d)
        q[t] = d.qpos
        applied_about_com[t] = tau + np.cross(d.xipos[1] - d.subtree_com[1], F)
        for _ in range(sub):
            mujoco.mj_step(m, d)
    r = dynamics.run(CheckContext(m, q, 1.0 / (sub * m.opt.timestep)))
    inner = slice(1, T - 1)  # the ends copy their neighbour's acceleration
    ef = np.abs(r.series["residual_force"][inner] - F).max()
    et = np.abs(r.series["residual_torque"][inner] - applied_about_com[inner]).max()
    return float(ef), float(et)


def test_matches_forward_simulation_with_external_wrench():
    ef10, et10 = _pushed_errors(10, 60)  # 500 fps over 0.12 s
    ef5, et5 = _pushed_errors(5, 120)  # 1000 fps over the same 0.12 s
    # the applied force is 25 N: recovered to 1e-4 of it at 500 fps ...
    assert ef10 < 2.5e-3 and et10 < 5e-4
    # ... and the error is the central differences' O(dt^2): halving dt quarters it
    assert 3.5 < ef10 / ef5 < 4.5
    assert 3.5 < et10 / et5 < 4.5


def test_edge_wrench_equals_jacobian_transpose():
    """The wrench (e, (p - c) x e) about the CoM is the root rows of J(p)^T e."""
    m = ball_model(arm=True)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    d.qpos[:] = rng.normal(size=m.nq)
    d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    p = np.array([0.3, -0.1, 0.05])
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jacp, None, p, 2)
    c = d.subtree_com[1]
    R = d.xmat[1].reshape(3, 3)
    for e in dynamics.cone_edges_world(0.8, 8):
        gen = jacp[:, :6].T @ e
        # the check's conversion of root rows to a world torque about the CoM
        tau_c = R @ gen[3:] + np.cross(d.xanchor[0] - c, gen[:3])
        np.testing.assert_allclose(gen[:3], e, atol=1e-12)
        np.testing.assert_allclose(tau_c, np.cross(p - c, e), atol=1e-12)


def test_two_feet_support_polygon_and_lowest_geometry():
    spec = mujoco.MjSpec()
    root = spec.worldbody.add_body(name="pelvis", pos=[0, 0, 1])
    root.add_freejoint()
    root.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], mass=5)
    # a belly in front moves the centre of mass forward of the line between the feet
    root.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], pos=[0.06, 0, 0.2], mass=5)
    for name, y in (("lfoot", 0.1), ("rfoot", -0.1)):
        f = root.add_body(name=name, pos=[0, y, -0.98])
        f.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.04, 0.02], mass=0.5)
    m = spec.compile()
    q = still(m, 6, xyz=(0.3, -0.2, 1.0))
    ctx = CheckContext(m, q, 30.0)
    feet = [m.body("lfoot").id, m.body("rfoot").id]
    pts = dynamics.body_contact_points(ctx, feet)
    # a flat box stands on the centre of its bottom face
    np.testing.assert_allclose(pts[0], [[0.3, -0.1, 0.0], [0.3, -0.3, 0.0]], atol=1e-12)
    r = dynamics.run(ctx, contact_bodies=feet)  # labels from the default height test
    assert r.summary["support_frames"] == 6
    d = mujoco.MjData(m)
    d.qpos[:] = q[0]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    ahead_mm = 1000 * (d.subtree_com[1, 0] - 0.3)
    assert ahead_mm == pytest.approx(1000 * 0.3 / 11, rel=1e-9)
    # 27 mm ahead of the line between the foot centres, but over the 10 cm-long soles:
    # the footprint holds it; the foot centres alone (support="points") do not
    assert r.summary["com_outside_support_mm_max"] == 0.0
    r_pts = dynamics.run(ctx, contact_bodies=feet, support="points")
    assert r_pts.summary["com_outside_support_mm_max"] == pytest.approx(ahead_mm, rel=1e-4)
    # a tilted box stands on its lowest corner
    q2 = q.copy()
    mujoco.mju_axisAngle2Quat(q2[0, 3:7], np.array([1.0, 1.0, 0.0]) / np.sqrt(2), 0.1)
    pts2 = dynamics.body_contact_points(CheckContext(m, q2, 30.0), feet)
    d.qpos[:] = q2[0]
    mujoco.mj_kinematics(m, d)
    g = m.body("lfoot").id
    gid = int(np.flatnonzero(m.geom_bodyid == g)[0])
    R = d.geom_xmat[gid].reshape(3, 3)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    world = d.geom_xpos[gid] + (corners * m.geom_size[gid]) @ R.T
    np.testing.assert_allclose(pts2[0, 0], world[np.argmin(world[:, 2])], atol=1e-12)


def test_distance_outside_hull():
    sq = [[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]
    assert dynamics.distance_outside_hull(sq, [0.5, 0.2]) == 0.0
    assert dynamics.distance_outside_hull(sq, [2.0, 0.5]) == pytest.approx(1.0)
    assert dynamics.distance_outside_hull(sq, [2.0, 2.0]) == pytest.approx(np.sqrt(2))
    assert dynamics.distance_outside_hull([[0, 0], [2, 0]], [1, 0.3]) == pytest.approx(0.3)
    assert dynamics.distance_outside_hull([[1, 1]], [1, 0]) == pytest.approx(1.0)


def test_fixed_base_is_skipped():
    m = ball_model(free=False)
    r = dynamics.run(CheckContext(m, np.zeros((5, m.nq)), 30.0))
    assert r.summary["residual_force_ratio_mean"] is None
    assert "skipped" in r.details


def test_bad_input():
    m = ball_model()
    ctx = CheckContext(m, still(m), 30.0)
    with pytest.raises(InputError, match="in_contact"):
        dynamics.run(ctx, contact_bodies=[1], in_contact=np.ones((3, 1)))
    with pytest.raises(InputError, match="body id"):
        dynamics.run(ctx, contact_bodies=[7])
    with pytest.raises(InputError, match="mu"):
        dynamics.run(ctx, mu=-1)
    arm = ball_model(arm=True)
    with pytest.raises(InputError, match="no site"):
        dynamics.body_contact_points(CheckContext(arm, still(arm), 30.0), [2], "site")
    with pytest.raises(InputError, match="source"):
        dynamics.body_contact_points(ctx, [1], "toes")


def _bound(pts, c):
    """The documented accuracy of support_distance: 2.4e-4 of the farthest point."""
    return 2.4e-4 * np.linalg.norm(pts - c, axis=-1).max()


@pytest.mark.parametrize("B", [1, 2, 6, 40])
def test_support_distance_vectorised_matches_hull(B):
    # support-function search (vectorised) against the monotone-chain hull
    rng = np.random.default_rng(5 + B)
    T = 400
    pts = rng.normal(size=(T, B, 2))
    on = rng.random((T, B)) < 0.6
    c = rng.normal(size=(T, 2)) * (1.5 if B > 2 else 0.5)
    got = dynamics.support_distance(pts, on, c)
    for t in range(T):
        if not on[t].any():
            assert np.isnan(got[t])
            continue
        exact = dynamics.distance_outside_hull(pts[t, on[t]], c[t])
        if exact == 0.0:
            assert got[t] == 0.0  # inside is exactly inside
        else:
            assert got[t] == pytest.approx(exact, abs=_bound(pts[t, on[t]], c[t]))
    if B > 2:
        assert np.sum(got == 0) > 20 and np.sum(got > 0) > 100  # both cases exercised


def test_support_distance_near_a_long_edge():
    # just outside the middle of a 30 cm edge, the hardest case for sampled directions
    sq = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.1], [0.0, 0.1]])
    for gap in (1e-4, 1e-3, 0.01):
        c = np.array([[0.15, -gap]])
        got = dynamics.support_distance(sq[None], np.ones((1, 4), bool), c)[0]
        assert got == pytest.approx(gap, abs=_bound(sq, c[0]))


def capsule_foot(r=0.03, half=0.1, fromto=None, com_xy=(0.0, 0.0)):
    """A heavy ball 1 m up above ``com_xy`` and a light capsule foot on the floor."""
    spec = mujoco.MjSpec()
    spec.option.gravity = [0.0, 0.0, -G]
    root = spec.worldbody.add_body(name="pelvis", pos=[com_xy[0], com_xy[1], 1.0])
    root.add_freejoint()
    root.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0, 0], mass=10.0)
    foot = root.add_body(name="foot", pos=[-com_xy[0], -com_xy[1], -1.0])
    ft = fromto if fromto is not None else [-half, 0, r, half, 0, r]
    foot.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=ft, size=[r, 0, 0], mass=1e-6)
    return spec.compile()


@pytest.mark.parametrize(
    "com_xy,band,expect",
    [
        ((-0.09, 0.0), 0.04, 0.0),  # over the heel end: inside (one lowest point would not be)
        ((0.0, 0.05), 0.04, 0.05 - 0.03),  # beside the sole: band >= r, half-width r
        ((0.0, 0.05), 0.01, 0.05 - np.sqrt(2 * 0.03 * 0.01 - 0.01**2)),  # thinner band
        ((0.2, 0.0), 0.04, 0.2 - 0.1 - 0.03),  # beyond the toe cap
    ],
)
def test_footprint_of_a_flat_capsule(com_xy, band, expect):
    m = capsule_foot(com_xy=com_xy)
    ctx = CheckContext(m, still(m, 4, xyz=(com_xy[0], com_xy[1], 1.0)), 30.0)
    foot = m.body("foot").id
    r = dynamics.run(
        ctx, contact_bodies=[foot], in_contact=np.ones((4, 1), bool), contact_height=band
    )
    assert r.summary["com_outside_support_mm_max"] == pytest.approx(
        1000 * expect, abs=1000 * 2.4e-4 * 0.25 + 1e-9
    )


def test_footprint_of_a_capsule_on_its_end():
    # a capsule standing upright: only the disk where its lower cap dips into the band
    r, band = 0.03, 0.01
    rho = np.sqrt(2 * r * band - band**2)
    m = capsule_foot(fromto=[0, 0, r, 0, 0, r + 0.2], com_xy=(0.05, 0.0))
    ctx = CheckContext(m, still(m, 3, xyz=(0.05, 0.0, 1.0)), 30.0)
    foot = m.body("foot").id
    xy, radius, mask = dynamics.support_footprint(ctx, [foot], np.ones((3, 1), bool), band)
    # the contact point and the lower cap's disk, both under the axis; the upper cap
    # (20 cm up) and the middle are out of the band
    assert mask[0].sum() == 2
    np.testing.assert_allclose(xy[0][mask[0]], 0.0, atol=1e-12)
    np.testing.assert_allclose(radius[0][mask[0]].max(), rho, atol=1e-12)
    r1 = dynamics.run(
        ctx, contact_bodies=[foot], in_contact=np.ones((3, 1), bool), contact_height=band
    )
    # a disk's support function is exact: the gap is 5 cm - rho, to the search's
    # accuracy (2.4e-4 of the farthest point)
    got = r1.summary["com_outside_support_mm_max"] / 1000
    assert got == pytest.approx(0.05 - rho, abs=2.4e-4 * (0.05 + rho))


def test_support_distance_of_disks_is_exact():
    # two disks of radius 0.1 at x = 0 and x = 1: the hull is a stadium
    P = np.array([[[0.0, 0.0], [1.0, 0.0]]] * 4)
    rad = np.full((4, 2), 0.1)
    c = np.array([[0.5, 0.3], [0.5, 0.05], [1.4, 0.0], [-0.2, 0.2]])
    got = dynamics.support_distance(P, np.ones((4, 2), bool), c, rad)
    expect = [0.2, 0.0, 0.3, np.hypot(0.2, 0.2) - 0.1]
    np.testing.assert_allclose(got, expect, atol=2.4e-4 * 1.5)
    assert got[1] == 0.0
