"""glTF/GLB skinned assets: act_phys.io.gltf against an independent glTF evaluation.

The reference below parses GLB with the standard library, samples channels with scipy
(``Slerp``, ``np.interp``) or a Hermite written in matrix form, and chains per-node 4x4
``T·R·S`` matrices in glTF space, exactly as the glTF spec defines skinning:
``v(t) = Σ_k w_k · G_{j_k}(t) · IBM_{j_k} · v``. It shares no code with the reader.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from pygltflib import (
    GLTF2,
    Accessor,
    AccessorSparseIndices,
    AccessorSparseValues,
    Animation,
    AnimationChannel,
    AnimationChannelTarget,
    AnimationSampler,
    Asset,
    Attributes,
    Buffer,
    BufferView,
    Mesh,
    Node,
    Primitive,
    Scene,
    Skin,
    Sparse,
)
from scipy.spatial.transform import Rotation, Slerp

import act_phys
from act_phys.errors import FormatError, InputError
from act_phys.io.gltf import list_clips, node_rest_vs_bind, read_gltf, sample_sampler
from act_phys.motion import Motion
from act_phys.units import Y_UP_TO_Z_UP as C

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"

#: What the bundled Mesh2Motion files hold (read from the files with the explorer in
#: the module's history; these are the file's facts, asserted here).
ASSETS = {
    "fox": (
        49,
        1250,
        [
            "Bark",
            "Bite",
            "Death",
            "Fall",
            "Fetch",
            "Howl",
            "Idle",
            "Idle Alert",
            "Jump",
            "Rest Pose",
            "Run",
            "Sit",
            "Sneak",
            "Walk",
        ],
    ),
    "horse": (
        56,
        2146,
        [
            "Death",
            "Eating",
            "Head_But",
            "Idle",
            "Kick",
            "lay_to_idle",
            "Rear",
            "Rest_Pose",
            "Run",
            "Sleep",
            "Trot",
            "Turn_Left",
            "Turn_Right",
            "Walk",
        ],
    ),
    "bird": (55, 1797, ["Flap", "Glide", "Idle", "Rest Pose", "Walk"]),
    "spider": (
        56,
        924,
        [
            "Attack",
            "Bite",
            "Death",
            "Death 2",
            "Eating",
            "Hit",
            "Idle",
            "Jump",
            "Rest Pose",
            "Walk",
        ],
    ),
    "snake": (
        28,
        995,
        ["Bite", "Coiled", "Dance", "Death", "Hit", "Idle", "Rest Pose", "Side winding"],
    ),
}
#: One locomotion-like clip per asset for the along-a-clip reference comparison.
REFERENCE_CLIP = {
    "fox": "Walk",
    "horse": "Walk",
    "bird": "Flap",
    "spider": "Walk",
    "snake": "Side winding",
}


def asset_path(name: str) -> Path:
    return DATA / f"{name}-animations.glb"


@pytest.fixture(scope="module")
def assets():
    return {name: read_gltf(asset_path(name)) for name in ASSETS}


# ============================================================== independent reference

_DT = {5126: "<f4", 5121: "u1", 5123: "<u2", 5125: "<u4"}
_NC = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_NORM = {5121: 255.0, 5123: 65535.0}


def ref_load(path: Path) -> tuple[dict, bytes]:
    data = path.read_bytes()
    assert data[:4] == b"glTF"
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + n])
    m = struct.unpack_from("<I", data, 20 + n)[0]
    return doc, data[28 + n : 28 + n + m]


def ref_acc(doc: dict, blob: bytes, i: int) -> np.ndarray:
    a = doc["accessors"][i]
    bv = doc["bufferViews"][a["bufferView"]]
    dt = np.dtype(_DT[a["componentType"]])
    n = _NC[a["type"]]
    start = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
    stride = bv.get("byteStride", dt.itemsize * n)
    out = np.array(
        [np.frombuffer(blob, dt, n, start + k * stride) for k in range(a["count"])],
        dtype=np.float64,
    )
    if a.get("normalized"):
        out /= _NORM[a["componentType"]]
    return out


def ref_hermite(kt, kv, t):
    """Cubic Hermite spline, glTF layout [in, value, out] per key, in matrix form."""
    a, v, b = kv[0::3], kv[1::3], kv[2::3]
    tc = np.clip(t, kt[0], kt[-1])
    k = np.clip(np.searchsorted(kt, tc, side="right") - 1, 0, len(kt) - 2)
    d = kt[k + 1] - kt[k]
    s = (tc - kt[k]) / d
    basis = np.array([[2, -3, 0, 1], [1, -2, 1, 0], [-2, 3, 0, 0], [1, -1, 0, 0]], dtype=float)
    S = np.stack([s**3, s**2, s, np.ones_like(s)], 1)  # (T, 4)
    H = S @ basis.T  # (T, 4): h00, h10, h01, h11
    return (
        H[:, :1] * v[k]
        + H[:, 1:2] * d[:, None] * b[k]
        + H[:, 2:3] * v[k + 1]
        + H[:, 3:] * d[:, None] * a[k + 1]
    )


def ref_channels(doc, blob, anim, times):
    """{node: {path: (T, n)}}; rotations xyzw as stored."""
    out: dict[int, dict[str, np.ndarray]] = {}
    if anim is None:
        return out
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        kt = ref_acc(doc, blob, s["input"]).ravel()
        kv = ref_acc(doc, blob, s["output"])
        interp = s.get("interpolation", "LINEAR")
        path = ch["target"]["path"]
        tc = np.clip(times, kt[0], kt[-1])
        if interp == "CUBICSPLINE":
            v = ref_hermite(kt, kv, tc)
            if path == "rotation":
                v = v / np.linalg.norm(v, axis=1, keepdims=True)
        elif interp == "STEP" or len(kt) == 1:
            v = kv[np.clip(np.searchsorted(kt, tc + 1e-6, side="right") - 1, 0, len(kt) - 1)]
        elif path == "rotation":
            v = Slerp(kt, Rotation.from_quat(kv))(tc).as_quat()
        else:
            v = np.stack([np.interp(tc, kt, kv[:, c]) for c in range(kv.shape[1])], 1)
        out.setdefault(ch["target"]["node"], {})[path] = v
    return out


def ref_world(doc, trs, T):
    """{node: (T, 4, 4)} glTF world matrices by recursion from the scene roots."""
    nodes = doc["nodes"]
    W: dict[int, np.ndarray] = {}

    def local(i):
        n, d = nodes[i], trs.get(i, {})
        if "matrix" in n and not d:
            return np.broadcast_to(np.array(n["matrix"], dtype=float).reshape(4, 4).T, (T, 4, 4))
        t = d.get("translation", np.broadcast_to(n.get("translation", [0, 0, 0]), (T, 3)))
        r = d.get("rotation", np.broadcast_to(n.get("rotation", [0, 0, 0, 1]), (T, 4)))
        s = d.get("scale", np.broadcast_to(n.get("scale", [1, 1, 1]), (T, 3)))
        M = np.zeros((T, 4, 4))
        M[:, 3, 3] = 1.0
        M[:, :3, :3] = Rotation.from_quat(r).as_matrix() @ (np.eye(3) * np.asarray(s)[:, None, :])
        M[:, :3, 3] = t
        return M

    def visit(i, parent):
        W[i] = parent @ local(i)
        for c in nodes[i].get("children", []):
            visit(c, W[i])

    for root in doc["scenes"][doc.get("scene", 0)]["nodes"]:
        visit(root, np.broadcast_to(np.eye(4), (T, 4, 4)))
    return W


def polar(M):
    U, _, Vt = np.linalg.svd(M[..., :3, :3])
    out = np.array(M, dtype=float, copy=True)
    out[..., :3, :3] = U @ Vt
    return out


class Reference:
    """glTF-spec skinning of a GLB file's first skinned mesh, in glTF world coordinates."""

    def __init__(self, path: Path):
        self.doc, self.blob = ref_load(path)
        d = self.doc
        self.mesh_node = next(i for i, n in enumerate(d["nodes"]) if "skin" in n and "mesh" in n)
        self.skin = d["skins"][d["nodes"][self.mesh_node]["skin"]]
        self.ibm = (
            ref_acc(d, self.blob, self.skin["inverseBindMatrices"])
            .reshape(-1, 4, 4)
            .transpose(0, 2, 1)
        )
        attrs = d["meshes"][d["nodes"][self.mesh_node]["mesh"]]["primitives"][0]["attributes"]
        self.v = ref_acc(d, self.blob, attrs["POSITION"])
        self.j = ref_acc(d, self.blob, attrs["JOINTS_0"]).astype(int)
        w = ref_acc(d, self.blob, attrs["WEIGHTS_0"])
        self.w = w / w.sum(1, keepdims=True)
        self.names = [d["nodes"][n].get("name") for n in self.skin["joints"]]

    def animation(self, name):
        return next((a for a in self.doc.get("animations", []) if a.get("name") == name), None)

    def start(self, name):
        anim = self.animation(name)
        return min(ref_acc(self.doc, self.blob, s["input"]).min() for s in anim["samplers"])

    def joint_world(self, clip, times):
        """(T, J, 4, 4) joint world matrices in the skin's joint order."""
        trs = ref_channels(self.doc, self.blob, self.animation(clip), np.asarray(times))
        W = ref_world(self.doc, trs, len(times))
        return np.stack([W[n] for n in self.skin["joints"]], 1)

    def skin_vertices(self, G, ibm=None):
        """(T, V, 3) LBS with joint world matrices G (T, J, 4, 4)."""
        M = G @ (self.ibm if ibm is None else ibm)
        vh = np.concatenate([self.v, np.ones((len(self.v), 1))], 1)
        out = np.zeros((len(G), len(self.v), 3))
        for k in range(self.j.shape[1]):
            out += (
                self.w[None, :, k, None]
                * np.einsum("tpab,pb->tpa", M[:, self.j[:, k]], vh)[..., :3]
            )
        return out


