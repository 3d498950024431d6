"""BVH reader and writer: hand-derived kinematics, golden files, round trips, fuzzing.

Independent evidence: expected world positions are derived by hand (or with the plain
rotation matrices below, not act_phys.rotations), round trips compare FK positions and
quaternions, and malformed files must raise FormatError at a stated line.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import act_phys
from act_phys.errors import FormatError, InputError
from act_phys.io.bvh import format_bvh, parse_bvh_text, read_bvh, write_bvh
from act_phys.motion import Motion
from act_phys.rotations import EULER_ORDERS, quat_normalize, quat_to_euler, quat_to_matrix
from act_phys.skeleton import EndSite, Skeleton, SourceInfo
from act_phys.units import UNITS, Y_UP_TO_Z_UP

DATA = Path(__file__).parent / "data" / "bvh"
CMU = Path(__file__).parents[1] / "examples" / "data" / "cmu_01_01.bvh"
C = Y_UP_TO_Z_UP


def Rx(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def quat_close(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between two quaternion arrays, up to sign."""
    return float(np.max(np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))))


# ---------------------------------------------------------------------- hand-derived


def test_two_joint_hand_derived_positions_after_y_to_z_up():
    m = read_bvh(DATA / "two_joint.bvh", scale=0.01)
    # File space (Y-up, cm), derived by hand:
    #  frame 0: root at (1,2,3), R_root = Rz(90); Chest = root + Rz(90)(0,10,0) = (-9,2,3);
    #           R_chest = Rz(90) Rx(90): (0,0,5) -Rx-> (0,-5,0) -Rz-> (5,0,0): end (-4,2,3).
    #  frame 1: root at 0, R_root = Ry(90); Chest = (0,10,0); R_chest = Ry(90) Rz(90):
    #           (0,0,5) -Rz-> (0,0,5) -Ry-> (5,0,0): end (5,10,0).
    #  frame 2: R_root = Rz(90) Rx(90) (intrinsic Z then X): Chest = (0,0,10) (the extrinsic
    #           reading would give (-10,0,0)); end = (0,0,10) + Rz Rx (0,0,5) = (5,0,10).
    # Z-up is C(x, y, z) = (x, -z, y); metres = cm / 100.
    chest = np.array([[-9, -3, 2], [0, 0, 10], [0, -10, 0]]) * 0.01
    end = np.array([[-4, -3, 2], [5, 0, 10], [5, -10, 0]]) * 0.01
    root = np.array([[1, -3, 2], [0, 0, 0], [0, 0, 0]]) * 0.01
    p = m.positions()
    np.testing.assert_allclose(p[:, 0], root, atol=1e-12)
    np.testing.assert_allclose(p[:, 1], chest, atol=1e-12)
    np.testing.assert_allclose(m.end_site_positions()[:, 0], end, atol=1e-12)
    # A rotation about the file's Z is one about world -Y: C Rz(90) C^T = Ry(-90).
    np.testing.assert_allclose(m.world_rotations()[0, 0], Ry(-90), atol=1e-12)
    assert m.skeleton.rotation_orders == ("YXZ", "XZY")  # file ZXY, XYZ with Y<->Z
    assert m.skeleton.names == ("Pelvis", "Chest")
    assert m.skeleton.end_site_names == ("Chest_end",)
    assert m.fps == 30.0  # 0.0333333 is 1/30 rounded to 7 decimals
    src = m.skeleton.source
    assert (src.format, src.up, src.scale, src.unit, src.scale_guessed) == (
        "bvh",
        "Y",
        0.01,
        "cm",
        False,
    )


def test_relabelled_order_carries_the_sign_flip_of_the_former_z_angle():
    text = (DATA / "two_joint.bvh").read_text()
    m = parse_bvh_text(text, scale=0.01)
    # Chest, frame 0: file XYZ angles (90, 0, 0); frame 1: (0, 0, 90).
    e = quat_to_euler(m.rotations[:, 1], m.skeleton.rotation_orders[1], degrees=True)
    # Recorded order XZY: (file X, file Y, -file Z).
    np.testing.assert_allclose(e[0], [90, 0, 0], atol=1e-9)
    np.testing.assert_allclose(e[1], [0, 0, -90], atol=1e-9)


