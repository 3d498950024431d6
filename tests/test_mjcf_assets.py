"""mjcf.build on every bundled asset and the CMU human, both joint types.

MuJoCo's body positions from ``JointMap.to_qpos(clip)`` must equal the numpy FK of
the clip on every clip (frames subsampled to keep this fast), the rest pose must be
free of self-contact, and the clips must lie inside the limits inferred from them.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

import act_phys
import mjcf
from act_phys.checks.base import CONTACT_SITE_PREFIX
from mjcf.collision import self_contacts
from mjcf.options import BuildOptions

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
ASSETS = ("fox", "horse", "bird", "spider", "snake", "cmu")
#: Frames compared per clip.
FRAMES = 12


@pytest.fixture(scope="module")
def sources() -> dict[str, tuple]:
    out = {}
    for name in ASSETS:
        if name == "cmu":
            m = act_phys.load(DATA / "cmu_01_01.bvh")
            out[name] = (m.skeleton, None, {m.name: m})
        else:
            a = act_phys.load_asset(DATA / f"{name}-animations.glb")
            out[name] = (a.skeleton, a, dict(a.clips))
    return out


def _subsample(m: act_phys.Motion) -> act_phys.Motion:
    return m.slice(0, None, max(1, m.num_frames // FRAMES))


def _xpos(built: mjcf.Built, qpos: np.ndarray) -> np.ndarray:
    model, jm = built.model, built.joint_map
    d = mujoco.MjData(model)
    ids = jm.body_ids(model)
    out = np.empty((len(qpos), len(ids), 3))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        out[t] = d.xpos[ids]
    return out


def _within_limits(built: mjcf.Built, q: np.ndarray) -> bool:
    m = built.model
    for j in np.flatnonzero(m.jnt_limited):
        lo, hi = m.jnt_range[j]
        a = m.jnt_qposadr[j]
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            v = np.linalg.norm(q[:, a + 1 : a + 4], axis=1)
            angle = 2 * np.arctan2(v, np.abs(q[:, a]))
            if angle.max() > hi + 1e-9:
                return False
        elif q[:, a].min() < lo - 1e-9 or q[:, a].max() > hi + 1e-9:
            return False
    return True


@pytest.mark.parametrize("joint_type", ["ball", "hinge3"])
@pytest.mark.parametrize("name", ASSETS)
def test_asset_builds_and_matches_fk(sources, name: str, joint_type: str) -> None:
    sk, asset, clips = sources[name]
    built = mjcf.build(sk, asset, list(clips.values()), BuildOptions(joint_type=joint_type))
    jm = built.joint_map
    s = sk.scale
    assert built.model.nbody == sk.num_joints + 1
    assert self_contacts(built.model) == [], "rest pose must be free of self-contact"
    assert built.info["contact_bodies"], "every character stands on something"
    srcs = [g["radius_source"] for g in built.info["geoms"]]
    if asset is None:
        assert set(srcs) == {"bone-length"}
    else:  # a few bones dominate only one or two vertices and use the length rule;
        # "mesh, skin floor": fitted to the mesh, then thinned to stay above the skin
        assert sum(s.startswith("mesh") for s in srcs) >= 0.8 * len(srcs)
    for clip in clips.values():
        m = _subsample(clip)
        q = jm.to_qpos(m)
        assert _within_limits(built, q), f"{clip.name} leaves its own inferred limits"
        xpos = _xpos(built, q)
        # What the model represents (translations below the slide threshold dropped) ...
        represented = jm.to_motion(q, m.fps).positions()
        assert np.abs(xpos - represented).max() < 1e-9 * s
        # ... differs from the clip by no more than those dropped translations add up to.
        # (A folded static root follows its child: compare every other joint.)
        first = 1 if len(sk.children[0]) == 1 and m.translations is not None else 0
        bound = (sk.depth.max() + 1) * jm.translation_residual(m) + 1e-9 * s
        assert np.abs(xpos - m.positions())[:, first:].max() <= bound
        assert jm.translation_residual(m) <= 1e-4 * s


@pytest.mark.parametrize("name", ASSETS)
def test_asset_exact_with_all_translations(sources, name: str) -> None:
    """With ``translation_tol=0`` every translating joint gets slides and MuJoCo
    reproduces each clip itself to 1e-9 of the character's scale."""
    sk, asset, clips = sources[name]
    jt = "hinge3" if name in ("fox", "cmu") else "ball"
    built = mjcf.build(
        sk, asset, list(clips.values()), BuildOptions(joint_type=jt, translation_tol=0.0)
    )
    for clip in clips.values():
        m = _subsample(clip)
        q = built.joint_map.to_qpos(m)
        # Every joint but a folded static root (see Motion.fold_translations).
        first = 1 if len(sk.children[0]) == 1 and m.translations is not None else 0
        err = np.abs(_xpos(built, q)[:, first:] - m.positions()[:, first:]).max()
        assert err < 1e-9 * sk.scale