def joint_index(asset, ref):
    return [asset.skeleton.names.index(n) for n in ref.names]


def assert_follows(asset, motion, ref, G, *, raw_tol):
    """Joint origins and LBS against rigid (polar) joint transforms with their rigid bind
    pose: to 1e-9 of the scale when the clip carries per-frame translations (the file's
    exact values); otherwise the skeleton's bind-pose offsets stand in for the nodes'
    rest translations, which the float32 file matches to ~1e-7: 1e-6 of the scale.
    Against the file's raw matrices: within ``raw_tol`` (m)."""
    scale = asset.skeleton.scale
    tol = (1e-9 if motion.translations is not None else 1e-6) * scale
    idx = joint_index(asset, ref)
    np.testing.assert_allclose(motion.positions()[:, idx], G[..., :3, 3] @ C.T, atol=tol)
    ours = asset.skin(motion)
    rigid_ibm = np.linalg.inv(polar(np.linalg.inv(ref.ibm)))
    rigid = ref.skin_vertices(polar(G), rigid_ibm) @ C.T
    assert np.linalg.norm(ours - rigid, axis=-1).max() < tol
    raw = ref.skin_vertices(G) @ C.T
    assert np.linalg.norm(ours - raw, axis=-1).max() < raw_tol


# ============================================================== bundled assets


@pytest.mark.parametrize("name", list(ASSETS))
def test_joints_vertices_and_clips(assets, name):
    joints, verts, clips = ASSETS[name]
    a = assets[name]
    sk = a.skeleton
    assert sk.num_joints == joints
    assert len(a.mesh.vertices) == verts
    assert list_clips(asset_path(name)) == clips
    assert list(a.clip_names) == clips
    assert sk.names[0] == "root" and sk.parents[0] == -1
    assert all(m.skeleton is sk for m in a.clips.values())
    src = sk.source
    assert (src.format, src.up, src.scale, src.unit, src.scale_guessed) == (
        "gltf",
        "Y",
        1.0,
        "m",
        False,
    )
    assert src.path == str(asset_path(name))
    np.testing.assert_allclose(a.skin_weights.sum(1), 1.0, atol=1e-12)
    assert a.skin_joints.shape == a.skin_weights.shape == (verts, 4)
    # Z-up: the animals stand on the ground plane (lowest vertex within 4 cm of z = 0;
    # the snake's jaw dips 3.8 cm below it), and extend upwards.
    z = a.mesh.vertices[:, 2]
    assert abs(z.min()) < 0.04 and z.max() > 0.15


