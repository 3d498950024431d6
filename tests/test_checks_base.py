"""CheckContext: the one pass and the frames composed from it equal MuJoCo's."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from _checks_models import G, biped, single_geom, two_capsules

from act_phys.checks import contact
from act_phys.checks.base import CheckContext, CheckOptions, model_scale
from act_phys.errors import InputError


def _random_biped_qpos(m, T=6, seed=0):
    rng = np.random.default_rng(seed)
    q = np.tile(m.qpos0, (T, 1))
    q[:, :3] += rng.normal(0, 0.1, (T, 3))
    q[:, 7:] += 0.4 * rng.standard_normal((T, m.nq - 7))
    for adr in (10, 15):  # the ankle ball joints' quaternions
        q[:, adr : adr + 4] /= np.linalg.norm(q[:, adr : adr + 4], axis=1, keepdims=True)
    q[:, 3:7] = rng.standard_normal((T, 4))
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    return q


def test_composed_frames_equal_mujoco():
    m = biped()
    q = _random_biped_qpos(m)
    ctx = CheckContext(m, q, 30.0)
    d = mujoco.MjData(m)
    for t in range(len(q)):
        d.qpos[:] = q[t]
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(ctx.xpos[t], d.xpos, atol=1e-15)
        np.testing.assert_allclose(ctx.geom_xpos[t], d.geom_xpos, atol=1e-14)
        np.testing.assert_allclose(ctx.geom_xmat[t], d.geom_xmat, atol=1e-14)
        np.testing.assert_allclose(ctx.site_xpos[t], d.site_xpos, atol=1e-14)
        np.testing.assert_allclose(ctx.xipos[t], d.xipos, atol=1e-14)
        np.testing.assert_allclose(ctx.com[t], d.subtree_com[0], atol=1e-14)


@pytest.mark.parametrize(
    "gtype,size",
    [
        (G.mjGEOM_SPHERE, [0.1]),
        (G.mjGEOM_CAPSULE, [0.05, 0.2]),
        (G.mjGEOM_CYLINDER, [0.08, 0.15]),
        (G.mjGEOM_BOX, [0.1, 0.2, 0.05]),
        (G.mjGEOM_ELLIPSOID, [0.1, 0.2, 0.05]),
    ],
)
def test_height_only_path_equals_point_path(gtype, size):
    m = single_geom(gtype, size)
    rng = np.random.default_rng(2)
    q = np.zeros((20, 7))
    q[:, :3] = rng.uniform(-1, 1, (20, 3))
    q[:, 3:] = rng.standard_normal((20, 4))
    q[:, 3:] /= np.linalg.norm(q[:, 3:], axis=1, keepdims=True)
    ctx = CheckContext(m, q, 30.0)
    z = contact.geom_lowest_z(m, np.array([1]), ctx.xpos, ctx.xmat)
    z2, p = contact.geom_lowest(m, np.array([1]), ctx.geom_xpos, ctx.geom_xmat)
    np.testing.assert_allclose(z, z2, atol=1e-14)
    np.testing.assert_allclose(p[..., 2], z2, atol=1e-14)


def test_biped_heights_match_between_paths():
    m = biped()
    ctx = CheckContext(m, _random_biped_qpos(m, seed=3), 30.0)
    allb = contact.physical_bodies(m)
    low = contact.lowest_geometry(ctx, allb)
    np.testing.assert_allclose(contact.lowest_heights(ctx, allb), low.height, atol=1e-14)
    np.testing.assert_allclose(low.point[..., 2], low.height, atol=1e-14)


def test_contacts_are_collected_in_the_pass():
    m = two_capsules(-0.02)
    ctx = CheckContext(m, np.tile(m.qpos0, (4, 1)), 30.0)
    c = ctx.contacts
    assert len(c) >= 4 and set(c.frame.tolist()) == {0, 1, 2, 3}
    np.testing.assert_allclose(-c.dist, 0.02, atol=1e-6)
    assert {tuple(sorted(b)) for b in c.body.tolist()} == {(1, 2)}


def test_options_validate():
    with pytest.raises(InputError, match="skate_speed_rel"):
        CheckOptions(skate_speed_rel=float("nan"))
    with pytest.raises(InputError, match="worst"):
        CheckOptions(worst=-1)
    assert CheckOptions(contact_height=0.05).absolute("contact_height", 2.0) == 0.05
    assert CheckOptions().absolute("contact_height", 2.0) == pytest.approx(0.06)


ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"


def test_robot_scale_is_the_root_to_feet_drop():
    spec = mujoco.MjSpec()
    base = spec.worldbody.add_body(name="base", pos=[0, 0, 1])
    base.add_freejoint()
    base.add_geom(type=G.mjGEOM_BOX, size=[0.1, 0.1, 0.1])
    for side, y in (("l", 0.1), ("r", -0.1)):
        parent = base
        for link in ("hip", "knee", "ankle"):
            parent = parent.add_body(
                name=f"{side}_{link}", pos=[0, y if link == "hip" else 0, -0.3]
            )
            parent.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
            parent.add_geom(type=G.mjGEOM_SPHERE, size=[0.05, 0, 0])
    m = spec.compile()
    # ankles 0.9 m below the base origin, their spheres 5 cm lower still
    assert model_scale(m) == pytest.approx(0.95)


@pytest.mark.skipif(not (ROBOTS / "unitree_g1" / "g1.xml").is_file(), reason="no G1 model")
def test_unitree_g1_contact_bodies_and_scale():
    m = mujoco.MjModel.from_xml_path(str(ROBOTS / "unitree_g1" / "g1.xml"))
    ids, src = contact.resolve_contact_bodies(m)
    assert src == "name hints"
    assert [m.body(int(i)).name for i in ids] == ["left_ankle_roll_link", "right_ankle_roll_link"]
    assert 0.7 < model_scale(m) < 0.85


def test_callers_qpos_stays_writable_and_unchanged():
    import act_phys

    m = biped()
    q = _random_biped_qpos(m)
    before = q.copy()
    ctx = CheckContext(m, q, 30.0)
    assert q.flags.writeable and not ctx.qpos.flags.writeable
    assert not np.shares_memory(ctx.qpos, q)
    q[0, 0] += 1.0  # the caller may keep editing its array ...
    np.testing.assert_array_equal(ctx.qpos, before)  # ... without changing the context's
    act_phys.check(m, q, 30.0)
    assert q.flags.writeable
