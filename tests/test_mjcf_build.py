"""mjcf.build on skeletons made in code: structure, masses, contacts, filtering,
limits, actuators, failures, and the model folder."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

import mjcf
from act_phys.checks.base import CONTACT_SITE_PREFIX, SCALE_NUMERIC, model_scale
from act_phys.errors import InputError, ModelBuildError, SkeletonError
from act_phys.motion import Motion
from act_phys.skeleton import Skeleton
from mjcf import builder, synthetic
from mjcf.collision import self_contacts
from mjcf.inertia import placeholder_inertia
from mjcf.options import BuildOptions


@pytest.fixture(scope="module")
def biped_built() -> mjcf.Built:
    sk = synthetic.biped()
    return mjcf.build(sk, motions=[synthetic.random_motion(sk, 40, amplitude=0.5)])


def _contact_sites(model: mujoco.MjModel) -> list[str]:
    names = [model.site(i).name for i in range(model.nsite)]
    return [n[len(CONTACT_SITE_PREFIX) :] for n in names if n.startswith(CONTACT_SITE_PREFIX)]


@pytest.mark.parametrize("joint_type", ["ball", "hinge3"])
@pytest.mark.parametrize(
    "make", [synthetic.chain, synthetic.biped, synthetic.snake, synthetic.dragon]
)
def test_synthetic_skeletons_build(make, joint_type: str) -> None:
    sk = make()
    m = synthetic.random_motion(sk, 30, seed=2)
    b = mjcf.build(sk, motions=[m], options=BuildOptions(joint_type=joint_type))
    model = b.model
    assert model.nbody == sk.num_joints + 1
    ids = b.joint_map.body_ids(model)
    assert [model.body(int(i)).name for i in ids] == list(b.joint_map.body_names)
    # MuJoCo numbers bodies depth-first; the parent of each body is its joint's parent.
    parents = [int(model.body_parentid[int(i)]) for i in ids[1:]]
    assert parents == [int(ids[int(p)]) for p in sk.parents[1:]]
    # Root: a free joint; every other body one ball or three hinges.
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    per_body = 1 if joint_type == "ball" else 3
    assert model.njnt == 1 + per_body * (sk.num_joints - 1)
    # Rest pose is free of self-contact, and qpos0 stands on the floor.
    assert self_contacts(model) == []
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    lows = d.geom_xpos[1:, 2] - model.geom_rbound[1:]
    assert lows.min() <= 1e-9  # bounding spheres reach the floor (z = 0) or below it
    # Everything the checks read is there.
    assert model_scale(model) == pytest.approx(sk.scale)
    assert _contact_sites(model)
    assert all(mass > 0 for mass in model.body_mass[1:])
    assert b.info["total_mass_kg"] == pytest.approx(float(model.body_mass.sum()))
    # MuJoCo's FK from to_qpos equals numpy FK.
    q = b.joint_map.to_qpos(m)
    P = m.positions()
    for t in range(0, len(q), 7):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(model, d)
        assert np.abs(d.xpos[ids] - P[t]).max() < 1e-9 * sk.scale


def test_degenerate_bones_get_no_geometry_and_a_placeholder_inertia() -> None:
    sk = synthetic.dragon()
    b = mjcf.build(sk)
    zero = [j for j in range(1, sk.num_joints) if np.linalg.norm(sk.offsets[j]) < 1e-4 * sk.scale]
    assert zero, "the dragon must have zero-length bones"
    skipped = {(s["body"], s["target"]) for s in b.info["skipped_bones"]}
    for j in zero:
        assert (b.joint_map.body_names[int(sk.parents[j])], sk.names[j]) in skipped
    model = b.model
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            assert model.geom_size[g, 1] > 0  # half-length
    m_ph, _ = placeholder_inertia(sk.scale, b.info["density_kg_m3"])
    for name in b.info["massless_bodies"]:
        assert model.body(name).mass[0] == pytest.approx(m_ph)
        assert model.body(name).geomnum[0] == 0


def test_point_sized_skeletons_compile() -> None:
    """A single joint, and a chain whose joints all coincide, still make a model."""
    one = Skeleton(("only",), np.array([-1]), np.zeros((1, 3)))
    b = mjcf.build(one)
    assert b.model.nbody == 2 and b.model.nq == 7
    same = Skeleton(("a", "b", "c"), np.array([-1, 0, 1]), np.zeros((3, 3)))
    b = mjcf.build(same, motions=[Motion.rest(same, 4)])
    assert b.info["massless_bodies"] == ["a", "b"]
    assert b.model.ngeom == 2  # the floor and the leaf's sphere
    assert self_contacts(b.model) == []


def test_total_mass_override_and_density() -> None:
    sk = synthetic.biped()
    light = mjcf.build(sk, options=BuildOptions(density=500.0))
    heavy = mjcf.build(sk, options=BuildOptions(density=1000.0))
    assert heavy.info["total_mass_kg"] == pytest.approx(2 * light.info["total_mass_kg"], rel=1e-9)
    fixed = mjcf.build(sk, options=BuildOptions(total_mass=70.0))
    assert float(fixed.model.body_mass.sum()) == pytest.approx(70.0, rel=1e-9)
    split = fixed.info["body_mass_kg"]
    assert sum(split.values()) == pytest.approx(70.0, rel=1e-9)
    # Same split, rescaled.
    ratio = {k: v / heavy.info["body_mass_kg"][k] for k, v in split.items()}
    assert np.ptp(list(ratio.values())) < 1e-9
    # Overlaps count once: the union is smaller than the sum of the geoms.
    assert heavy.info["volume_m3"] < heavy.info["geom_volume_sum_m3"]


def test_contact_bodies_biped_snake_and_override(biped_built: mjcf.Built) -> None:
    assert set(_contact_sites(biped_built.model)) == {"LeftFoot", "RightFoot"}
    for c in biped_built.info["contact_bodies"]:
        site = biped_built.model.site(CONTACT_SITE_PREFIX + c["body"])
        assert site.bodyid[0] == biped_built.model.body(c["body"]).id
    # A snake lying on the ground, without motions: its whole belly.
    sk = synthetic.snake()
    b = mjcf.build(sk)
    assert len(_contact_sites(b.model)) >= sk.num_joints - 2
    # Contact sites sit at the bottom of the geometry at rest (on the floor at qpos0).
    d = mujoco.MjData(b.model)
    mujoco.mj_kinematics(b.model, d)
    z = [d.site_xpos[b.model.site(CONTACT_SITE_PREFIX + n).id, 2] for n in _contact_sites(b.model)]
    assert np.abs(z).max() < 0.25 * 0.05 * max(sk.scale, sk.extent / 4) + 1e-9
    over = mjcf.build(sk, options=BuildOptions(contact_bodies=["head", "tail_tip"]))
    assert _contact_sites(over.model) == ["head", "tail_tip"]
    with pytest.raises(InputError, match="nose"):
        mjcf.build(sk, options=BuildOptions(contact_bodies=["nose"]))


def test_rest_overlaps_are_excluded_and_reported() -> None:
    sk = synthetic.dragon()
    b = mjcf.build(sk)
    ex = b.info["excluded_pairs"]
    assert ex["parent_child"] == sk.num_joints - 1
    assert ex["rest_overlap"] == len(ex["pairs"]) == b.model.nexclude > 0
    # Without the excludes, exactly those pairs touch at rest.
    spec = b.spec.copy()
    for e in list(spec.excludes):
        spec.delete(e)
    raw = spec.compile()
    touching = {
        tuple(sorted((raw.body(b1).name, raw.body(b2).name)))
        for b1, b2, _ in self_contacts(raw, margin=0.01 * sk.scale)
    }
    assert touching == {tuple(sorted((p["body1"], p["body2"]))) for p in ex["pairs"]}
    assert self_contacts(b.model) == []


def test_limits_from_a_toml_file(tmp_path) -> None:
    sk = synthetic.biped()
    m = synthetic.random_motion(sk, 30, seed=5)
    path = tmp_path / "limits.toml"
    path.write_text("[joints.LeftLeg]\nmax_deg = 30\n\n[joints.Neck]\nfree = true\n")
    b = mjcf.build(sk, motions=[m], options=BuildOptions(limits=path))
    np.testing.assert_allclose(b.model.joint("LeftLeg").range, [0, np.radians(30)])
    assert not b.model.joint("Neck").limited[0]
    assert b.model.joint("RightLeg").limited[0]  # inferred for the joints not listed
    assert str(path) in b.info["limits"]["source"]


def test_limits_are_written_and_contain_the_reference() -> None:
    sk = synthetic.biped()
    m = synthetic.random_motion(sk, 60, amplitude=1.0, seed=4)
    for jt in ("ball", "hinge3"):
        b = mjcf.build(sk, motions=[m], options=BuildOptions(joint_type=jt))
        model = b.model
        assert b.info["limits"]["limited_joints"] == int(model.jnt_limited.sum()) > 0
        q = b.joint_map.to_qpos(m)
        for j in range(model.njnt):
            if not model.jnt_limited[j]:
                continue
            lo, hi = model.jnt_range[j]
            a = model.jnt_qposadr[j]
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
                w = np.clip(np.abs(q[:, a]), 0, 1)
                angle = 2 * np.arctan2(np.linalg.norm(q[:, a + 1 : a + 4], axis=1), w)
                assert lo == 0 and angle.max() <= hi + 1e-9
            else:
                assert lo - 1e-9 <= q[:, a].min() and q[:, a].max() <= hi + 1e-9
    # Given limits: a cone becomes a box on a hinge triple; per-axis limits need hinges.
    from mjcf.limits import JointLimits

    cone = JointLimits(ball={"LeftLeg": 0.5})
    h = mjcf.build(sk, options=BuildOptions(joint_type="hinge3", limits=cone))
    for axis in "zxy":
        np.testing.assert_allclose(h.model.joint(f"LeftLeg_{axis}").range, [-0.5, 0.5])
    assert h.info["limits"]["limited_joints"] == 3
    box = JointLimits(hinge={"LeftLeg": np.array([[-1, 1], [-0.2, 0.3], [0, 0.1]])})
    with pytest.raises(InputError, match="hinge3"):
        mjcf.build(sk, options=BuildOptions(limits=box))
    free = mjcf.build(sk, motions=[m], options=BuildOptions(limits="none"))
    assert not free.model.jnt_limited.any()
    # 'auto' without reference motions leaves the joints free, and says so.
    none = mjcf.build(sk)
    assert not none.model.jnt_limited.any()
    assert "no reference motions" in none.info["limits"]["source"]


def test_actuators_scale_with_the_mass_they_move() -> None:
    sk = synthetic.biped()
    b = mjcf.build(sk, options=BuildOptions(actuators=True))
    model = b.model
    assert model.nu == 3 * (sk.num_joints - 1)
    kp = {model.actuator(i).name: model.actuator_gainprm[i, 0] for i in range(model.nu)}
    frc = {model.actuator(i).name: model.actuator_forcerange[i, 1] for i in range(model.nu)}
    # A hip moves a whole leg, an ankle only a foot.
    assert kp["LeftUpLeg_x"] > 10 * kp["LeftFoot_x"]
    assert frc["LeftUpLeg_x"] > frc["LeftFoot_x"] > 0
    assert np.all(model.actuator_forcelimited == 1)
    # Position servo: zero control holds the rest pose (no torque at qpos0).
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    assert np.abs(d.actuator_force).max() < 1e-9
    h = mjcf.build(sk, options=BuildOptions(actuators=True, joint_type="hinge3"))
    assert h.model.nu == 3 * (sk.num_joints - 1)
    assert h.model.actuator(0).name == h.model.joint(h.model.actuator_trnid[0, 0]).name
    # Slides are servoed too, so tracking can hold a translating joint.
    m = synthetic.random_motion(sk, 20, translations=(4,))
    s = mjcf.build(sk, motions=[m], options=BuildOptions(actuators=True))
    assert s.model.nu == 3 * (sk.num_joints - 1) + 3
    assert s.model.actuator("Head_tx").trnid[0] == s.model.joint("Head_tx").id


@pytest.mark.parametrize("actuators", [False, True])
def test_simulation_is_stable(actuators: bool) -> None:
    """A second of simulation from the rest pose, passive (a ragdoll falling) or holding
    the rest pose with the servos, stays finite (armature + implicitfast)."""
    sk = synthetic.dragon()
    b = mjcf.build(sk, options=BuildOptions(actuators=actuators))
    assert b.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.all(b.model.dof_armature[6:] > 0)
    d = mujoco.MjData(b.model)
    for _ in range(500):
        mujoco.mj_step(b.model, d)
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    assert np.all(np.isfinite(d.qpos))


def test_slide_joints_where_motions_translate() -> None:
    sk = synthetic.biped()
    m = synthetic.random_motion(sk, 30, translations=(0, 4))
    b = mjcf.build(sk, motions=[m])
    assert b.info["slide_joints"] == ["Head"]
    assert b.joint_map.slides[4]
    none = mjcf.build(sk, motions=[m], options=BuildOptions(translations="none"))
    assert none.info["slide_joints"] == []
    assert none.joint_map.translation_residual(m) > 0


def test_info_is_json_ready(biped_built: mjcf.Built) -> None:
    text = json.dumps(biped_built.info)
    back = json.loads(text)
    for key in (
        "total_mass_kg",
        "body_mass_kg",
        "contact_bodies",
        "excluded_pairs",
        "radii_source",
        "geoms",
        "limits",
        "massless_bodies",
    ):
        assert key in back
    assert back["radii_source"] == "bone-length"


def test_bad_skeletons_raise_skeleton_error() -> None:
    with pytest.raises(SkeletonError, match="cycle"):
        Skeleton.from_unsorted(["a", "b", "c"], [-1, 2, 1], np.zeros((3, 3)))
    with pytest.raises(SkeletonError, match="not finite"):
        Skeleton(("a", "b"), np.array([-1, 0]), np.array([[0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(SkeletonError, match="duplicate"):
        Skeleton(("a", "a"), np.array([-1, 0]), np.zeros((2, 3)))
    with pytest.raises(SkeletonError, match="no joints"):
        Skeleton((), np.zeros(0, dtype=int), np.zeros((0, 3)))
    with pytest.raises(InputError, match="Skeleton"):
        mjcf.build("not a skeleton")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="hull"):
        mjcf.build(synthetic.chain(), options=BuildOptions(geometry="hull"))


def test_bad_options_raise_input_error() -> None:
    for bad in (
        {"joint_type": "universal"},
        {"geometry": "box"},
        {"density": -1.0},
        {"total_mass": 0.0},
        {"limits": "limits.yaml"},
        {"hull_max_faces": 4},
        {"translations": "some"},
        {"radius_percentile": 101.0},
    ):
        with pytest.raises(InputError):
            BuildOptions(**bad)


def test_model_mujoco_refuses_names_the_joint(biped_built: mjcf.Built) -> None:
    spec = biped_built.spec.copy()
    geom = spec.geom("LeftLeg/LeftFoot")
    geom.size = [-0.1, 0.0, 0.0]  # MuJoCo requires positive sizes
    with pytest.raises(ModelBuildError, match="LeftLeg") as info:
        builder._compile(spec, "test")
    assert info.value.joint == "LeftLeg"
    spec = biped_built.spec.copy()
    joint = spec.joint("Spine")
    joint.range = [0.2, 0.5]  # a ball joint's range must start at 0
    joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    with pytest.raises(ModelBuildError, match="ball") as info:
        builder._compile(spec, "test")
    assert info.value.joint == "Spine"


def test_folder_round_trip_and_atomic_failure(
    tmp_path, biped_built: mjcf.Built, monkeypatch
) -> None:
    out = biped_built.save(tmp_path / "model")
    assert sorted(p.name for p in out.iterdir()) == [
        "build_info.json",
        "joint_map.json",
        "model.xml",
    ]
    model, jm = mjcf.load_model_folder(out)
    assert (model.nq, model.nv, model.nbody) == (
        biped_built.model.nq,
        biped_built.model.nv,
        biped_built.model.nbody,
    )
    np.testing.assert_allclose(model.body_mass, biped_built.model.body_mass, rtol=1e-5)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, SCALE_NUMERIC) >= 0
    m = Motion.rest(jm.skeleton, 3)
    np.testing.assert_allclose(jm.to_qpos(m), biped_built.joint_map.to_qpos(m))

    # A failure while writing leaves the target untouched (here: an existing folder).
    from mjcf import export

    def broken(*args, **kwargs):
        raise ModelBuildError("reload mismatch")

    monkeypatch.setattr(export, "_check_reload", broken)
    with pytest.raises(ModelBuildError):
        biped_built.save(tmp_path / "model")
    assert (tmp_path / "model" / "model.xml").read_text() == (out / "model.xml").read_text()
    with pytest.raises(ModelBuildError):
        biped_built.save(tmp_path / "fresh")
    assert not (tmp_path / "fresh").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["model"]