@pytest.mark.parametrize("name", list(ASSETS))
def test_bind_pose_lbs_reproduces_rest_mesh(assets, name):
    a = assets[name]
    skinned = a.skin(Motion.rest(a.skeleton))[0]
    err = np.linalg.norm(skinned - a.mesh.vertices, axis=1).max()
    assert err < 1e-6 * a.skeleton.scale


@pytest.mark.parametrize("name", list(ASSETS))
def test_rest_pose_is_the_files_bind_pose(assets, name):
    """The skeleton's rest pose is inv(IBM) of the file, rotated Z-up: joint origins to
    1e-9 of the scale, frames equal to the rigid (polar) part of inv(IBM)."""
    a = assets[name]
    ref = Reference(asset_path(name))
    idx = joint_index(a, ref)
    B = polar(np.linalg.inv(ref.ibm))
    R, p = a.skeleton.rest_transforms()
    np.testing.assert_allclose(p[idx], B[:, :3, 3] @ C.T, atol=1e-9 * a.skeleton.scale)
    np.testing.assert_allclose(R[idx], C @ B[:, :3, :3], atol=1e-9)
    # The mesh is the file's POSITION rotated Z-up, vertex for vertex.
    np.testing.assert_allclose(a.mesh.vertices, ref.v @ C.T, atol=1e-12)


@pytest.mark.parametrize("name", list(ASSETS))
def test_node_rest_pose_equals_bind_pose_to_float32(assets, name):
    """Finding: in every bundled asset the nodes' rest TRS is the bind pose up to float32
    round-off (< 3e-6 m, < 1e-6 rad), and glTF skinning at the node rest pose lands on
    the mesh to < 1e-5 of the scale."""
    a = assets[name]
    d = node_rest_vs_bind(asset_path(name))
    assert d["position_m"] < 5e-6 and d["rotation_rad"] < 1e-6 and d["stretch"] < 1e-5
    ref = Reference(asset_path(name))
    v = ref.skin_vertices(ref.joint_world(None, np.zeros(1)))[0] @ C.T
    assert np.linalg.norm(v - a.mesh.vertices, axis=1).max() < 1e-5 * a.skeleton.scale


@pytest.mark.parametrize("name", list(ASSETS))
def test_clip_follows_gltf_reference(name):
    """Along a clip sampled between keys (47 fps), against the spec's evaluation:
    joint origins and rigid skinning exact; against the file's raw, slightly scaled
    matrices within the bound that scale noise allows."""
    clip = REFERENCE_CLIP[name]
    a = read_gltf(asset_path(name), fps=47.0, clips=[clip])
    m = a.clips[clip]
    assert m.translations is not None  # the hips translate in every bundled clip
    frames = np.linspace(0, m.num_frames - 1, 5).round().astype(int)
    sub = Motion(a.skeleton, m.fps, m.root_pos[frames], m.rotations[frames], m.translations[frames])
    ref = Reference(asset_path(name))
    G = ref.joint_world(clip, ref.start(clip) + frames / 47.0)
    # The file's matrices carry exporter scale noise (singular values 1 ± σ); rigid bones
    # cannot follow it, and the vertex error is bounded by ~2σ times the lever arm.
    sv = np.concatenate(
        [
            np.linalg.svd(G[..., :3, :3], compute_uv=False).ravel(),
            np.linalg.svd(ref.ibm[:, :3, :3], compute_uv=False).ravel(),
        ]
    )
    sigma = np.abs(sv - 1).max()
    assert 0 < sigma < 1e-4
    bind_pos = np.linalg.inv(ref.ibm)[:, :3, 3]
    lever = np.linalg.norm(ref.v[:, None] - bind_pos[ref.j], axis=-1).max()
    assert_follows(a, sub, ref, G, raw_tol=2.1 * sigma * lever + 1e-9 * a.skeleton.scale)


def test_linear_rotation_is_slerp_between_keys():
    """fox Walk keys are at 30 fps; at 90 fps frame 3k+1 is a third of the way from key
    k to k+1. Hand slerp: q = sin((1-u)θ)/sin θ · q0 + sin(uθ)/sin θ · q1."""
    path = asset_path("fox")
    ref = Reference(path)
    anim = ref.animation("Walk")
    a = read_gltf(path, fps=90.0, clips=["Walk"])
    m = a.clips["Walk"]
    t0 = ref.start("Walk")
    checked = 0
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        if ch["target"]["path"] != "rotation" or s["interpolation"] != "LINEAR":
            continue
        kt = ref_acc(ref.doc, ref.blob, s["input"]).ravel()
        kv = ref_acc(ref.doc, ref.blob, s["output"])[:, [3, 0, 1, 2]]  # xyzw → wxyz
        kv /= np.linalg.norm(kv, axis=1, keepdims=True)
        j = a.skeleton.names.index(ref.doc["nodes"][ch["target"]["node"]]["name"])
        if j == 0 or abs(kt[0] - t0) > 1e-6:
            continue
        k = len(kt) // 2
        q0, q1 = kv[k], kv[k + 1] * np.sign(kv[k] @ kv[k + 1])
        theta = np.arccos(np.clip(q0 @ q1, -1, 1))
        u = 1.0 / 3.0
        expect = (np.sin((1 - u) * theta) * q0 + np.sin(u * theta) * q1) / np.sin(theta)
        # The sampler itself, on the stored keys, to round-off:
        got = sample_sampler(
            kt, kv, "LINEAR", np.array([kt[k] + u * (kt[k + 1] - kt[k])]), rotation=True
        )[0]
        assert min(np.abs(got - expect).max(), np.abs(got + expect).max()) < 1e-12
        # The clip's local rotation (through the world-matrix chain and polar
        # decomposition of float32, slightly scaled nodes): to 1e-6.
        f = 3 * k + 1
        assert abs(t0 + f / 90.0 - (kt[k] + u * (kt[k + 1] - kt[k]))) < 1e-6
        q = m.rotations[f, j]
        assert min(np.abs(q - expect).max(), np.abs(q + expect).max()) < 1e-6
        checked += 1
    assert checked > 20


def test_dispatch_load_and_load_asset():
    path = asset_path("spider")
    a = act_phys.load_asset(path)
    assert a.skeleton.num_joints == 56
    m = act_phys.load(path, clip="Walk")
    assert m.name == "Walk" and m.fps == 30.0 and m.skeleton.num_joints == 56