def test_gltf_rig_root_has_no_fake_bone(sources) -> None:
    """The armature root's bone up to the hips dominates no vertex: no geometry, a
    placeholder inertia; the hips' translation moves the root (the free joint), so
    the hips need no slide joints and the root follows them rigidly."""
    sk, asset, clips = sources["fox"]
    built = mjcf.build(sk, asset, list(clips.values()))
    assert sk.names[0] in built.info["massless_bodies"]
    assert sk.names[1] not in built.info["slide_joints"]
    assert built.model.body(sk.names[0]).geomnum[0] == 0
    q = built.joint_map.to_qpos(clips["Walk"])
    xpos = _xpos(built, q)
    d = np.linalg.norm(xpos[:, 1] - xpos[:, 0], axis=1)
    np.testing.assert_allclose(d, np.linalg.norm(sk.offsets[1]), atol=1e-9 * sk.scale)
    # The root's free joint carries the walk: it moves as far as the hips do.
    hips = clips["Walk"].positions()[:, 1]
    np.testing.assert_allclose(np.ptp(q[:, 0:3], axis=0), np.ptp(hips, axis=0), atol=0.2 * sk.scale)


def test_snake_belly_and_quadruped_feet(sources) -> None:
    sk, asset, clips = sources["snake"]
    b = mjcf.build(sk, asset, list(clips.values()))
    tails = [c["body"] for c in b.info["contact_bodies"] if c["body"].startswith("tail")]
    assert len(tails) >= 18
    sk, asset, clips = sources["horse"]
    b = mjcf.build(sk, asset, list(clips.values()))
    bodies = [c["body"] for c in b.info["contact_bodies"]]
    assert {"front_leg_leaf_l", "front_leg_leaf_r", "back_leg_leaf_l", "back_leg_leaf_r"} <= set(
        bodies
    )
    assert all("leg" in n for n in bodies), bodies
    for n in bodies:
        assert b.model.site(CONTACT_SITE_PREFIX + n).bodyid[0] == b.model.body(n).id


def test_hull_geometry_folder(sources, tmp_path) -> None:
    sk, asset, clips = sources["spider"]
    cap = 32
    built = mjcf.build(
        sk, asset, [clips["Walk"]], BuildOptions(geometry="hull", hull_max_faces=cap)
    )
    model = built.model
    n_mesh = int(np.sum(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH))
    assert n_mesh == len(built.meshes) > 0
    for _, f in built.meshes.values():
        assert len(f) <= cap
    assert self_contacts(model) == []
    out = built.save(tmp_path / "spider")
    assert len(list((out / "assets").glob("*.stl"))) == n_mesh
    reloaded, jm = mjcf.load_model_folder(out)
    assert jm.nq == model.nq
    np.testing.assert_allclose(reloaded.body_mass, model.body_mass, rtol=1e-4)
    assert reloaded.nmesh == model.nmesh