def test_fk_is_c_times_file_space_fk():
    y = read_bvh(DATA / "odd_channels.bvh", scale=1.0, up="Y")
    z = read_bvh(DATA / "odd_channels.bvh", scale=1.0, up="Z")
    np.testing.assert_allclose(y.all_positions(), z.all_positions() @ C.T, atol=1e-12)
    assert z.skeleton.source.up == "Z"


def test_odd_channel_layouts_match_independent_fk():
    """Root with 3 rotation channels, rotations before shuffled position channels, a
    0-channel joint and a 1-channel hinge; checked with plain matrices (up='Z')."""
    m = read_bvh(DATA / "odd_channels.bvh", scale=1.0, up="Z")
    assert m.skeleton.names == ("Root", "Arm", "Fixed", "Hinge")
    assert m.skeleton.rotation_orders[0] == "YXZ"
    assert m.skeleton.rotation_orders[1] == "ZXY"
    assert m.skeleton.rotation_orders[3] == "ZXY"  # Z listed, X and Y completed
    assert m.translations is not None
    frames = [
        # root (Y, X, Z), arm (Z, X, Y), arm translation (x, y, z), hinge Z
        ((0, 0, 0), (0, 0, 0), (1, 5, 0), 0),
        ((10, 20, 30), (0, 0, 90), (1, 7, 3), 45),
    ]
    for t, (r, a, tr, h) in enumerate(frames):
        R0 = Ry(r[0]) @ Rx(r[1]) @ Rz(r[2])
        p0 = np.array([1.0, 2.0, 3.0])  # no position channels: the offset
        R1 = R0 @ Rz(a[0]) @ Rx(a[1]) @ Ry(a[2])
        p1 = p0 + R0 @ np.array(tr, float)
        p2 = p1 + R1 @ np.array([0, 4.0, 0])
        R3 = R1 @ Rz(h)
        p3 = p2 + R1 @ np.array([2.0, 0, 0])
        end = p3 + R3 @ np.array([1.0, 0, 0])
        np.testing.assert_allclose(m.positions()[t], [p0, p1, p2, p3], atol=1e-12)
        np.testing.assert_allclose(m.end_site_positions()[t, 0], end, atol=1e-12)
        np.testing.assert_allclose(m.world_rotations()[t, 3], R3, atol=1e-12)


# ---------------------------------------------------------------------- golden files


def test_truebones_position_channels_on_every_joint_are_honoured():
    m = read_bvh(DATA / "truebones_style.bvh", scale=1.0, up="Z")
    assert m.translations is not None
    p = m.positions()
    # Frame 0: channels equal the offsets: the rest pose.
    np.testing.assert_allclose(p[0], m.skeleton.rest_positions, atol=1e-12)
    # Frame 1: Spine's Y channel is 12 (offset 10), Head's X is 3, Tail's Z is -9.
    np.testing.assert_allclose(p[1, 1], [0, 32, 0], atol=1e-12)
    np.testing.assert_allclose(p[1, 2], [3, 40, 0], atol=1e-12)
    np.testing.assert_allclose(p[1, 3], [0, 20, -9], atol=1e-12)
    np.testing.assert_allclose(m.end_site_positions()[1, 0], [3, 44, 0], atol=1e-12)
    # Offsets stay the file's OFFSETs.
    np.testing.assert_allclose(m.skeleton.offsets[1], [0, 10, 0])


def test_truebones_round_trip_keeps_moving_translations():
    m = read_bvh(DATA / "truebones_style.bvh", scale=1.0)
    text = format_bvh(m)
    # Root, Spine, Head, Tail: joints whose translation moves get position channels.
    assert text.count("CHANNELS 6") == 4
    back = parse_bvh_text(text, scale=1.0)
    np.testing.assert_allclose(back.all_positions(), m.all_positions(), atol=1e-9)