# ============================================================== hand-built glTF files

FLOAT, UBYTE, USHORT, UINT = 5126, 5121, 5123, 5125
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def xyzw(axis, deg):
    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float)).as_quat()


class Builder:
    """A glTF built with pygltflib from numpy arrays (one buffer)."""

    def __init__(self):
        self.g = GLTF2(asset=Asset(version="2.0"), scene=0)
        self.blob = bytearray()

    def view(self, data: bytes) -> int:
        while len(self.blob) % 4:
            self.blob += b"\0"
        self.g.bufferViews.append(
            BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data))
        )
        self.blob += data
        return len(self.g.bufferViews) - 1

    def acc(self, arr, type_="VEC3", comp=FLOAT, normalized=False, sparse=None) -> int:
        a = np.asarray(arr, dtype={FLOAT: "<f4", UBYTE: "u1", USHORT: "<u2", UINT: "<u4"}[comp])
        a = a.reshape(-1, _WIDTH[type_])
        acc = Accessor(
            bufferView=self.view(a.tobytes()),
            componentType=comp,
            count=len(a),
            type=type_,
            normalized=normalized,
            min=a.min(0).tolist() if comp == FLOAT else [],
            max=a.max(0).tolist() if comp == FLOAT else [],
        )
        if sparse is not None:
            idx, vals = sparse
            acc.sparse = Sparse(
                count=len(idx),
                indices=AccessorSparseIndices(
                    bufferView=self.view(np.asarray(idx, "<u2").tobytes()), componentType=USHORT
                ),
                values=AccessorSparseValues(
                    bufferView=self.view(np.asarray(vals, "<f4").tobytes())
                ),
            )
        self.g.accessors.append(acc)
        return len(self.g.accessors) - 1

    def node(self, **kw) -> int:
        self.g.nodes.append(Node(**kw))
        return len(self.g.nodes) - 1

    def animation(self, name, channels):
        """channels: (node, path, interpolation, times, values)."""
        anim = Animation(name=name)
        for node, path, interp, times, values in channels:
            typ = "VEC4" if path == "rotation" else "VEC3"
            anim.samplers.append(
                AnimationSampler(
                    input=self.acc(times, "SCALAR"),
                    output=self.acc(values, typ),
                    interpolation=interp,
                )
            )
            anim.channels.append(
                AnimationChannel(
                    sampler=len(anim.samplers) - 1,
                    target=AnimationChannelTarget(node=node, path=path),
                )
            )
        self.g.animations.append(anim)

    def finish(self) -> GLTF2:
        self.g.buffers = [Buffer(byteLength=len(self.blob))]
        self.g.set_binary_blob(bytes(self.blob))
        return self.g

    def save(self, path: Path, form: str = "glb") -> Path:
        g = self.finish()
        if form == "glb":
            g.save_binary(str(path))
            return path
        j = json.loads(g.gltf_to_json())
        if form == "datauri":
            j["buffers"][0]["uri"] = (
                "data:application/gltf-buffer;base64," + base64.b64encode(bytes(self.blob)).decode()
            )
        else:  # external .bin with a space in its name, URI-encoded
            (path.parent / "rig data.bin").write_bytes(bytes(self.blob))
            j["buffers"][0]["uri"] = "rig%20data.bin"
        path.write_text(json.dumps(j))
        return path


def world_rest(b: Builder) -> dict[int, np.ndarray]:
    """Rest world matrices of a builder's nodes (numpy, glTF space)."""
    nodes = b.g.nodes
    parent = {c: i for i, n in enumerate(nodes) for c in n.children}
    out = {}

    def local(n):
        M = np.eye(4)
        R = Rotation.from_quat(n.rotation or [0, 0, 0, 1]).as_matrix()
        M[:3, :3] = R * np.asarray(n.scale or [1, 1, 1])[None, :]
        M[:3, 3] = n.translation or [0, 0, 0]
        return M

    def get(i):
        if i not in out:
            out[i] = local(nodes[i]) if i not in parent else get(parent[i]) @ local(nodes[i])
        return out[i]

    for i in range(len(nodes)):
        get(i)
    return out


ARM_Q0 = xyzw([1, 0, 0], -90)
ARM_Q1 = (Rotation.from_rotvec([0, 0, np.pi / 4]) * Rotation.from_quat(ARM_Q0)).as_quat()
TIP_OUT = np.array([0.3, -0.2, 0.5, 0.1])
TIP_IN = np.array([-0.4, 0.1, 0.2, -0.3])


