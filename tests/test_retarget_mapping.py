"""Tests for retarget.mapping: TOML round trips, errors naming file/key/line, validation."""

from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from act_phys.errors import FormatError, MappingError
from act_phys.rotations import quat_to_matrix
from act_phys.skeleton import EndSite, Skeleton
from retarget.mapping import (
    MAP_FORMAT,
    Foot,
    Frame,
    Mapping,
    PointMap,
    ScaleSpec,
    axis_vector,
    load_mapping,
    save_mapping,
)

ROBOTS = Path(__file__).resolve().parents[1] / "examples" / "robots"


@pytest.fixture(scope="module")
def g1() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOTS / "unitree_g1" / "g1.xml"))


def _skeleton() -> Skeleton:
    return Skeleton(
        names=("Hips", "LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"),
        parents=np.array([-1, 0, 1, 0, 3]),
        offsets=np.array(
            [[0, 0, 1.0], [0.1, 0, -0.1], [0, 0, -0.4], [-0.1, 0, -0.1], [0, 0, -0.4]]
        ),
        end_sites=(EndSite("LeftToe", 2, np.array([0.0, -0.1, -0.4])),),
    )


def _mapping() -> Mapping:
    return Mapping(
        points=(
            PointMap("Hips", "pelvis", "body", 1.0, 1.0),
            PointMap(
                "LeftLeg", "left_knee_link", "body", 0.5, 0.0, [0.01, -0.02, 0.03], "left_leg"
            ),
            PointMap("LeftToe", "left_foot", "site", 2.0, 0.25, [0.05, 0, 0], "left_foot"),
            PointMap("LeftUpLeg", "left_hip_yaw_link", segment="robot"),
        ),
        feet=(Foot("left_ankle_roll_link", ("LeftToe", "LeftLeg")),),
        source=Frame(up="y", forward="-Z", floor=0.02, root="Hips"),
        robot=Frame(up="+Z", forward="+X", root="pelvis"),
        scale=ScaleSpec(uniform=0.8, limbs={"left_leg": 1.1}),
        notes=("first note", "second\nline"),
    )


def test_toml_round_trip(tmp_path: Path) -> None:
    m = _mapping()
    path = save_mapping(m, tmp_path / "map.toml")
    text = path.read_text()
    assert f'format = "{MAP_FORMAT}"' in text
    assert "# first note" in text and "# line" in text  # notes become comments
    back = load_mapping(path)
    assert back.points == m.points
    assert back.feet == m.feet
    assert back.source == m.source and back.robot == m.robot
    assert back.scale == m.scale
    assert back.source.up == "+Y" and back.source.forward == "-Z"  # normalised axes
    assert back.scale.limb_overrides == {"left_leg": 1.1}
    # to_dict is what the TOML holds.
    d = m.to_dict()
    assert d["point"][2] == {
        "source": "LeftToe",
        "site": "left_foot",
        "position_weight": 2.0,
        "orientation_weight": 0.25,
        "offset": [0.05, 0.0, 0.0],
        "limb": "left_foot",
        "segment": "scaled",
    }
    # No temporary files are left beside the output.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map.toml"]