def test_end_sites_named_by_comments_and_several_per_joint():
    m = read_bvh(DATA / "end_sites.bvh", scale=1.0, up="Z")
    sk = m.skeleton
    assert sk.end_site_names == (
        "Thumb_tip",
        "Index_tip",
        "Hand_end1",  # "Hand_end" is taken by an explicit comment below
        "Hand_end",
        "Hand_end2",
        "Body_end",
    )
    assert [s.parent for s in sk.end_sites] == [1, 1, 1, 1, 1, 0]
    np.testing.assert_allclose(
        m.end_site_positions()[0],
        [[11, 0, 0], [10, 1, 0], [10, 0, 1], [10, 0, 2], [10, 0, 3], [0, 5, 0]],
        atol=1e-12,
    )
    assert sk.num_joints == 2
    # Written back: names survive, with comments only where needed.
    text = format_bvh(m, up="Z")
    # Thumb_tip, Index_tip need comments; Hand_end1 does too (the explicit Hand_end after
    # it would otherwise not be reserved in time); Hand_end and Hand_end2 come back alone.
    assert re.findall(r"#(\S+)", text) == ["Thumb_tip", "Index_tip", "Hand_end1"]
    back = parse_bvh_text(text, scale=1.0, up="Z")
    assert back.skeleton.end_site_names == sk.end_site_names


def _variants(text: str) -> dict[str, str]:
    num = re.compile(r"(?<![\w.])-?\d*\.?\d+(?:[eE][-+]?\d+)?(?![\w.])")
    lines = text.split("\n")
    motion = lines.index("MOTION")
    hier = "\n".join(lines[:motion])
    sci_hier = re.sub(
        r"OFFSET[^\n]*", lambda o: num.sub(lambda mm: f"{float(mm.group()):.12e}", o.group()), hier
    )
    body = lines[motion + 3 :]
    sci_body = [num.sub(lambda mm: f"{float(mm.group()):.9E}", ln) for ln in body]
    return {
        "crlf": text.replace("\n", "\r\n"),
        "cr": text.replace("\n", "\r"),
        "spaces": re.sub(r"[ \t]+", lambda mm: "  \t " if mm.start() else "   ", text),
        "no_indent": "\n".join(ln.strip() for ln in lines),
        "scientific": "\n".join([sci_hier, *lines[motion : motion + 3], *sci_body]),
        "header_spacing": text.replace("Frames: ", "Frames:").replace(
            "Frame Time: ", "Frame Time:\t  "
        ),
        "trailing_blank": text.rstrip("\n") + "\n\n   \n\t\n",
        "braces_inline": re.sub(r"(?m)^([^#\n]*)\n\s*\{", r"\1 {", text),
        "bom_crlf_tabs": "\ufeff" + text.replace("\n", "\r\n").replace(" ", "\t"),
    }


@pytest.mark.parametrize("name", ["two_joint.bvh", "odd_channels.bvh", "end_sites.bvh"])
def test_whitespace_newline_and_number_variants_parse_identically(name):
    text = (DATA / name).read_text()
    ref = parse_bvh_text(text, scale=1.0)
    for label, v in _variants(text).items():
        m = parse_bvh_text(v, f"{name}[{label}]", scale=1.0)
        assert m.skeleton.names == ref.skeleton.names, label
        assert m.skeleton.end_site_names == ref.skeleton.end_site_names, label
        assert m.skeleton.rotation_orders == ref.skeleton.rotation_orders, label
        assert m.num_frames == ref.num_frames and m.fps == ref.fps, label
        np.testing.assert_allclose(m.all_positions(), ref.all_positions(), atol=1e-12)
        np.testing.assert_allclose(m.rotations, ref.rotations, atol=1e-12)


# ---------------------------------------------------------------------- CMU


@pytest.fixture(scope="module")
def cmu() -> Motion:
    return read_bvh(CMU)