def two_bone(
    *,
    root_scale=None,
    tip_scale=None,
    skin_order=("tip", "root"),
    extra_attrs=False,
    mesh_under_tip=False,
    sparse=False,
) -> Builder:
    """Armature (non-joint: translation, Rx(-90°), scale 0.01) → root → tip, in cm.

    Clips: "Cubic" (CUBICSPLINE tip rotation + root translation), "Linear" (tip turns
    0→90° about its Z from t = 0.2 s to 1.2 s), "Step" (STEP tip translation; LINEAR
    rotation of the non-joint Armature).
    """
    b = Builder()
    root = b.node(name="root", translation=[0.0, 0.0, 100.0], rotation=xyzw([1, 0, 0], 30).tolist())
    tip = b.node(name="tip", translation=[0.0, 80.0, 0.0], rotation=xyzw([0, 0, 1], 20).tolist())
    b.g.nodes[root].children = [tip]
    if root_scale is not None:
        b.g.nodes[root].scale = list(root_scale)
    if tip_scale is not None:
        b.g.nodes[tip].scale = list(tip_scale)
    mesh_node = b.node(name="Body", mesh=0, skin=0)
    arm = b.node(
        name="Armature",
        translation=[0.5, 0.0, 0.2],
        rotation=xyzw([1, 0, 0], -90).tolist(),
        scale=[0.01, 0.01, 0.01],
        children=[root] if mesh_under_tip else [root, mesh_node],
    )
    if mesh_under_tip:
        b.g.nodes[tip].children = [mesh_node]
    b.g.scenes = [Scene(nodes=[arm])]
    W = world_rest(b)
    joints = [{"root": root, "tip": tip}[n] for n in skin_order]
    ibm = np.stack([np.linalg.inv(W[j]) for j in joints])
    # Vertices along the two bones (glTF world, m), jittered, blended across the elbow.
    rng = np.random.default_rng(3)
    p_root, p_tip = W[root][:3, 3], W[tip][:3, 3]
    p_end = (W[tip] @ np.array([0, 80.0, 0, 1]))[:3]
    u = np.linspace(0, 1, 12)
    verts = np.concatenate(
        [p_root + u[:, None] * (p_tip - p_root), p_tip + u[:, None] * (p_end - p_tip)]
    )
    verts += rng.normal(scale=0.05, size=verts.shape)
    V = len(verts)
    w_tip = np.clip(np.concatenate([u - 0.6, 0.4 + u]), 0, 1)
    k_root, k_tip = skin_order.index("root"), skin_order.index("tip")
    J0 = np.zeros((V, 4), dtype=int)
    J0[:, 0], J0[:, 1] = k_root, k_tip
    W0 = np.zeros((V, 4))
    W0[:, 0], W0[:, 1] = 1 - w_tip, w_tip
    faces = np.array([[i, i + 1, i + 12] for i in range(11)], dtype=np.uint16)
    attrs = Attributes(
        POSITION=b.acc(verts, sparse=None if not sparse else ([0, 5], [[1, 2, 3], [4, 5, 6]])),
        JOINTS_0=b.acc(J0, "VEC4", UBYTE),
        WEIGHTS_0=b.acc(W0, "VEC4"),
    )
    if extra_attrs:
        # Normalised UNSIGNED_BYTE weights in set 0, a second set in USHORT, a vertex
        # with no weight at all.
        W0b = np.round(W0 * 0.7 * 255)
        J1 = np.zeros((V, 4), dtype=int)
        J1[:, 0] = k_tip
        W1 = np.zeros((V, 4))
        W1[:, 0] = np.round(0.3 * 65535)
        W0b[7] = 0
        W1[7] = 0
        attrs.WEIGHTS_0 = b.acc(W0b, "VEC4", UBYTE, normalized=True)
        attrs.JOINTS_1 = b.acc(J1, "VEC4", UBYTE)
        attrs.WEIGHTS_1 = b.acc(W1, "VEC4", USHORT, normalized=True)
    b.g.meshes = [
        Mesh(
            primitives=[Primitive(attributes=attrs, indices=b.acc(faces.ravel(), "SCALAR", USHORT))]
        )
    ]
    b.g.skins = [
        Skin(
            joints=joints, inverseBindMatrices=b.acc(ibm.transpose(0, 2, 1).reshape(-1, 16), "MAT4")
        )
    ]
    # ---- clips
    cubic_t = np.array([0.0, 0.5, 1.0])
    q_keys = np.stack([xyzw([0, 0, 1], 20), xyzw([0.3, 0, 1], 60), xyzw([0, 0.5, 1], -10)])
    tan_in = np.stack([TIP_IN * 0.5, TIP_IN, TIP_IN * 0.2])
    tan_out = np.stack([TIP_OUT, TIP_OUT * 0.3, TIP_OUT * 0.7])
    rot_vals = np.stack([tan_in, q_keys, tan_out], 1).reshape(-1, 4)
    tr_keys = np.array([[0.0, 0.0, 100.0], [10.0, 5.0, 100.0], [0.0, 20.0, 90.0]])
    tr_vals = np.stack([tr_keys * 0 + [1.0, -2.0, 0.5], tr_keys, tr_keys * 0 + [-3.0, 4.0, 1.0]], 1)
    b.animation(
        "Cubic",
        [
            (tip, "rotation", "CUBICSPLINE", cubic_t, rot_vals),
            (root, "translation", "CUBICSPLINE", cubic_t, tr_vals.reshape(-1, 3)),
        ],
    )
    b.animation(
        "Linear",
        [
            (
                tip,
                "rotation",
                "LINEAR",
                np.array([0.2, 1.2]),
                np.stack([xyzw([0, 0, 1], 0), xyzw([0, 0, 1], 90)]),
            )
        ],
    )
    b.animation(
        "Step",
        [
            (
                tip,
                "translation",
                "STEP",
                np.array([0.0, 0.3, 0.6]),
                np.array([[0, 80.0, 0], [0, 60.0, 5], [0, 90.0, -5]]),
            ),
            (arm, "rotation", "LINEAR", np.array([0.0, 0.6]), np.stack([ARM_Q0, ARM_Q1])),
        ],
    )
    return b


@pytest.fixture()
def rig_path(tmp_path):
    return two_bone().save(tmp_path / "rig.glb")


def test_tiny_rig_units_axes_and_bind(rig_path):
    """Armature's translation, rotation and 0.01 scale are baked into the skeleton."""
    a = read_gltf(rig_path)
    sk = a.skeleton
    assert sk.names == ("root", "tip")  # root first although the skin lists tip first
    np.testing.assert_allclose(sk.bone_lengths[1], 0.8, atol=1e-12)  # 80 cm
    b = two_bone()
    W = world_rest(b)
    np.testing.assert_allclose(sk.rest_positions[0], C @ W[0][:3, 3], atol=1e-12)
    np.testing.assert_allclose(sk.rest_positions[1], C @ W[1][:3, 3], atol=1e-12)
    R, _ = sk.rest_transforms()
    np.testing.assert_allclose(R[1], C @ W[1][:3, :3] / 0.01, atol=1e-7)  # float32 quats
    # Children keep the file's local rotation (only the root carries C).
    q = sk.rest_rotations[1]
    np.testing.assert_allclose(np.abs(q @ xyzw([0, 0, 1], 20)[[3, 0, 1, 2]]), 1.0, atol=1e-7)
    skinned = a.skin(Motion.rest(sk))[0]
    assert np.linalg.norm(skinned - a.mesh.vertices, axis=1).max() < 1e-12


@pytest.mark.parametrize("clip", ["Cubic", "Linear", "Step"])
def test_tiny_rig_follows_reference(rig_path, clip):
    """Uniform ancestor scale and an animated non-joint ancestor: exact LBS (float32
    matrices in the file: 1e-6 of the scale against them)."""
    a = read_gltf(rig_path, fps=23.0)
    m = a.clips[clip]
    ref = Reference(rig_path)
    G = ref.joint_world(clip, ref.start(clip) + np.arange(m.num_frames) / 23.0)
    assert_follows(a, m, ref, G, raw_tol=1e-6 * a.skeleton.scale)