def test_defaults_and_minimal_file(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text('[[point]]\nsource = "Hips"\nbody = "pelvis"\n')
    m = load_mapping(p)
    assert m.points[0] == PointMap("Hips", "pelvis")
    assert m.source.up == "+Z" and m.source.forward == "auto" and m.source.floor == "auto"
    assert m.robot.forward == "+X"
    assert m.scale.uniform == "auto" and m.scale.limbs == "auto"
    assert m.feet == ()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def test_toml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    p = _write(tmp_path, '[[point]]\nsource = "Hips"\nbody = pelvis\n')
    with pytest.raises(FormatError) as e:
        load_mapping(p)
    assert e.value.path == str(p) and e.value.line == 3


def test_bad_value_names_key_and_line(tmp_path: Path) -> None:
    text = (
        '[[point]]\nsource = "Hips"\nbody = "pelvis"\n\n'
        '[[point]]\nsource = "LeftLeg"\nbody = "left_knee_link"\nposition_weight = "heavy"\n'
    )
    with pytest.raises(FormatError) as e:
        load_mapping(_write(tmp_path, text))
    assert "point[1].position_weight" in str(e.value)
    assert e.value.line == 8


def test_negative_weight_and_bad_offset(tmp_path: Path) -> None:
    text = '[[point]]\nsource = "Hips"\nbody = "pelvis"\norientation_weight = -1\n'
    with pytest.raises(FormatError, match=r"orientation_weight"):
        load_mapping(_write(tmp_path, text))
    text = '[[point]]\nsource = "Hips"\nbody = "pelvis"\noffset = [1, 2]\n'
    with pytest.raises(FormatError) as e:
        load_mapping(_write(tmp_path, text))
    assert "point[0].offset" in str(e.value) and e.value.line == 4


def test_unknown_key_is_an_error(tmp_path: Path) -> None:
    text = '[[point]]\nsource = "Hips"\nbody = "pelvis"\npositon_weight = 2.0\n'
    with pytest.raises(FormatError) as e:
        load_mapping(_write(tmp_path, text))
    assert "point[0].positon_weight" in str(e.value) and e.value.line == 4
    with pytest.raises(FormatError, match=r"source\.upp"):
        load_mapping(_write(tmp_path, '[source]\nupp = "+Z"\n[[point]]\nsource="a"\nbody="b"\n'))


def test_structural_errors(tmp_path: Path) -> None:
    both = '[[point]]\nsource = "Hips"\nbody = "pelvis"\nsite = "imu"\n'
    with pytest.raises(FormatError, match="exactly one of 'body' or 'site'"):
        load_mapping(_write(tmp_path, both))
    with pytest.raises(FormatError, match="at least one"):
        load_mapping(_write(tmp_path, 'format = "act-phys retarget map 1"\n'))
    with pytest.raises(FormatError, match="expected 'act-phys retarget map 1'"):
        load_mapping(_write(tmp_path, 'format = "v9"\n[[point]]\nsource="a"\nbody="b"\n'))
    with pytest.raises(FormatError, match="up"):
        load_mapping(_write(tmp_path, '[source]\nup = "W"\n[[point]]\nsource="a"\nbody="b"\n'))
    with pytest.raises(FormatError, match="no such mapping file"):
        load_mapping(tmp_path / "missing.toml")


def test_validate_lists_robot_bodies_and_source_joints(g1: mujoco.MjModel) -> None:
    sk = _skeleton()
    bad_body = Mapping((PointMap("Hips", "pelvis"), PointMap("LeftLeg", "left_shin")))
    with pytest.raises(MappingError) as e:
        bad_body.validate(skeleton=sk, model=g1)
    msg = str(e.value)
    assert "'left_shin'" in msg
    for b in ("pelvis", "left_knee_link", "right_wrist_yaw_link"):
        assert b in msg
    bad_joint = Mapping((PointMap("Hips", "pelvis"), PointMap("LeftKnee", "left_knee_link")))
    with pytest.raises(MappingError) as e:
        bad_joint.validate(skeleton=sk, model=g1)
    msg = str(e.value)
    assert "'LeftKnee'" in msg and "LeftUpLeg" in msg and "LeftToe" in msg
    bad_site = Mapping((PointMap("Hips", "left_palm_site", "site"),))
    with pytest.raises(MappingError, match=r"left_palm'"):
        bad_site.validate(model=g1)
    bad_foot = Mapping((PointMap("Hips", "pelvis"),), (Foot("left_sole", ("LeftToe",)),))
    with pytest.raises(MappingError, match="left_ankle_roll_link"):
        bad_foot.validate(model=g1)
    _mapping().validate(skeleton=sk, model=g1)  # a valid map passes


def test_construction_errors() -> None:
    with pytest.raises(MappingError, match="position_weight > 0"):
        Mapping((PointMap("Hips", "pelvis", position_weight=0.0),))
    with pytest.raises(MappingError, match="both map"):
        Mapping((PointMap("Hips", "pelvis"), PointMap("Hips", "pelvis", position_weight=2.0)))
    with pytest.raises(MappingError, match="perpendicular"):
        Frame(up="+Z", forward="-Z")
    with pytest.raises(MappingError, match="segment"):
        PointMap("Hips", "pelvis", segment="rigid")
    with pytest.raises(MappingError, match="more than once"):
        Mapping((PointMap("Hips", "pelvis"),), (Foot("a", ("x",)), Foot("a", ("y",))))
    with pytest.raises(MappingError, match=r"scale\.uniform"):
        ScaleSpec(uniform=-1.0)


def test_axis_vector() -> None:
    np.testing.assert_array_equal(axis_vector("y"), [0, 1, 0])
    np.testing.assert_array_equal(axis_vector("-Z"), [0, 0, -1])


def test_robot_points_match_mujoco(g1: mujoco.MjModel) -> None:
    """A site point with an offset sits where MuJoCo puts the site plus the offset in
    the site's frame; a body point at the body origin plus the offset in its frame."""
    m = Mapping(
        (
            PointMap("Hips", "left_foot", "site", offset=[0.03, -0.02, 0.01]),
            PointMap("LeftLeg", "left_knee_link", offset=[0.0, 0.05, -0.1]),
        )
    )
    pts = m.robot_points(g1)
    d = mujoco.MjData(g1)
    rng = np.random.default_rng(3)
    d.qpos[7:] = rng.uniform(-0.3, 0.3, g1.nq - 7)
    d.qpos[3:7] = [0.9, 0.1, -0.2, 0.3]
    mujoco.mj_forward(g1, d)
    p = d.xpos[pts.bodies] + np.einsum(
        "pij,pj->pi", d.xmat[pts.bodies].reshape(-1, 3, 3), pts.local
    )
    s = mujoco.mj_name2id(g1, mujoco.mjtObj.mjOBJ_SITE, "left_foot")
    site_expected = d.site_xpos[s] + d.site_xmat[s].reshape(3, 3) @ [0.03, -0.02, 0.01]
    np.testing.assert_allclose(p[0], site_expected, atol=1e-12)
    b = mujoco.mj_name2id(g1, mujoco.mjtObj.mjOBJ_BODY, "left_knee_link")
    body_expected = d.xpos[b] + quat_to_matrix(d.xquat[b]) @ [0.0, 0.05, -0.1]
    np.testing.assert_allclose(p[1], body_expected, atol=1e-12)
    assert re.fullmatch(r"Hips->left_foot", pts.names[0])


@pytest.mark.parametrize(
    ("name", "source", "robot"),
    [
        ("cmu_to_g1.toml", "cmu_01_01.bvh", "unitree_g1/g1.xml"),
        ("fox_to_go1.toml", "fox-animations.glb", "unitree_go1/go1.xml"),
    ],
)
def test_example_maps_load_and_fit(name: str, source: str, robot: str) -> None:
    """The documented example maps read, name only existing joints and bodies, and
    equal what --auto-map proposes today (they were written by it)."""
    import act_phys
    from retarget.automap import propose_mapping

    root = Path(__file__).resolve().parents[1]
    m = load_mapping(root / "examples" / "maps" / name)
    data = root / "examples" / "data" / source
    sk = (
        act_phys.load_asset(data).skeleton
        if source.endswith(".glb")
        else act_phys.load(data).skeleton
    )
    model = mujoco.MjModel.from_xml_path(str(ROBOTS / robot))
    m.validate(skeleton=sk, model=model)
    proposed = propose_mapping(sk, model)
    assert m.points == proposed.points and m.feet == proposed.feet