def test_cmu_file_loads_as_a_human(cmu: Motion):
    sk = cmu.skeleton
    assert sk.num_joints == 31
    assert cmu.num_frames == 2752
    assert cmu.fps == 120.0
    assert len(sk.end_sites) == 7
    assert {"LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase", "Head"} <= set(sk.names)
    # Unit guess: CMU's length unit, (1/0.45) inch = 0.05644 m (the CMU FAQ's factor).
    assert sk.source.unit == "cmu" and sk.source.scale_guessed
    assert sk.source.scale == pytest.approx(UNITS["cmu"])
    # Rest height (toe end site to head end site) in a human range; this subject's
    # skeleton measures 1.448 m (the joint chain misses the sole and the skull top).
    assert 1.3 < sk.height < 2.0
    assert sk.height == pytest.approx(1.4479, abs=1e-3)
    # Z-up: the head is above the feet in every frame, the feet stay near the floor.
    p = cmu.positions()
    head, lfoot, rfoot = (sk.index(n) for n in ("Head", "LeftFoot", "RightFoot"))
    assert np.all(p[:, head, 2] > p[:, lfoot, 2] + 1.0)
    assert np.all(p[:, head, 2] > p[:, rfoot, 2] + 1.0)
    assert -0.05 < p[:, [lfoot, rfoot], 2].min() < 0.3


def test_cmu_first_frame_matches_the_file_values(cmu: Motion):
    # Hips channels on line 189: 9.3722 17.8693 -17.3198 (Y-up) then Z Y X rotations.
    np.testing.assert_allclose(
        cmu.root_pos[1], C @ np.array([9.3722, 17.8693, -17.3198]) * UNITS["cmu"], atol=1e-12
    )
    R_file = Rz(-3.2316) @ Ry(-7.5970) @ Rx(-2.0168)
    np.testing.assert_allclose(quat_to_matrix(cmu.rotations[1, 0]), C @ R_file @ C.T, atol=1e-12)


def test_cmu_read_write_read_is_exact(cmu: Motion, tmp_path: Path):
    clip = cmu.slice(0, 50)
    out = tmp_path / "cmu50.bvh"
    write_bvh(clip, out)
    back = read_bvh(out)  # the guess must land on the same unit again
    assert back.skeleton.source.scale == clip.skeleton.source.scale
    assert back.skeleton.names == clip.skeleton.names
    assert back.skeleton.rotation_orders == clip.skeleton.rotation_orders
    assert back.skeleton.end_site_names == clip.skeleton.end_site_names
    assert back.fps == 120.0 and back.num_frames == 50
    assert np.abs(back.all_positions() - clip.all_positions()).max() < 1e-6
    assert quat_close(back.rotations, clip.rotations) < 1e-6
    assert [p.name for p in tmp_path.iterdir()] == ["cmu50.bvh"]  # no temp file left


def test_load_dispatches_bvh_and_save_writes_it(tmp_path: Path):
    m = act_phys.load(DATA / "two_joint.bvh", scale=0.01)
    assert m.skeleton.names == ("Pelvis", "Chest")
    out = act_phys.save(m, tmp_path / "x.bvh")
    np.testing.assert_allclose(
        read_bvh(out, scale=0.01).all_positions(), m.all_positions(), atol=1e-9
    )


def test_rest_rotations_and_unsorted_skeleton_survive_writing():
    """A glTF-like skeleton: rest rotations and breadth-first joint order."""
    rng = np.random.default_rng(3)
    names = ("root", "a", "b", "a1", "b1")
    parents = np.array([-1, 0, 0, 1, 2])  # topological, not depth-first
    offsets = rng.normal(size=(5, 3))
    rest = quat_normalize(rng.normal(size=(5, 4)))
    sk = Skeleton(names, parents, offsets, rest_rotations=rest)
    m = Motion(sk, 30.0, rng.normal(size=(4, 3)), quat_normalize(rng.normal(size=(4, 5, 4))))
    back = parse_bvh_text(format_bvh(m), scale=1.0)
    assert back.skeleton.names == ("root", "a", "a1", "b", "b1")
    idx = [back.skeleton.index(n) for n in names]
    assert np.abs(back.positions()[:, idx] - m.positions()).max() < 1e-5
    assert quat_close(back.rotations[:, idx], m.rotations) < 1e-6
    assert back.skeleton.rotation_orders == ("YXZ",) * 5  # file ZXY, relabelled