def test_cubicspline_matches_hermite(rig_path):
    a = read_gltf(rig_path, fps=40.0, clips=["Cubic"])
    m = a.clips["Cubic"]
    t = m.times
    kt = np.array([0.0, 0.5, 1.0])
    # Independent evaluation of the tip rotation spline (xyzw as stored, then wxyz).
    q_keys = np.stack([xyzw([0, 0, 1], 20), xyzw([0.3, 0, 1], 60), xyzw([0, 0.5, 1], -10)])
    tan_in = np.stack([TIP_IN * 0.5, TIP_IN, TIP_IN * 0.2])
    tan_out = np.stack([TIP_OUT, TIP_OUT * 0.3, TIP_OUT * 0.7])
    k = np.minimum((t / 0.5).astype(int), 1)
    s = (t - kt[k]) / 0.5
    h00, h10, h01, h11 = (
        2 * s**3 - 3 * s**2 + 1,
        s**3 - 2 * s**2 + s,
        3 * s**2 - 2 * s**3,
        s**3 - s**2,
    )
    q = (
        h00[:, None] * q_keys[k]
        + 0.5 * h10[:, None] * tan_out[k]
        + h01[:, None] * q_keys[k + 1]
        + 0.5 * h11[:, None] * tan_in[k + 1]
    )
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    got = m.rotations[:, 1][:, [1, 2, 3, 0]]  # wxyz → xyzw
    dot = np.abs(np.sum(got * q, axis=1))
    np.testing.assert_allclose(dot, 1.0, atol=1e-12)
    # Keys are hit exactly and the spline leaves key 0 along its out-tangent and enters
    # key 1 along its in-tangent (finite differences of the sampler).
    tr_keys = np.array([[0.0, 0.0, 100.0], [10.0, 5.0, 100.0], [0.0, 20.0, 90.0]])
    a_in = np.array([1.0, -2.0, 0.5])
    b_out = np.array([-3.0, 4.0, 1.0])
    vals = np.stack([tr_keys * 0 + a_in, tr_keys, tr_keys * 0 + b_out], 1).reshape(-1, 3)
    h = 1e-5
    tq = np.array([0.0, h, 2 * h, 0.5 - 2 * h, 0.5 - h, 0.5, 1.0])
    f = sample_sampler(kt, vals, "CUBICSPLINE", tq)
    np.testing.assert_allclose(f[[0, 5, 6]], tr_keys, atol=1e-12)
    # Second-order one-sided differences (truncation ~1e-7 here).
    np.testing.assert_allclose((-3 * f[0] + 4 * f[1] - f[2]) / (2 * h), b_out, atol=1e-5)
    np.testing.assert_allclose((3 * f[5] - 4 * f[4] + f[3]) / (2 * h), a_in, atol=1e-5)


def test_linear_rotation_analytic(rig_path):
    """Tip turns 0→90° about its Z over 1 s starting at 0.2 s: frame f at 10 fps has
    turned exactly 9·f degrees (the clip is re-based to start at 0)."""
    a = read_gltf(rig_path, fps=10.0, clips=["Linear"])
    m = a.clips["Linear"]
    assert m.num_frames == 11
    ang = np.radians(9.0 * np.arange(11))
    expect = np.stack([np.cos(ang / 2), 0 * ang, 0 * ang, np.sin(ang / 2)], 1)
    np.testing.assert_allclose(np.abs(np.sum(m.rotations[:, 1] * expect, 1)), 1.0, atol=1e-12)
    assert m.translations is None  # the tip's translation never leaves its rest offset


def test_step_holds_values_and_switches_on_keys(rig_path):
    a = read_gltf(rig_path, fps=10.0, clips=["Step"])
    m = a.clips["Step"]
    assert m.num_frames == 7 and m.translations is not None
    keys = np.array([[0, 80.0, 0], [0, 60.0, 5], [0, 90.0, -5]]) * 0.01  # cm → m
    expect = keys[[0, 0, 0, 1, 1, 1, 2]]  # frames at 0.3 s and 0.6 s land on their keys
    np.testing.assert_allclose(m.translations[:, 1], expect, atol=1e-9)
    vals = np.array([[0.0], [1.0], [2.0]])
    got = sample_sampler(np.array([0.0, 0.3, 0.6]), vals, "STEP", np.array([0.1, 0.29, 0.5, 9]))
    np.testing.assert_array_equal(got.ravel(), [0, 0, 1, 2])


@pytest.mark.parametrize("form", ["datauri", "bin"])
def test_gltf_json_with_datauri_or_external_buffer(tmp_path, rig_path, form):
    glb = read_gltf(rig_path)
    other = read_gltf(two_bone().save(tmp_path / "rig.gltf", form))
    np.testing.assert_array_equal(other.mesh.vertices, glb.mesh.vertices)
    np.testing.assert_array_equal(other.skin_weights, glb.skin_weights)
    for name in glb.clips:
        np.testing.assert_array_equal(other.clips[name].rotations, glb.clips[name].rotations)
    assert list_clips(tmp_path / "rig.gltf") == ["Cubic", "Linear", "Step"]


def test_weights_decoding_second_set_and_orphans(tmp_path):
    """WEIGHTS_0 as normalised UNSIGNED_BYTE (×0.7), WEIGHTS_1 as normalised
    UNSIGNED_SHORT (0.3 on the tip), skin joints listed tip-first, one vertex without
    weight: per-joint weights equal the reference decoding, renormalised."""
    path = two_bone(extra_attrs=True, mesh_under_tip=True).save(tmp_path / "w.glb")
    a = read_gltf(path)
    doc, blob = ref_load(path)
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    V, J = len(a.mesh.vertices), a.skeleton.num_joints
    skin_to_skeleton = [
        a.skeleton.index(doc["nodes"][n]["name"]) for n in doc["skins"][0]["joints"]
    ]
    expect = np.zeros((V, J))
    for k in (0, 1):
        jk = ref_acc(doc, blob, attrs[f"JOINTS_{k}"]).astype(int)
        wk = ref_acc(doc, blob, attrs[f"WEIGHTS_{k}"])
        for c in range(4):
            np.add.at(expect, (np.arange(V), np.take(skin_to_skeleton, jk[:, c])), wk[:, c])
    total = expect.sum(1)
    assert total[7] == 0 and np.all(total[np.arange(V) != 7] > 0.99)
    expect[7, a.skeleton.index("tip")] = 1.0  # orphan → the mesh node's joint ancestor
    expect /= expect.sum(1, keepdims=True)
    got = np.zeros((V, J))
    live = a.skin_joints >= 0
    np.add.at(got, (np.nonzero(live)[0], a.skin_joints[live]), a.skin_weights[live])
    np.testing.assert_allclose(got, expect, atol=1e-12)
    assert a.skin_joints.shape == (V, 8)
    assert np.all(a.skin_joints[a.skin_weights == 0] == -1)
    # Not trivially normalised: set 0 alone sums to ~0.7 for every weighted vertex.
    w0 = ref_acc(doc, blob, attrs["WEIGHTS_0"]).sum(1)
    np.testing.assert_allclose(w0[np.arange(V) != 7], 0.7, atol=3e-3)


