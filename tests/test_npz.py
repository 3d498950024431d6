"""Native NPZ files: exact round trips (hypothesis) and errors that name file and key."""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import act_phys
from act_phys.errors import FormatError, InputError
from act_phys.io.npz import (
    read_motion_npz,
    read_npz,
    read_npz_extras,
    read_skin_prior_npz,
    read_tracks_npz,
    write_motion_npz,
    write_skin_prior_npz,
    write_tracks_npz,
)
from act_phys.motion import Motion
from act_phys.skeleton import EndSite, Skeleton, SourceInfo
from act_phys.tracks import SkinPrior, Tracks

# Joint names: any printable text (NUL is refused by the writer, tested below).
names_st = st.text(
    alphabet=st.characters(blacklist_categories=("Cs", "Cc")), min_size=1, max_size=8
).filter(lambda s: s.strip() != "")
floats = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=True)


def _arr(draw, shape, elements=floats):
    n = int(np.prod(shape))
    return np.array(draw(st.lists(elements, min_size=n, max_size=n)), dtype=np.float64).reshape(
        shape
    )


@st.composite
def motions(draw):
    J = draw(st.integers(1, 5))
    T = draw(st.integers(0, 4))
    names = draw(st.lists(names_st, min_size=J, max_size=J, unique=True))
    parents = [-1] + [draw(st.integers(0, j - 1)) for j in range(1, J)]
    offsets = _arr(draw, (J, 3))
    rest = None
    if draw(st.booleans()):
        rest = _arr(draw, (J, 4), st.floats(0.1, 1.0))
    orders = None
    if draw(st.booleans()):
        orders = [draw(st.sampled_from(["XYZ", "ZYX", "YXZ"])) for _ in range(J)]
    E = draw(st.integers(0, 3))
    sites = tuple(
        EndSite(f"{draw(names_st)}#{e}", draw(st.integers(0, J - 1)), _arr(draw, (3,)))
        for e in range(E)
    )
    source = SourceInfo(
        format=draw(st.sampled_from(["bvh", "gltf", ""])),
        path=draw(st.text(max_size=10).filter(lambda s: "\x00" not in s)),
        up=draw(st.sampled_from(["Y", "Z"])),
        scale=draw(st.floats(1e-3, 10)),
        unit=draw(st.sampled_from(["m", "cm", "custom"])),
        scale_guessed=draw(st.booleans()),
    )
    sk = Skeleton(tuple(names), np.array(parents), offsets, rest, sites, orders, source)
    rot = _arr(draw, (T, J, 4), st.floats(0.1, 1.0))
    trans = _arr(draw, (T, J, 3)) if draw(st.booleans()) else None
    return Motion(sk, draw(st.floats(1.0, 240.0)), _arr(draw, (T, 3)), rot, trans, draw(names_st))


@st.composite
def tracks_and_skin(draw):
    T = draw(st.integers(0, 5))
    K = draw(st.integers(1, 6))
    Ks = draw(st.integers(1, 4))
    J = draw(st.integers(Ks, 8))
    pos = _arr(draw, (T, K, 3))
    vis = _arr(draw, (T, K), st.floats(0.0, 1.0))
    valid = np.array(draw(st.lists(st.booleans(), min_size=K, max_size=K)))
    pos[(vis == 0) | ~valid[None, :]] = np.nan
    names = tuple(draw(st.lists(names_st, min_size=K, max_size=K))) if draw(st.booleans()) else None
    tracks = Tracks(pos, vis, valid, draw(st.floats(1.0, 240.0)), names)
    joints = np.array(
        [
            draw(st.lists(st.integers(0, J - 1), min_size=Ks, max_size=Ks, unique=True))
            for _ in range(K)
        ]
    )
    n_used = [draw(st.integers(1, Ks)) for _ in range(K)]
    for k, u in enumerate(n_used):
        joints[k, u:] = -1
    raw = _arr(draw, (K, Ks), st.floats(0.01, 1.0))
    anchors = _arr(draw, (K, Ks, 3)) if draw(st.booleans()) else None
    skin = SkinPrior.normalized(joints, raw, J, anchors)
    return tracks, skin


def assert_same_array(a, b):
    assert (a is None and b is None) or (a is not None and b is not None)
    if a is None:
        return
    assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_array_equal(a, b)  # exact, NaN == NaN


def assert_same_motion(m, r):
    a, b = m.skeleton, r.skeleton
    assert a.names == b.names and a.rotation_orders == b.rotation_orders
    assert a.source == b.source
    assert_same_array(a.parents, b.parents)
    assert_same_array(a.offsets, b.offsets)
    assert_same_array(a.rest_rotations, b.rest_rotations)
    assert [(s.name, s.parent) for s in a.end_sites] == [(s.name, s.parent) for s in b.end_sites]
    for s, t in zip(a.end_sites, b.end_sites, strict=True):
        assert_same_array(s.offset, t.offset)
    assert m.fps == r.fps and m.name == r.name
    assert_same_array(m.root_pos, r.root_pos)
    assert_same_array(m.rotations, r.rotations)
    assert_same_array(m.translations, r.translations)


def assert_same_tracks(t, r):
    assert_same_array(t.positions, r.positions)
    assert_same_array(t.visibility, r.visibility)
    assert_same_array(t.valid, r.valid)
    assert t.fps == r.fps and t.names == r.names


def assert_same_skin(s, r):
    assert s.num_joints == r.num_joints
    assert_same_array(s.joints, r.joints)
    assert_same_array(s.weights, r.weights)
    assert_same_array(s.anchors, r.anchors)


SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(motions())
def test_motion_round_trip_exact(motion):
    with tempfile.TemporaryDirectory() as d:
        path = write_motion_npz(motion, Path(d) / "m.npz")
        assert_same_motion(motion, read_motion_npz(path))
        assert_same_motion(motion, read_npz(path))
        assert_same_motion(motion, act_phys.load(path))


@SETTINGS
@given(tracks_and_skin())
def test_tracks_and_skin_round_trip_exact(ts):
    tracks, skin = ts
    with tempfile.TemporaryDirectory() as d:
        p1 = write_tracks_npz(Path(d) / "t.npz", tracks)
        back, none = read_tracks_npz(p1)
        assert none is None
        assert_same_tracks(tracks, back)
        assert_same_tracks(tracks, read_npz(p1))
        p2 = write_tracks_npz(Path(d) / "ts.npz", tracks, skin, extras={"gt": tracks.positions})
        bt, bs = read_tracks_npz(p2)
        assert_same_tracks(tracks, bt)
        assert_same_skin(skin, bs)
        assert_same_skin(skin, read_skin_prior_npz(p2))
        np.testing.assert_array_equal(read_npz_extras(p2)["gt"], tracks.positions)
        p3 = write_skin_prior_npz(Path(d) / "s.npz", skin)
        assert_same_skin(skin, read_npz(p3))


def small_motion():
    sk = Skeleton(("a", "b"), np.array([-1, 0]), np.array([[0, 0, 1.0], [0, 0, 0.5]]))
    return Motion(sk, 30.0, np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 2, 1)), name="c")


def rewrite(src: Path, dst: Path, drop=(), change=None):
    with np.load(src, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files if k not in drop}
    data.update(change or {})
    np.savez(dst, **data)
    return dst


def test_save_dispatch_and_atomic(tmp_path):
    m = small_motion()
    p = act_phys.save(m, tmp_path / "sub" / "m.npz")
    assert p.is_file()
    assert [f.name for f in p.parent.iterdir()] == ["m.npz"]  # no temporary left behind
    with zipfile.ZipFile(p) as z:
        assert "act_phys_kind.npy" in z.namelist()
    before = p.read_bytes()
    with pytest.raises(InputError):
        write_motion_npz(m, p, extras={"bad": np.array([object()], dtype=object)})
    assert p.read_bytes() == before


def test_missing_key_version_and_kind_errors(tmp_path):
    src = write_motion_npz(small_motion(), tmp_path / "m.npz")
    bad = rewrite(src, tmp_path / "nokey.npz", drop=("rotations",))
    with pytest.raises(FormatError, match=r"nokey\.npz: missing key 'rotations'"):
        read_motion_npz(bad)
    v2 = rewrite(src, tmp_path / "v2.npz", change={"act_phys_version": np.array(2)})
    with pytest.raises(FormatError, match=r"v2\.npz.*'act_phys_version' is 2"):
        read_motion_npz(v2)
    kind = rewrite(src, tmp_path / "k.npz", change={"act_phys_kind": np.array("banana")})
    with pytest.raises(FormatError, match=r"k\.npz.*'act_phys_kind' is 'banana'"):
        read_npz(kind)
    dtype = rewrite(src, tmp_path / "d.npz", change={"fps": np.array("fast")})
    with pytest.raises(FormatError, match=r"d\.npz.*'fps' has dtype"):
        read_motion_npz(dtype)
    shape = rewrite(src, tmp_path / "s.npz", change={"rotations": np.zeros((3, 5, 4))})
    with pytest.raises(FormatError, match=r"s\.npz: invalid motion: rotations must have shape"):
        read_motion_npz(shape)
    tr = write_tracks_npz(tmp_path / "t.npz", Tracks(np.zeros((2, 1, 3))))
    with pytest.raises(FormatError, match=r"t\.npz.*'tracks' file, not a motion"):
        read_motion_npz(tr)
    with pytest.raises(FormatError, match="no skin prior"):
        read_skin_prior_npz(tr)
    with pytest.raises(FormatError, match=r"not a motion|not tracks"):
        read_tracks_npz(src)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, tracks=np.zeros((2, 2, 3)))
    with pytest.raises(FormatError, match=r"foreign\.npz.*'act_phys_kind'.*\['tracks'\]"):
        read_npz(foreign)
    obj = rewrite(src, tmp_path / "obj.npz")
    with np.load(obj) as z:
        data = {k: z[k] for k in z.files}
    data["name"] = np.array(["x", None], dtype=object)
    np.savez(obj, **data)
    with pytest.raises(FormatError, match=r"obj\.npz: key 'name' cannot be read"):
        read_motion_npz(obj)
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(FormatError, match="not an NPZ archive"):
        read_npz(tmp_path / "junk.npz")
    with pytest.raises(FormatError, match="no such file"):
        read_npz(tmp_path / "nothing.npz")


def test_writer_refuses_bad_input(tmp_path):
    tr = Tracks(np.zeros((2, 1, 3)))
    with pytest.raises(InputError, match="path first"):
        write_tracks_npz(tr, tmp_path / "x.npz")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"\.npz"):
        write_tracks_npz(tmp_path / "x.txt", tr)
    skin = SkinPrior(np.array([[0], [0]]), np.ones((2, 1)), 1)
    with pytest.raises(InputError, match="2 tracks"):
        write_tracks_npz(tmp_path / "x.npz", tr, skin)
    with pytest.raises(InputError, match="NUL"):
        write_tracks_npz(tmp_path / "x.npz", tr.replace(names=("a\x00",)))
    assert not (tmp_path / "x.npz").exists()