# ---------------------------------------------------------------------- errors


BASE = (DATA / "two_joint.bvh").read_text()
BASE_LINES = BASE.split("\n")


def _edit(line: int, new: str | None) -> str:
    """BASE with 1-based ``line`` replaced (``None`` deletes it)."""
    out = list(BASE_LINES)
    if new is None:
        del out[line - 1]
    else:
        out[line - 1] = new
    return "\n".join(out)


ERRORS = [
    # (label, text, expected line, message fragment)
    ("truncated motion", "\n".join(BASE_LINES[:20]), 21, "truncated"),
    ("too many frames", BASE.rstrip("\n") + "\n0 0 0 0 0 0 0 0 0\n", 22, "Frames says 3"),
    ("short frame line", _edit(19, "1 2 3 90 0 0 90 0"), 19, "8 values"),
    ("long frame line", _edit(20, "0 0 0 0 0 90 0 0 90 1"), 20, "10 values"),
    ("nan in frame", _edit(21, "0 0 0 90 nan 0 0 0 0"), 21, "not a finite"),
    ("inf in frame", _edit(21, "0 0 0 90 -inf 0 0 0 0"), 21, "not a finite"),
    ("word in frame", _edit(20, "0 0 0 0 0 ninety 0 0 90"), 20, "'ninety'"),
    ("unknown channel", _edit(9, "\t\tCHANNELS 3 Xrotation Wrotation Zrotation"), 9, "Wrotation"),
    ("count too large", _edit(9, "\t\tCHANNELS 4 Xrotation Yrotation Zrotation"), 9, "lists 3"),
    ("count too small", _edit(9, "\t\tCHANNELS 2 Xrotation Yrotation Zrotation"), 9, "lists more"),
    ("count not a number", _edit(9, "\t\tCHANNELS x Xrotation"), 9, "channel count"),
    ("count out of range", _edit(9, "\t\tCHANNELS 7"), 9, "0 to 6"),
    ("repeated channel", _edit(9, "\t\tCHANNELS 3 Xrotation Xrotation Zrotation"), 9, "repeated"),
    ("missing closing brace", _edit(14, None), 15, "missing '}'"),
    ("missing opening brace", _edit(7, None), 7, "expected '{'"),
    ("duplicate joint", _edit(6, "\tJOINT Pelvis"), 6, "duplicate joint name"),
    ("no ROOT", _edit(2, "JOINT Pelvis"), 2, "expected ROOT"),
    ("no HIERARCHY", _edit(1, "HIERARCHI"), 1, "HIERARCHY"),
    ("no name", _edit(2, "ROOT"), 2, "no name"),
    ("bad offset", _edit(8, "\t\tOFFSET 0 1O 0"), 8, "'1O'"),
    ("nan offset", _edit(8, "\t\tOFFSET 0 nan 0"), 8, "finite"),
    ("short offset", _edit(8, "\t\tOFFSET 0 10"), 9, "OFFSET"),
    ("no offset", _edit(8, None), 13, "has no OFFSET"),
    ("frames not int", _edit(17, "Frames: 3.5"), 17, "integer"),
    ("frames negative", _edit(17, "Frames: -1"), 17, ">= 0"),
    ("frame time zero", _edit(18, "Frame Time: 0"), 18, "positive"),
    ("frame time word", _edit(18, "Frame Time: fast"), 18, "number"),
    ("no frame time", _edit(18, None), 18, "expected 'Frames"),
    ("no MOTION", "\n".join(BASE_LINES[:15]), 15, "no MOTION"),
    (
        "second root",
        BASE.replace("MOTION", "ROOT B\n{\nOFFSET 0 0 0\n}\nMOTION"),
        16,
        "second ROOT",
    ),
    ("channels in end site", _edit(12, "\t\t\tOFFSET 0 0 5 CHANNELS 1 Xrotation"), 12, "End Site"),
    ("joint in end site", _edit(12, "\t\t\tJOINT X"), 12, "End Site"),
    ("garbage keyword", _edit(8, "\t\tOFFSETT 0 10 0"), 8, "OFFSETT"),
    ("Frames mismatch", _edit(17, "Frames: 2"), 21, "Frames says 2"),
    ("empty", "", 1, "end of file"),
    ("text after MOTION", _edit(16, "MOTION 3"), 16, "after MOTION"),
]