def test_sparse_positions(tmp_path):
    a = read_gltf(two_bone(sparse=True).save(tmp_path / "s.glb"))
    np.testing.assert_allclose(
        a.mesh.vertices[[0, 5]], np.array([[1, 2, 3], [4, 5, 6]]) @ C.T, atol=1e-6
    )


def test_scale_and_up_options(rig_path):
    a = read_gltf(rig_path)
    half = read_gltf(rig_path, scale=0.5)
    np.testing.assert_allclose(half.mesh.vertices, 0.5 * a.mesh.vertices, atol=1e-12)
    np.testing.assert_allclose(half.skeleton.offsets, 0.5 * a.skeleton.offsets, atol=1e-12)
    np.testing.assert_allclose(
        half.clips["Cubic"].root_pos, 0.5 * a.clips["Cubic"].root_pos, atol=1e-12
    )
    assert half.skeleton.source.scale == 0.5 and half.skeleton.source.unit == "custom"
    z = read_gltf(rig_path, up="Z")
    np.testing.assert_allclose(z.mesh.vertices, a.mesh.vertices @ C, atol=1e-12)
    assert z.skeleton.source.up == "Z"
    sub = read_gltf(rig_path, clips=["Step"])
    assert list(sub.clips) == ["Step"]
    with pytest.raises(InputError, match="Nope"):
        read_gltf(rig_path, clips=["Nope"])
    with pytest.raises(InputError):
        read_gltf(rig_path, fps=0)
    with pytest.raises(InputError):
        read_gltf(rig_path, up="X")


def test_uniform_joint_scale_is_exact(tmp_path):
    p = two_bone(root_scale=(1.3, 1.3, 1.3)).save(tmp_path / "u.glb")
    a = read_gltf(p, fps=17.0)
    np.testing.assert_allclose(a.skeleton.bone_lengths[1], 1.3 * 0.8, atol=1e-6)
    ref = Reference(p)
    m = a.clips["Cubic"]
    G = ref.joint_world("Cubic", np.arange(m.num_frames) / 17.0)
    assert_follows(a, m, ref, G, raw_tol=1e-6 * a.skeleton.scale)


def test_non_uniform_scale_raises(tmp_path):
    p = two_bone(tip_scale=(1.0, 1.5, 1.0)).save(tmp_path / "n.glb")
    with pytest.raises(FormatError, match=r"'tip'.*non-uniform") as e:
        read_gltf(p)
    assert e.value.path == str(p)
    b = two_bone()
    b.animation(
        "Squash", [(1, "scale", "LINEAR", np.array([0.0, 1.0]), np.array([[1, 1, 1], [1, 2, 1.0]]))]
    )
    with pytest.raises(FormatError, match=r"'tip'.*non-uniform animated scale"):
        read_gltf(b.save(tmp_path / "n2.glb"))


def test_animated_uniform_scale_warns_but_keeps_joints(tmp_path):
    b = two_bone()
    b.animation(
        "Grow", [(0, "scale", "LINEAR", np.array([0.0, 1.0]), np.array([[1, 1, 1], [2, 2, 2.0]]))]
    )
    p = b.save(tmp_path / "g.glb")
    with pytest.warns(UserWarning, match="scale changes"):
        a = read_gltf(p, fps=5.0, clips=["Grow"])
    ref = Reference(p)
    G = ref.joint_world("Grow", np.arange(6) / 5.0)
    np.testing.assert_allclose(
        a.clips["Grow"].positions()[:, joint_index(a, ref)], G[..., :3, 3] @ C.T, atol=1e-12
    )


def forest(common: bool) -> Builder:
    """Two joint chains A→A2 and B, under a common non-joint "Armature" or at top level."""
    b = Builder()
    a2 = b.node(name="A2", translation=[0.0, 0.5, 0.0])
    a = b.node(
        name="A", translation=[0.2, 1.0, 0.0], rotation=xyzw([0, 0, 1], 30).tolist(), children=[a2]
    )
    bb = b.node(name="B", translation=[-0.2, 1.0, 0.0])
    mesh = b.node(name="Body", mesh=0, skin=0)
    if common:
        arm = b.node(
            name="Armature",
            translation=[1.0, 0, 0],
            rotation=xyzw([0, 1, 0], 90).tolist(),
            children=[a, bb, mesh],
        )
        b.g.scenes = [Scene(nodes=[arm])]
    else:
        b.g.scenes = [Scene(nodes=[a, bb, mesh])]
    W = world_rest(b)
    joints = [a, a2, bb]
    ibm = np.stack([np.linalg.inv(W[j]) for j in joints])
    verts = np.stack([W[j][:3, 3] for j in joints]) + np.array([0, 0.1, 0])
    verts = np.concatenate([verts, verts + np.array([0.05, 0, 0])])
    J0 = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [2, 0, 0, 0]] * 2)
    W0 = np.array([[1.0, 0, 0, 0]] * 6)
    attrs = Attributes(
        POSITION=b.acc(verts), JOINTS_0=b.acc(J0, "VEC4", UBYTE), WEIGHTS_0=b.acc(W0, "VEC4")
    )
    b.g.meshes = [
        Mesh(
            primitives=[
                Primitive(
                    attributes=attrs,
                    indices=b.acc(np.array([0, 1, 3, 1, 2, 4], np.uint16), "SCALAR", USHORT),
                )
            ]
        )
    ]
    b.g.skins = [
        Skin(
            joints=joints, inverseBindMatrices=b.acc(ibm.transpose(0, 2, 1).reshape(-1, 16), "MAT4")
        )
    ]
    anims = [
        (
            a,
            "rotation",
            "LINEAR",
            np.array([0.0, 1.0]),
            np.stack([xyzw([0, 0, 1], 30), xyzw([1, 0, 0], 50)]),
        )
    ]
    if common:
        anims.append(
            (
                4,
                "translation",
                "LINEAR",
                np.array([0.0, 1.0]),
                np.array([[1.0, 0, 0], [1.0, 0.3, 2.0]]),
            )
        )
    b.animation("Move", anims)
    return b


@pytest.mark.parametrize("common", [True, False])
def test_joint_forest_gets_a_root(tmp_path, common):
    p = forest(common).save(tmp_path / "f.glb")
    a = read_gltf(p, fps=8.0)
    root = "Armature" if common else "__root__"
    assert a.skeleton.names == (root, "A", "A2", "B")
    assert not np.any(a.skin_joints == 0)
    assert (
        np.linalg.norm(a.skin(Motion.rest(a.skeleton))[0] - a.mesh.vertices, axis=1).max() < 1e-12
    )
    ref = Reference(p)
    m = a.clips["Move"]
    G = ref.joint_world("Move", np.arange(m.num_frames) / 8.0)
    assert_follows(a, m, ref, G, raw_tol=1e-6 * a.skeleton.scale)


# ============================================================== broken input


def _corrupt(tmp_path, edit) -> Path:
    b = two_bone()
    b.finish()
    edit(b.g)
    return b.save(tmp_path / "bad.glb")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda g: setattr(g, "skins", []), "no skin"),
        (lambda g: [setattr(n, "skin", None) for n in g.nodes], "no skinned mesh"),
        (
            lambda g: [setattr(n, "mesh", None) or setattr(n, "skin", None) for n in g.nodes],
            "no mesh",
        ),
        (lambda g: setattr(g.skins[0], "inverseBindMatrices", 999), "accessor 999 does not exist"),
        (lambda g: setattr(g.skins[0], "inverseBindMatrices", None), "inverseBindMatrices"),
        (lambda g: setattr(g.meshes[0].primitives[0].attributes, "POSITION", None), "POSITION"),
        (lambda g: setattr(g.skins[0], "joints", [1, 99]), "joint node 99 does not exist"),
        (lambda g: setattr(g.bufferViews[0], "byteLength", 10**7), "runs past the end"),
        (lambda g: setattr(g.accessors[0], "count", 10**6), "need"),
        (lambda g: setattr(g.animations[0].channels[0], "sampler", 7), "sampler 7 does not exist"),
        (
            lambda g: setattr(g.animations[0].samplers[0], "interpolation", "BEZIER"),
            "interpolation",
        ),
        (lambda g: setattr(g.nodes[0], "children", [0]), "two parents|cycle"),
        (lambda g: setattr(g, "extensionsRequired", ["KHR_draco_mesh_compression"]), "draco"),
    ],
)
def test_broken_files_raise_format_error(tmp_path, edit, message):
    p = _corrupt(tmp_path, edit)
    with pytest.raises(FormatError, match=message) as e:
        read_gltf(p)
    assert e.value.path == str(p)


def test_bad_joint_index_raises(tmp_path):
    b = two_bone()
    acc = b.g.meshes[0].primitives[0].attributes.JOINTS_0
    bv = b.g.bufferViews[b.g.accessors[acc].bufferView]
    b.blob[bv.byteOffset] = 9  # vertex 0, first influence (weight > 0): joint 9 of 2
    p = b.save(tmp_path / "j.glb")
    with pytest.raises(FormatError, match="vertex 0 uses joint index 9, the skin has 2"):
        read_gltf(p)


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"hello world",
        b"glTF\x02\x00\x00\x00\xff\xff\x00\x00",
        b"{}",
        b'{"asset": 3}',
        b"\x00\xff" * 40,
    ],
)
def test_not_gltf_raises_format_error(tmp_path, content):
    p = tmp_path / "x.glb"
    p.write_bytes(content)
    with pytest.raises(FormatError) as e:
        read_gltf(p)
    assert e.value.path == str(p)
    with pytest.raises(FormatError):
        list_clips(p)


def test_missing_external_buffer(tmp_path):
    p = two_bone().save(tmp_path / "rig.gltf", "bin")
    (tmp_path / "rig data.bin").unlink()
    with pytest.raises(FormatError, match="not found"):
        read_gltf(p)


def test_pygltflib_reads_what_the_builder_wrote(rig_path):
    """Sanity of the test builder itself: pygltflib's own loader sees the same rig."""
    g = pygltflib.GLTF2().load(str(rig_path))
    assert [n.name for n in g.nodes] == ["root", "tip", "Body", "Armature"]
    assert [a.name for a in g.animations] == ["Cubic", "Linear", "Step"]


def _leaves(obj, path=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k != "uri":
                yield from _leaves(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, (*path, i))
    else:
        yield path


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_fuzzed_json_raises_only_format_error(tmp_path):
    """Random type and value corruptions of the tiny rig's JSON: the reader either reads
    it or raises FormatError naming the file, never another exception."""
    good = two_bone().save(tmp_path / "good.gltf", "datauri")
    base = json.loads(good.read_text())
    leaves = list(_leaves(base))
    rng = np.random.default_rng(0)
    junk = [None, -1, 7, 10**9, "x", [], {}, 1.5, True, [1, 2], -0.0, 1e308]
    outcomes = {"read": 0, "FormatError": 0}
    for trial in range(150):
        doc = json.loads(json.dumps(base))
        for _ in range(int(rng.integers(1, 4))):
            path = leaves[int(rng.integers(len(leaves)))]
            target = doc
            for key in path[:-1]:
                target = target[key]
            target[path[-1]] = junk[int(rng.integers(len(junk)))]
        p = tmp_path / f"fuzz{trial}.gltf"
        p.write_text(json.dumps(doc))
        try:
            read_gltf(p, fps=10.0)
            outcomes["read"] += 1
        except FormatError as e:
            assert e.path == str(p)
            outcomes["FormatError"] += 1
    assert outcomes["FormatError"] > 50  # most corruptions are caught, none escape