@pytest.mark.parametrize(("label", "text", "line", "fragment"), ERRORS, ids=[e[0] for e in ERRORS])
def test_malformed_input_raises_format_error_with_line(label, text, line, fragment):
    with pytest.raises(FormatError) as info:
        parse_bvh_text(text, "bad.bvh", scale=1.0)
    err = info.value
    assert err.path == "bad.bvh"
    assert err.line == line, str(err)
    assert fragment in str(err)
    assert str(err).startswith(f"bad.bvh:{line}: ")


def test_error_from_file_names_the_file(tmp_path: Path):
    p = tmp_path / "broken.bvh"
    p.write_text(_edit(21, "0 0 0 90 nan 0 0 0 0"))
    with pytest.raises(FormatError) as info:
        read_bvh(p)
    assert info.value.path == str(p) and info.value.line == 21
    with pytest.raises(FormatError) as info:
        read_bvh(tmp_path / "missing.bvh")
    assert info.value.line is None and "missing.bvh" in str(info.value)
    with pytest.raises(FormatError):
        read_bvh(tmp_path)  # a directory


def test_bad_arguments_raise_input_error():
    with pytest.raises(InputError):
        parse_bvh_text(BASE, up="X")
    with pytest.raises(InputError):
        parse_bvh_text(BASE, scale=0.0)
    m = parse_bvh_text(BASE, scale=1.0)
    with pytest.raises(InputError):
        format_bvh(m, precision=0)


def test_duplicate_explicit_end_site_names_are_rejected():
    text = BASE.replace("End Site", "End Site #tip").replace(
        "\t\t}\n\t}", "\t\t}\n\t\tEnd Site #tip\n\t\t{\n\t\t\tOFFSET 1 0 0\n\t\t}\n\t}"
    )
    with pytest.raises(FormatError) as info:
        parse_bvh_text(text, scale=1.0)
    assert info.value.line == 14 and "tip" in str(info.value)


# ---------------------------------------------------------------------- properties

SMALL = (DATA / "odd_channels.bvh").read_text()
_SPLIT = re.compile(r"(\s+)")
_JUNK = [
    "nan", "inf", "-inf", "1e400", "{", "}", "JOINT", "End", "Site", "ROOT", "CHANNELS",
    "OFFSET", "MOTION", "Frames:", "Frame", "Time:", "7", "-1", "0", "3", "6", "abc",
    "Xrotation", "Yposition", "#x", "\n", "", "1.5.2", "0x10", "1e-400", "9" * 400,
]  # fmt: skip


@st.composite
def mutated(draw: st.DrawFn) -> str:
    parts = _SPLIT.split(SMALL)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "duplicate", "replace", "truncate", "nan", "swap"]))
        if not parts:
            break
        i = draw(st.integers(0, len(parts) - 1))
        if op == "delete":
            del parts[i]
        elif op == "duplicate":
            parts.insert(i, parts[i])
        elif op == "replace":
            parts[i] = draw(st.sampled_from(_JUNK))
        elif op == "nan":
            parts.insert(i, " nan ")
        elif op == "swap":
            j = draw(st.integers(0, len(parts) - 1))
            parts[i], parts[j] = parts[j], parts[i]
        else:
            text = "".join(parts)
            return text[: draw(st.integers(0, len(text)))]
    return "".join(parts)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=mutated(), scale=st.sampled_from([None, 1.0]))
def test_fuzzed_input_parses_or_raises_format_error_only(text, scale):
    try:
        m = parse_bvh_text(text, "fuzz.bvh", scale=scale)
    except FormatError as e:
        assert e.path == "fuzz.bvh"
        return
    # Accepted: it must be a coherent motion.
    J = m.skeleton.num_joints
    assert m.rotations.shape == (m.num_frames, J, 4)
    assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.root_pos))


@st.composite
def motions(draw: st.DrawFn) -> tuple[Motion, str]:
    J = draw(st.integers(1, 7))
    parents = [-1] + [draw(st.integers(0, j - 1)) for j in range(1, J)]
    names = tuple(f"j{j}" for j in range(J))
    comp = st.one_of(
        st.just(0.0), st.floats(0.5, 40.0), st.floats(-40.0, -0.5)
    )  # bones are either zero (CMU's hip joints) or of a real length
    offsets = np.array([[draw(comp) for _ in range(3)] for _ in range(J)])
    orders = tuple(draw(st.sampled_from(EULER_ORDERS)) for _ in range(J))
    scale = draw(st.sampled_from([0.01, UNITS["cmu"], 0.0254, 1.0]))
    up = draw(st.sampled_from(["Y", "Z"]))
    n_sites = draw(st.integers(0, 3))
    sites = []
    for k in range(n_sites):
        parent = draw(st.integers(0, J - 1))
        name = draw(st.sampled_from([f"j{parent}_end", f"tip{k}", f"j{parent}_end1"]))
        if name in [s.name for s in sites]:
            name = f"site{k}"
        off = np.array([draw(comp) for _ in range(3)]) * scale
        sites.append(EndSite(name, parent, off))
    sk = Skeleton(
        names,
        np.array(parents),
        offsets * scale,
        end_sites=tuple(sites),
        rotation_orders=orders,
        source=SourceInfo(format="bvh", up=up, scale=scale),
    )
    T = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(T, J, 4))
    root = rng.uniform(-100, 100, size=(T, 3)) * scale
    trans = None
    moving = [draw(st.booleans()) for _ in range(J)]
    if any(moving[1:]):
        trans = np.broadcast_to(sk.offsets, (T, J, 3)).copy()
        for j in range(1, J):
            if moving[j]:
                trans[:, j] = rng.uniform(-40, 40, size=(T, 3)) * scale
    fps = draw(st.sampled_from([24.0, 30.0, 120.0, 29.97, 7.3]))
    return Motion(sk, fps, root, q, trans), up


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=motions())
def test_write_read_round_trip_is_exact(case):
    m, up = case
    sk = m.skeleton
    s = sk.source.scale
    back = parse_bvh_text(format_bvh(m, up=up), scale=s, up=up)
    bsk = back.skeleton
    idx = [bsk.index(n) for n in sk.names]
    inv = {new: old for old, new in enumerate(idx)}
    assert [inv.get(int(p), -1) for p in bsk.parents[idx]] == list(sk.parents)
    assert tuple(bsk.rotation_orders[i] for i in idx) == sk.rotation_orders
    assert bsk.end_site_names == sk.end_site_names or sorted(bsk.end_site_names) == sorted(
        sk.end_site_names
    )
    assert back.fps == pytest.approx(m.fps, rel=1e-10)
    p = m.all_positions()
    J = sk.num_joints
    pb = back.all_positions()
    site_idx = [bsk.end_site_names.index(n) for n in sk.end_site_names]
    pb = np.concatenate((pb[:, idx], pb[:, J:][:, site_idx]), axis=1)
    # 1e-6 relative to the motion's size (its largest coordinate, at least one unit).
    tol = 1e-6 * max(np.abs(p).max(), s)
    assert np.abs(pb - p).max() <= tol
    assert quat_close(back.rotations[:, idx], m.rotations) <= 1e-6
    np.testing.assert_allclose(bsk.offsets[idx], sk.offsets, atol=0.5e-6 * s * 1.000001)
