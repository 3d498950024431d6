"""glTF 2.0 / GLB skinned assets → :class:`act_phys.asset.SkinnedAsset`.

What is read
------------
- The skin used by the first skinned mesh node (in scene order); every mesh node that
  uses that same skin contributes its triangle primitives to one rest mesh.
- The skeleton is the skin's joints, root first. A joint's parent is its nearest joint
  ancestor in the node tree. When the skin's joints form a forest, their lowest common
  non-joint ancestor node (or, if they share none, a synthetic ``"__root__"`` at the
  world origin) becomes the root joint; no vertex is weighted to it.
- The rest pose of the :class:`~act_phys.skeleton.Skeleton` is the **bind pose** given
  by the skin's inverse bind matrices (IBMs), not the nodes' own TRS: that is the pose in
  which the mesh was bound, so linear-blend skinning at the skeleton's rest pose
  reproduces the rest mesh. (In the bundled Mesh2Motion assets both agree to float32
  round-off, < 3e-6 m and < 4e-7 rad; :func:`node_rest_vs_bind` measures any file.)
- Transforms of non-joint ancestors (armature node, scene root, a 0.01 scale, a Y-up
  fix) are part of the joints' world transforms, so they are baked into the root's
  offset and rest rotation and, for scale, into every offset; animated ancestors are
  applied to the root per frame.
- The transform of the skinned mesh node itself is ignored, as the glTF spec requires:
  the vertices are in the bind space the IBMs map from.

Frames and units
----------------
glTF is +Y up, metres. A world point ``p`` maps to act-phys's Z-up world as
``p' = s · C · p`` with ``C = units.Y_UP_TO_Z_UP`` and ``s`` the user's ``scale``
(default 1; glTF units are never guessed). The whole world is rotated: a joint's world
rotation becomes ``C · R`` and its position ``s · C · t``, so joints' local frames and
the children's local rotations are the file's, and only the root's rest rotation and
per-frame rotation/position carry ``C``. The mesh and the inverse bind matrices are
converted consistently (``IBM' = diag(s, 1) · IBM · diag(s·C, 1)⁻¹``; the asset stores
the inverse of the skeleton's rigid rest transforms, which is that up to the scale
round-off below). ``up="Z"`` skips the axis change for files exported Z-up.

Scale
-----
act-phys bones are rigid. Node scale is honoured through the world matrices: joint
origins are exact (uniform scale, including an armature's 0.01, ends up in the offsets
and per-frame translations) and each joint's world rotation is the polar-decomposition
rotation of its world matrix. Node scales whose components differ by more than
:data:`SCALE_TOL` relative (non-uniform scale), or that are not positive (mirroring),
raise :class:`FormatError` naming the node. Smaller anisotropy is treated as exporter
round-off (Blender writes scales such as ``(1, 1, 1.000026)``): rigid skinning then
departs from the file's own (scaled) skinning by the change of a joint's stretch since
the bind pose times the vertex's distance to it — at most 1.8e-5 of the skeleton's
scale over every clip of the bundled assets, whose joint origins stay exact. A joint whose
*animated* scale departs from its bind scale (squash and stretch) keeps exact joint
origins, but the mesh bound to it is moved rigidly (not scaled); a warning says so.

Skin weights
------------
All ``JOINTS_n``/``WEIGHTS_n`` sets are read (normalised integer encodings decoded as
the spec says), joint indices mapped to skeleton indices, and rows renormalised to sum
to 1. A vertex whose weights sum to zero is bound rigidly (weight 1) to the skinned mesh
node's nearest joint ancestor, or to the root joint when it has none.

Animations
----------
Each animation becomes a :class:`~act_phys.motion.Motion` named after it (unnamed ones
``animation_<i>``), sampled at ``fps`` from its first to its last key time, re-based to
start at 0. LINEAR (slerp for rotations), STEP and CUBICSPLINE (Hermite with the stored
in/out tangents, quaternions renormalised) samplers are supported; outside a sampler's
key range its first/last value holds. Nodes without a channel keep their node TRS.
Morph-target ``weights`` channels are ignored. A clip whose translation channels below
the root joint leave their nodes' rest values (by more than :data:`TRANSLATION_TOL` ×
the skeleton's scale), or whose scale channels leave theirs, carries
``Motion.translations``: the exact per-frame local translations of every joint, from the
node chain. Otherwise it is ``None`` and the skeleton's bind-pose offsets apply.
Translation and rotation channels on the root joint and on its non-joint ancestors (an
animated armature node) move the root. (Every clip of the bundled assets carries
translations: their hips translate under a static ``root`` joint, and their scale
channels hold exporter noise.)
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses
import json
import os
import struct
import urllib.parse
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
import trimesh
from numpy.typing import DTypeLike, NDArray

from act_phys.asset import SkinnedAsset
from act_phys.errors import FormatError, InputError, MotionError, SkeletonError
from act_phys.motion import Motion
from act_phys.rotations import (
    matrix_to_quat,
    quat_normalize,
    quat_slerp,
    quat_to_matrix,
    xyzw_to_quat,
)
from act_phys.skeleton import Skeleton, SourceInfo
from act_phys.units import Y_UP_TO_Z_UP, unit_name

__all__ = [
    "SCALE_TOL",
    "TRANSLATION_TOL",
    "list_clips",
    "node_rest_vs_bind",
    "read_gltf",
    "sample_sampler",
]

#: Relative anisotropy of a node scale (max/min − 1) below which it counts as uniform.
SCALE_TOL = 1e-3
#: Deviation of a translation channel from its node's rest translation, relative to
#: the skeleton's scale, above which a clip carries per-frame ``translations``.
TRANSLATION_TOL = 1e-9

_COMPONENT: dict[int, type[np.generic]] = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_NORMALIZE_DIVISOR = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_NUM_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_SUPPORTED_EXTENSIONS = {
    "KHR_materials_unlit",
    "KHR_texture_transform",
    "KHR_materials_emissive_strength",
    "KHR_materials_specular",
    "KHR_materials_ior",
    "KHR_materials_transmission",
    "KHR_materials_volume",
    "KHR_materials_clearcoat",
    "KHR_materials_sheen",
    "KHR_texture_basisu",
    "EXT_texture_webp",
}
_GLB_MAGIC = b"glTF"
#: Node id of a root joint added at the world origin (skin joints without a common node).
_SYNTHETIC = -2
#: Refuse clips longer than this many frames (a corrupt key time would exhaust memory).
_MAX_FRAMES = 1_000_000


# ---------------------------------------------------------------------- document


def _build(cls: type, obj: object, where: str) -> object:
    """A pygltflib dataclass from its JSON object, nested members converted too.

    pygltflib's own ``from_json`` (dataclasses-json) spends seconds on a 50-joint rig
    with a dozen clips; constructing its dataclasses directly is ~1000x faster and keeps
    its object model. Keys pygltflib does not know are dropped.
    """
    if not isinstance(obj, dict):
        raise ValueError(f"{where} must be a JSON object, got {type(obj).__name__}")
    if cls is pygltflib.Attributes:
        for key, val in obj.items():
            if not _is_int(val):
                raise ValueError(f"{where}.{key} must be an accessor index, got {val!r}")
        return pygltflib.Attributes(**obj)
    nested = _NESTED.get(cls, {})
    kwargs = {}
    names = _FIELDS.get(cls)
    if names is None:
        names = _FIELDS[cls] = {f.name for f in dataclasses.fields(cls)}
    for key in names:
        if key not in obj:
            continue
        val = obj[key]
        sub = nested.get(key)
        if isinstance(sub, list):
            if not isinstance(val, list):
                raise ValueError(f"{where}.{key} must be a JSON array")
            val = [_build(sub[0], v, f"{where}.{key}[{i}]") for i, v in enumerate(val)]
        elif isinstance(sub, type):
            val = _build(sub, val, f"{where}.{key}")
        elif key in _FIELD_KINDS and not _FIELD_KINDS[key](val):
            raise ValueError(f"{where}.{key} has the wrong type: {val!r}")
        kwargs[key] = val
    return cls(**kwargs)


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _list_of(check: Callable[[object], bool]) -> Callable[[object], bool]:
    return lambda v: isinstance(v, list) and all(check(x) for x in v)


#: JSON types of the glTF properties the reader uses (the spec's schema, by name; a
#: name that is an object somewhere is converted through _NESTED first).
_FIELD_KINDS = {
    **dict.fromkeys(
        (
            "buffer",
            "bufferView",
            "byteLength",
            "byteOffset",
            "byteStride",
            "componentType",
            "count",
            "indices",
            "input",
            "inverseBindMatrices",
            "material",
            "mesh",
            "mode",
            "node",
            "output",
            "sampler",
            "scene",
            "skeleton",
            "skin",
            "target",
            "camera",
        ),
        _is_int,
    ),
    **dict.fromkeys(("children", "joints", "nodes"), _list_of(_is_int)),
    **dict.fromkeys(
        ("translation", "rotation", "scale", "matrix", "min", "max", "weights"), _list_of(_is_num)
    ),
    **dict.fromkeys(
        ("name", "type", "path", "interpolation", "uri", "version", "generator"),
        lambda v: isinstance(v, str),
    ),
    **dict.fromkeys(
        ("extensionsUsed", "extensionsRequired"), _list_of(lambda v: isinstance(v, str))
    ),
    "normalized": lambda v: isinstance(v, bool),
}


_FIELDS: dict[type, set[str]] = {}
_NESTED: dict[type, dict[str, type | list[type]]] = {
    pygltflib.GLTF2: {
        "asset": pygltflib.Asset,
        "accessors": [pygltflib.Accessor],
        "animations": [pygltflib.Animation],
        "bufferViews": [pygltflib.BufferView],
        "buffers": [pygltflib.Buffer],
        "meshes": [pygltflib.Mesh],
        "nodes": [pygltflib.Node],
        "scenes": [pygltflib.Scene],
        "skins": [pygltflib.Skin],
        # Materials, textures, cameras...: not needed for a skinned asset, left as JSON.
    },
    pygltflib.Accessor: {"sparse": pygltflib.Sparse},
    pygltflib.Sparse: {
        "indices": pygltflib.AccessorSparseIndices,
        "values": pygltflib.AccessorSparseValues,
    },
    pygltflib.Mesh: {"primitives": [pygltflib.Primitive]},
    pygltflib.Primitive: {"attributes": pygltflib.Attributes, "targets": [pygltflib.Attributes]},
    pygltflib.Animation: {
        "channels": [pygltflib.AnimationChannel],
        "samplers": [pygltflib.AnimationSampler],
    },
    pygltflib.AnimationChannel: {"target": pygltflib.AnimationChannelTarget},
}


def _split_glb(data: bytes) -> tuple[bytes, bytes | None]:
    """JSON and BIN chunks of a GLB container (spec section 4.4)."""
    if len(data) < 20:
        raise ValueError("GLB shorter than its headers")
    version, length = struct.unpack_from("<II", data, 4)
    if version != 2:
        raise ValueError(f"GLB container version {version} (need 2)")
    if length > len(data):
        raise ValueError(f"GLB header says {length} bytes, file has {len(data)}")
    json_chunk: bytes | None = None
    bin_chunk: bytes | None = None
    pos = 12
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<I4s", data, pos)
        pos += 8
        if pos + size > length:
            raise ValueError(f"GLB chunk {kind!r} runs past the end of the file")
        chunk = data[pos : pos + size]
        if kind == b"JSON" and json_chunk is None:
            json_chunk = chunk
        elif kind == b"BIN\x00" and bin_chunk is None:
            bin_chunk = chunk
        pos += size
    if json_chunk is None:
        raise ValueError("GLB has no JSON chunk")
    return json_chunk, bin_chunk


def _load_json(path: Path) -> tuple[dict, bytes | None]:
    """The JSON object and GLB binary chunk of a GLB or .gltf file (sniffed by content)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise FormatError(f"cannot read file: {e.strerror or e}", path=path) from None
    try:
        if data[:4] == _GLB_MAGIC:
            text, blob = _split_glb(data)
        else:
            text, blob = data, None
        obj = json.loads(text.decode("utf-8-sig"))
        if not isinstance(obj, dict) or not isinstance(obj.get("asset"), dict):
            raise ValueError("JSON without the required 'asset' object")
    except (ValueError, TypeError, UnicodeDecodeError, struct.error) as e:
        raise FormatError(
            f"not a readable glTF 2.0 file (neither GLB nor glTF JSON): {e}", path=path
        ) from None
    version = obj["asset"].get("version")
    if not isinstance(version, str) or not version.startswith("2"):
        raise FormatError(f"glTF version {version!r} is not supported (need 2.x)", path=path)
    required = obj.get("extensionsRequired") or []
    if not isinstance(required, list):
        raise FormatError("invalid glTF: extensionsRequired must be a list", path=path)
    unsupported = sorted({str(e) for e in required} - _SUPPORTED_EXTENSIONS)
    if unsupported:
        raise FormatError(
            f"file requires glTF extensions act-phys cannot decode: {unsupported}", path=path
        )
    return obj, blob


def _load_document(path: Path) -> pygltflib.GLTF2:
    """Parse a GLB or .gltf file into pygltflib's object model."""
    obj, blob = _load_json(path)
    try:
        doc = _build(pygltflib.GLTF2, obj, "glTF")
    except (ValueError, TypeError) as e:
        raise FormatError(f"invalid glTF: {e}", path=path) from None
    assert isinstance(doc, pygltflib.GLTF2)
    if blob is not None:
        doc.set_binary_blob(blob)
    return doc


def _animation_names(animations: Sequence[object]) -> list[str]:
    """Unique clip names in file order (``animation_<i>`` for unnamed ones); takes
    pygltflib Animations or their JSON objects."""
    out: list[str] = []
    for i, a in enumerate(animations):
        raw = a.get("name") if isinstance(a, dict) else getattr(a, "name", None)
        name = (raw.strip() if isinstance(raw, str) else "") or f"animation_{i}"
        base, k = name, 1
        while name in out:
            k += 1
            name = f"{base}_{k}"
        out.append(name)
    return out


def list_clips(path: str | os.PathLike[str]) -> list[str]:
    """Animation names in ``path`` (file order), from its JSON alone (milliseconds)."""
    p = Path(path)
    obj, _ = _load_json(p)
    animations = obj.get("animations") or []
    if not isinstance(animations, list):
        raise FormatError("invalid glTF: animations must be a list", path=p)
    return _animation_names(animations)


class _Reader:
    """Buffer and accessor access with bounds checks; every failure is a FormatError."""

    def __init__(self, doc: pygltflib.GLTF2, path: Path) -> None:
        self.doc = doc
        self.path = path
        self._buffers: dict[int, bytes] = {}
        self._cache: dict[tuple[int, bool], NDArray] = {}

    def fail(self, message: str) -> FormatError:
        return FormatError(message, path=self.path)

    def buffer(self, i: int) -> bytes:
        if i in self._buffers:
            return self._buffers[i]
        bufs = self.doc.buffers or []
        if not 0 <= i < len(bufs):
            raise self.fail(f"buffer {i} does not exist ({len(bufs)} buffers)")
        b = bufs[i]
        uri = b.uri
        if uri is None:
            blob = self.doc.binary_blob()
            if blob is None or i != 0:
                raise self.fail(f"buffer {i} has no uri and there is no GLB binary chunk")
            data = bytes(blob)
        elif uri.startswith("data:"):
            head, sep, payload = uri.partition(",")
            if not sep or ";base64" not in head:
                raise self.fail(f"buffer {i}: data URI is not base64-encoded")
            try:
                data = base64.b64decode(payload, validate=False)
            except (ValueError, TypeError) as e:
                raise self.fail(f"buffer {i}: bad base64 data URI ({e})") from None
        else:
            file = self.path.parent / urllib.parse.unquote(uri)
            try:
                data = file.read_bytes()
            except OSError:
                raise self.fail(f"buffer {i}: external file {uri!r} not found beside it") from None
        if b.byteLength is not None and len(data) < b.byteLength:
            raise self.fail(f"buffer {i} holds {len(data)} bytes, byteLength says {b.byteLength}")
        self._buffers[i] = data
        return data

    def _view_bytes(self, v: int, what: str) -> tuple[bytes, int, int, int | None]:
        views = self.doc.bufferViews or []
        if not 0 <= v < len(views):
            raise self.fail(f"{what}: bufferView {v} does not exist ({len(views)} views)")
        bv = views[v]
        data = self.buffer(bv.buffer)
        start = bv.byteOffset or 0
        if bv.byteLength is None or start < 0 or bv.byteLength < 0:
            raise self.fail(f"{what}: bufferView {v} has a bad byteOffset/byteLength")
        if start + bv.byteLength > len(data):
            raise self.fail(f"{what}: bufferView {v} runs past the end of buffer {bv.buffer}")
        return data, start, bv.byteLength, bv.byteStride

    def _read_dense(
        self, view: int, offset: int, count: int, dtype: DTypeLike, n: int, what: str
    ) -> NDArray:
        data, start, length, stride = self._view_bytes(view, what)
        item = np.dtype(dtype).itemsize * n
        stride = stride or item
        if stride < item:
            raise self.fail(f"{what}: byteStride {stride} is smaller than an element ({item})")
        if count == 0:
            return np.zeros((0, n), dtype=dtype)
        need = offset + stride * (count - 1) + item
        if offset < 0 or need > length:
            raise self.fail(
                f"{what}: {count} elements of {item} bytes (stride {stride}) at offset "
                f"{offset} need {need} bytes, bufferView {view} has {length}"
            )
        raw = np.frombuffer(data, dtype=np.uint8, count=need, offset=start + offset)
        rows = np.lib.stride_tricks.as_strided(raw, (count, item), (stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, n)

    def accessor(self, i: int | None, what: str, *, as_float: bool = True) -> NDArray:
        """Accessor ``i`` as (count, components); floats decoded (normalised ints too)."""
        if i is None:
            raise self.fail(f"{what}: accessor missing")
        key = (int(i), as_float)
        if key in self._cache:
            return self._cache[key]
        accs = self.doc.accessors or []
        if not 0 <= i < len(accs):
            raise self.fail(f"{what}: accessor {i} does not exist ({len(accs)} accessors)")
        a = accs[i]
        what = f"{what} (accessor {i})"
        dtype = _COMPONENT.get(a.componentType)
        n = _NUM_COMPONENTS.get(a.type)
        if dtype is None or n is None or a.count is None or a.count < 0:
            raise self.fail(
                f"{what}: unknown componentType {a.componentType} / type {a.type!r} / count"
            )
        if a.type in ("MAT2", "MAT3") and np.dtype(dtype).itemsize < 4:
            # Those layouts pad every column to 4 bytes; no skinning data uses them.
            raise self.fail(f"{what}: {a.type} with {np.dtype(dtype).name} is not supported")
        if a.bufferView is None:
            arr = np.zeros((a.count, n), dtype=dtype)  # spec: all zeros, maybe sparse
        else:
            arr = self._read_dense(a.bufferView, a.byteOffset or 0, a.count, dtype, n, what)
        sparse = a.sparse
        if sparse is not None and sparse.count:
            arr = np.array(arr, copy=True)
            si = sparse.indices
            idt = _COMPONENT.get(si.componentType)
            if idt is None or idt in (np.int8, np.int16, np.float32):
                raise self.fail(f"{what}: bad sparse index type {si.componentType}")
            idx = self._read_dense(
                si.bufferView, si.byteOffset or 0, sparse.count, idt, 1, what + " sparse indices"
            ).ravel()
            vals = self._read_dense(
                sparse.values.bufferView,
                sparse.values.byteOffset or 0,
                sparse.count,
                dtype,
                n,
                what + " sparse values",
            )
            if np.any(idx >= a.count):
                raise self.fail(f"{what}: sparse index out of range 0..{a.count - 1}")
            arr[idx.astype(np.int64)] = vals
        if as_float:
            if a.normalized and a.componentType in _NORMALIZE_DIVISOR:
                out = arr.astype(np.float64) / _NORMALIZE_DIVISOR[a.componentType]
                if a.componentType in (5120, 5122):
                    out = np.maximum(out, -1.0)  # spec: signed normalised clamp at -1
            else:
                out = arr.astype(np.float64)
            if not np.all(np.isfinite(out)):
                bad = int(np.argmax(~np.all(np.isfinite(out), axis=1)))
                raise self.fail(f"{what}: element {bad} is not finite")
        else:
            if np.dtype(dtype).kind == "f":
                raise self.fail(f"{what}: expected integer components, got float")
            out = arr.astype(np.int64)
        out.setflags(write=False)
        self._cache[key] = out
        return out


# ---------------------------------------------------------------------- node tree


def _node_name(doc: pygltflib.GLTF2, i: int) -> str:
    n = doc.nodes[i].name
    return n.strip() if isinstance(n, str) and n.strip() else f"node_{i}"


def _parents(doc: pygltflib.GLTF2, path: Path) -> list[int]:
    nodes = doc.nodes or []
    parent = [-1] * len(nodes)
    for i, n in enumerate(nodes):
        for c in n.children or []:
            if not 0 <= c < len(nodes):
                raise FormatError(
                    f"node {i} ({_node_name(doc, i)!r}): child {c} missing", path=path
                )
            if parent[c] != -1:
                raise FormatError(
                    f"node {c} ({_node_name(doc, c)!r}) has two parents ({parent[c]} and {i})",
                    path=path,
                )
            parent[c] = i
    for i in range(len(nodes)):
        seen = set()
        k = i
        while k != -1:
            if k in seen:
                raise FormatError(f"node {_node_name(doc, k)!r} lies on a cycle", path=path)
            seen.add(k)
            k = parent[k]
    return parent


def _chain(parent: list[int], i: int) -> list[int]:
    """``i`` and its ancestors, root last."""
    out = []
    while i != -1:
        out.append(i)
        i = parent[i]
    return out


@dataclass(frozen=True)
class _NodeRest:
    """A node's rest local transform: TRS (xyzw quaternion as stored) or a matrix."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]  # wxyz
    s: NDArray[np.float64]
    matrix: NDArray[np.float64] | None


def _node_rest(doc: pygltflib.GLTF2, i: int, path: Path) -> _NodeRest:
    n = doc.nodes[i]
    name = _node_name(doc, i)
    identity = np.eye(4).T.ravel().tolist()
    if n.matrix is not None and list(n.matrix) != identity:
        m = np.asarray(n.matrix, dtype=np.float64)
        if m.shape != (16,) or not np.all(np.isfinite(m)):
            raise FormatError(f"node {name!r}: matrix must be 16 finite numbers", path=path)
        M = m.reshape(4, 4).T  # glTF matrices are column-major
        L = M[:3, :3]
        s = np.linalg.norm(L, axis=0) * (1.0 if np.linalg.det(L) > 0 else -1.0)
        _check_scale(s, name, path, "matrix")
        return _NodeRest(M[:3, 3].copy(), matrix_to_quat(L / s), s, M)
    t = np.asarray(n.translation if n.translation is not None else (0, 0, 0), dtype=np.float64)
    r = np.asarray(n.rotation if n.rotation is not None else (0, 0, 0, 1), dtype=np.float64)
    s = np.asarray(n.scale if n.scale is not None else (1, 1, 1), dtype=np.float64)
    if t.shape != (3,) or r.shape != (4,) or s.shape != (3,):
        raise FormatError(f"node {name!r}: translation/rotation/scale have wrong sizes", path=path)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r)) and np.all(np.isfinite(s))):
        raise FormatError(f"node {name!r}: TRS is not finite", path=path)
    if np.linalg.norm(r) < 1e-8:
        raise FormatError(f"node {name!r}: rotation quaternion has zero norm", path=path)
    _check_scale(s, name, path, "scale")
    return _NodeRest(t, quat_normalize(xyzw_to_quat(r)), s, None)


def _check_scale(s: NDArray[np.float64], name: str, path: Path, what: str) -> None:
    """Reject mirroring, degenerate and non-uniform node scales (see module docstring)."""
    s = np.atleast_2d(s)
    if np.any(s <= 0):
        raise FormatError(
            f"node {name!r}: {what} {s[np.argmax(np.any(s <= 0, axis=1))].tolist()} is not "
            "positive (mirrored or degenerate nodes cannot be a rigid skeleton)",
            path=path,
        )
    aniso = s.max(axis=1) / s.min(axis=1) - 1.0
    if np.any(aniso > SCALE_TOL):
        k = int(np.argmax(aniso))
        raise FormatError(
            f"node {name!r}: non-uniform {what} {s[k].tolist()} (anisotropy {aniso[k]:.3g} > "
            f"{SCALE_TOL:g}); act-phys bones are rigid — apply the scale in the exporter",
            path=path,
        )


def _trs_matrices(
    t: NDArray[np.float64], q: NDArray[np.float64], s: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(T, 4, 4) ``T · R · S`` from (T,3), (T,4) wxyz, (T,3)."""
    M = np.zeros((len(t), 4, 4))
    M[:, :3, :3] = quat_to_matrix(q) * s[:, None, :]
    M[:, :3, 3] = t
    M[:, 3, 3] = 1.0
    return M


# ---------------------------------------------------------------------- sampling


def sample_sampler(
    times: NDArray[np.float64],
    values: NDArray[np.float64],
    interpolation: str,
    t: NDArray[np.float64],
    *,
    rotation: bool = False,
) -> NDArray[np.float64]:
    """Evaluate one glTF animation sampler at times ``t``.

    Parameters
    ----------
    times : (K,) strictly increasing key times, s.
    values : (K, n) key values, or (3K, n) ``[in-tangent, value, out-tangent]`` triplets
        for CUBICSPLINE. Rotations must already be wxyz.
    interpolation : ``"LINEAR"``, ``"STEP"`` or ``"CUBICSPLINE"``.
    t : (T,) query times, s; clamped to the key range. STEP snaps a time within 1e-6 s
        (relative beyond 1 s) of a key onto that key, against float32 round-off.
    rotation : slerp (LINEAR) and renormalise (all modes) unit quaternions.

    Returns
    -------
    (T, n) values at ``t``.
    """
    times = np.asarray(times, dtype=np.float64).ravel()
    t = np.asarray(t, dtype=np.float64)
    K = len(times)
    if interpolation == "CUBICSPLINE":
        a, v, b = values[0::3], values[1::3], values[2::3]
    else:
        v = values
    if K == 1:
        out = np.broadcast_to(v[0], (len(t), v.shape[1])).copy()
        return quat_normalize(out) if rotation else out
    tc = np.clip(t, times[0], times[-1])
    if interpolation == "STEP":
        # Key times are float32: a frame meant to land on a key may fall a hair short
        # of it, so snap within 1e-6 s (relative beyond 1 s; float32 is good to 6e-8).
        snap = 1e-6 * np.maximum(1.0, np.abs(tc))
        k = np.clip(np.searchsorted(times, tc + snap, side="right") - 1, 0, K - 1)
        out = v[k]
        return quat_normalize(out) if rotation else out.copy()
    k = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, K - 2)
    td = times[k + 1] - times[k]
    u = (tc - times[k]) / td
    if interpolation == "LINEAR":
        if rotation:
            return quat_slerp(v[k], v[k + 1], u)
        return v[k] * (1.0 - u)[:, None] + v[k + 1] * u[:, None]
    if interpolation == "CUBICSPLINE":
        u2, u3 = u * u, u * u * u
        h00 = 2 * u3 - 3 * u2 + 1
        h10 = (u3 - 2 * u2 + u) * td
        h01 = -2 * u3 + 3 * u2
        h11 = (u3 - u2) * td
        out = (
            h00[:, None] * v[k]
            + h10[:, None] * b[k]
            + h01[:, None] * v[k + 1]
            + h11[:, None] * a[k + 1]
        )
        return quat_normalize(out) if rotation else out
    raise ValueError(f"unknown interpolation {interpolation!r}")


@dataclass(frozen=True)
class _Channel:
    node: int
    path: str  # translation | rotation | scale
    times: NDArray[np.float64]
    values: NDArray[np.float64]
    interpolation: str


def _read_animation(
    reader: _Reader, a: pygltflib.Animation, name: str, needed: set[int]
) -> list[_Channel]:
    """The channels of animation ``a`` that move nodes in ``needed``, validated."""
    out: list[_Channel] = []
    samplers = a.samplers or []
    nodes = reader.doc.nodes or []
    for ci, c in enumerate(a.channels or []):
        where = f"animation {name!r} channel {ci}"
        tgt = c.target
        if tgt is None or tgt.path not in ("translation", "rotation", "scale", "weights"):
            if tgt is not None and tgt.path == "pointer":
                continue  # KHR_animation_pointer targets (materials, cameras): not ours
            raise reader.fail(f"{where}: unknown target path {getattr(tgt, 'path', None)!r}")
        if tgt.node is None:
            continue  # allowed by the spec when an extension defines the target
        if not 0 <= tgt.node < len(nodes):
            raise reader.fail(f"{where}: target node {tgt.node} does not exist")
        if tgt.path == "weights" or tgt.node not in needed:
            continue
        if c.sampler is None or not 0 <= c.sampler < len(samplers):
            raise reader.fail(f"{where}: sampler {c.sampler} does not exist")
        s = samplers[c.sampler]
        interp = s.interpolation or "LINEAR"
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise reader.fail(f"{where}: unknown interpolation {interp!r}")
        times = reader.accessor(s.input, f"{where} input times").ravel()
        if len(times) == 0:
            raise reader.fail(f"{where}: sampler has no key times")
        if np.any(np.diff(times) <= 0):
            k = int(np.argmax(np.diff(times) <= 0)) + 1
            raise reader.fail(f"{where}: key times not strictly increasing at key {k}")
        vals = reader.accessor(s.output, f"{where} output values")
        width = 4 if tgt.path == "rotation" else 3
        per_key = 3 if interp == "CUBICSPLINE" else 1
        if vals.shape != (per_key * len(times), width):
            raise reader.fail(
                f"{where}: {tgt.path} output has shape {vals.shape}, expected "
                f"({per_key * len(times)}, {width}) for {len(times)} {interp} keys"
            )
        if tgt.path == "rotation":
            vals = xyzw_to_quat(vals)
            if interp != "CUBICSPLINE" and np.any(np.linalg.norm(vals, axis=1) < 1e-8):
                raise reader.fail(f"{where}: a rotation key has zero norm")
        if tgt.path == "scale":
            key_vals = vals[1::3] if interp == "CUBICSPLINE" else vals
            _check_scale(key_vals, _node_name(reader.doc, tgt.node), reader.path, "animated scale")
        out.append(_Channel(tgt.node, tgt.path, times, np.asarray(vals), interp))
    return out


# ---------------------------------------------------------------------- conversion


def _polar(L: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation factor ``R`` of the polar decomposition ``L = R·P`` of (..., 3, 3)
    matrices with positive determinant, by the scaled Newton iteration
    ``X ← (γX + X⁻ᵀ/γ) / 2``, ``γ = det(X)^(-1/3)``. The matrices here are rotations
    times a nearly uniform scale, so it converges in two or three steps; ``X⁻ᵀ`` comes
    from cofactors, ~10x faster than batched LAPACK SVD on thousands of 3x3 matrices."""
    X = np.array(L, dtype=np.float64, copy=True)
    for _ in range(30):
        c0 = np.cross(X[..., :, 1], X[..., :, 2])
        c1 = np.cross(X[..., :, 2], X[..., :, 0])
        c2 = np.cross(X[..., :, 0], X[..., :, 1])
        det = np.einsum("...i,...i->...", X[..., :, 0], c0)[..., None, None]
        gamma = np.cbrt(np.abs(det))
        inv_t = np.stack((c0, c1, c2), axis=-1) / det
        nxt = 0.5 * (X / gamma + gamma * inv_t)
        done = np.abs(nxt - X).max(initial=0.0) < 1e-15
        X = nxt
        if done:
            break
    return X


def _rigid(M: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Nearest rotation (polar decomposition) and translation of (..., 4, 4) transforms."""
    return _polar(M[..., :3, :3]), M[..., :3, 3].copy()


def _stretch(L: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3, 3) symmetric stretch ``P = Rᵀ·L`` of the polar decomposition."""
    return np.swapaxes(_polar(L), -1, -2) @ L


def _to_world(M: NDArray[np.float64], C: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """A joint's glTF world transform (local glTF units → glTF world) as act-phys's
    (local metres → Z-up world, metres): ``diag(s·C, 1) · M · diag(1/s, 1)``.

    The whole world is rotated by ``C``; joints' local frames are untouched, so only the
    root's rotation changes (``C · R``) and children keep the file's local rotations.
    """
    out = np.empty_like(M)
    out[..., :3, :3] = C @ M[..., :3, :3]
    out[..., :3, 3] = s * (M[..., :3, 3] @ C.T)
    out[..., 3, :] = M[..., 3, :]
    return out


def _continuous(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Flip quaternion signs along axis 0 so consecutive frames lie in one hemisphere."""
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    out = q.copy()
    out[1:] *= flips[..., None]
    return out


@dataclass
class _Rig:
    """The joint tree as glTF nodes: ``nodes[j]`` is the node of joint ``j``
    (:data:`_SYNTHETIC` for an added world-origin root), ``order`` the nodes the joints'
    transforms depend on, parents first."""

    nodes: list[int]
    parents: list[int]
    names: list[str]
    order: list[int]
    node_parent: list[int]


def _build_rig(doc: pygltflib.GLTF2, skin_joints: list[int], parent: list[int], path: Path) -> _Rig:
    jset = set(skin_joints)
    jpar: list[int] = []  # parent node (a joint) of each skin joint, or -1
    for j in skin_joints:
        p = parent[j]
        while p != -1 and p not in jset:
            p = parent[p]
        jpar.append(p)
    roots = [skin_joints[k] for k, p in enumerate(jpar) if p == -1]
    nodes = list(skin_joints)
    if len(roots) > 1:
        chains = [_chain(parent, r)[1:] for r in roots]  # strict ancestors, nearest first
        common = [n for n in chains[0] if all(n in c for c in chains[1:])]
        extra_root = common[0] if common else _SYNTHETIC
        nodes.append(extra_root)
        jpar = [extra_root if p == -1 else p for p in jpar] + [-1]
    names = []
    used: set[str] = set()
    for n in nodes:
        name = "__root__" if n == _SYNTHETIC else _node_name(doc, n)
        base, k = name, 1
        while name in used:
            k += 1
            name = f"{base}_{k}"
        used.add(name)
        names.append(name)
    index = {n: i for i, n in enumerate(nodes)}
    par_idx = [-1 if p == -1 else index[p] for p in jpar]
    needed: set[int] = set()
    for n in nodes:
        if n != _SYNTHETIC:
            needed.update(_chain(parent, n))
    # Parents-first order of the needed nodes (depth from the scene root).
    order = sorted(needed, key=lambda n: (len(_chain(parent, n)), n))
    return _Rig(nodes, par_idx, names, order, parent)


def _world_matrices(
    rig: _Rig,
    rest: dict[int, _NodeRest],
    frames: int,
    channels: dict[tuple[int, str], NDArray[np.float64]],
) -> dict[int, NDArray[np.float64]]:
    """(T, 4, 4) glTF world transform of every needed node, from its TRS (animated where a
    channel gives values) composed down the node tree."""
    world: dict[int, NDArray[np.float64]] = {}
    for n in rig.order:
        r = rest[n]
        animated = any((n, p) in channels for p in ("translation", "rotation", "scale"))
        if r.matrix is not None and not animated:
            local = np.broadcast_to(r.matrix, (frames, 4, 4))
        else:
            t = channels.get((n, "translation"), np.broadcast_to(r.t, (frames, 3)))
            q = channels.get((n, "rotation"), np.broadcast_to(r.q, (frames, 4)))
            s = channels.get((n, "scale"), np.broadcast_to(r.s, (frames, 3)))
            local = _trs_matrices(t, q, s)
        p = rig.node_parent[n]
        world[n] = local if p == -1 else world[p] @ local
    return world


def _joint_world(
    rig: _Rig, world: dict[int, NDArray[np.float64]], frames: int
) -> NDArray[np.float64]:
    """(T, J, 4, 4) glTF world transforms of the joints (identity for a synthetic root)."""
    out = np.broadcast_to(np.eye(4), (frames, len(rig.nodes), 4, 4)).copy()
    for j, n in enumerate(rig.nodes):
        if n != _SYNTHETIC:
            out[:, j] = world[n]
    return out


def _local_from_world(
    R: NDArray[np.float64], p: NDArray[np.float64], parents: Sequence[int]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local rotations (T, J, 3, 3) and translations (T, J, 3) from world poses."""
    Rl = np.empty_like(R)
    tl = np.empty_like(p)
    Rl[:, 0] = R[:, 0]
    tl[:, 0] = p[:, 0]
    par = np.asarray(parents[1:], dtype=np.int64)
    Rp = R[:, par]
    Rl[:, 1:] = np.swapaxes(Rp, -1, -2) @ R[:, 1:]
    tl[:, 1:] = np.einsum("tjba,tjb->tja", Rp, p[:, 1:] - p[:, par])
    return Rl, tl


def node_rest_vs_bind(path: str | os.PathLike[str]) -> dict[str, float | str]:
    """How far the nodes' rest TRS lies from the skin's bind pose (its IBMs).

    Returns a dict with ``position_m`` (largest joint-origin distance, glTF metres),
    ``rotation_rad`` (largest joint-frame angle), ``stretch`` (largest entry of the
    polar stretch of ``world · IBM`` minus the identity: how far the node rest pose is
    from reproducing the bind pose rigidly) and ``joint`` (the worst joint by position).
    """
    p = Path(path)
    with _malformed_as_format_error(p):
        return _node_rest_vs_bind(p)


def _node_rest_vs_bind(p: Path) -> dict[str, float | str]:
    doc = _load_document(p)
    reader = _Reader(doc, p)
    _, skin_index = _pick_mesh_nodes(doc, p)
    skin = doc.skins[skin_index]
    parent = _parents(doc, p)
    rig = _build_rig(doc, list(skin.joints), parent, p)
    rest = {n: _node_rest(doc, n, p) for n in rig.order}
    G = _joint_world(rig, _world_matrices(rig, rest, 1, {}), 1)[0][: len(skin.joints)]
    ibm = _read_ibms(reader, skin, len(skin.joints))
    B = np.asarray(np.linalg.inv(ibm), dtype=np.float64)
    Rg, pg = _rigid(G)
    Rb, pb = _rigid(B)
    dpos = np.linalg.norm(pg - pb, axis=1)
    cosang = (np.trace(np.swapaxes(Rg, 1, 2) @ Rb, axis1=1, axis2=2) - 1.0) / 2.0
    ang = np.arccos(np.clip(cosang, -1.0, 1.0))
    k = int(np.argmax(dpos))
    return {
        "position_m": float(dpos.max()),
        "rotation_rad": float(ang.max()),
        "stretch": float(np.abs(_stretch((G @ ibm)[:, :3, :3]) - np.eye(3)).max()),
        "joint": rig.names[k],
    }


# ---------------------------------------------------------------------- mesh & skin


def _pick_mesh_nodes(doc: pygltflib.GLTF2, path: Path) -> tuple[list[int], int]:
    """Mesh nodes of the first skin that a mesh node uses, in scene order, and that skin."""
    nodes = doc.nodes or []
    if not doc.skins:
        raise FormatError("no skin: the file has no skins (a rigged asset needs one)", path=path)
    # Scene order first (default scene, then the others), then any orphan nodes.
    order: list[int] = []
    scenes = list(doc.scenes or [])
    if doc.scene is not None and 0 <= doc.scene < len(scenes):
        scenes.insert(0, scenes.pop(doc.scene))
    seen: set[int] = set()
    stack: list[int] = []
    for sc in scenes:
        stack.extend(reversed([n for n in (sc.nodes or []) if 0 <= n < len(nodes)]))
        while stack:
            n = stack.pop()
            if n in seen:
                continue
            seen.add(n)
            order.append(n)
            stack.extend(reversed([c for c in (nodes[n].children or []) if 0 <= c < len(nodes)]))
    order += [n for n in range(len(nodes)) if n not in seen]
    skinned = [n for n in order if nodes[n].mesh is not None and nodes[n].skin is not None]
    if not skinned:
        if not any(n.mesh is not None for n in nodes):
            raise FormatError("no mesh: no node carries a mesh", path=path)
        raise FormatError("no skinned mesh: no mesh node references a skin", path=path)
    skin = nodes[skinned[0]].skin
    if not 0 <= skin < len(doc.skins):
        raise FormatError(f"node {skinned[0]}: skin {skin} does not exist", path=path)
    return [n for n in skinned if nodes[n].skin == skin], skin


def _read_ibms(reader: _Reader, skin: pygltflib.Skin, J: int) -> NDArray[np.float64]:
    if skin.inverseBindMatrices is None:
        raise reader.fail(
            "skin has no inverseBindMatrices: act-phys needs the bind pose to place the mesh"
        )
    ibm = reader.accessor(skin.inverseBindMatrices, "skin inverseBindMatrices")
    if ibm.shape != (J, 16):
        raise reader.fail(f"skin inverseBindMatrices has shape {ibm.shape}, expected ({J}, 16)")
    out = ibm.reshape(J, 4, 4).transpose(0, 2, 1).copy()  # column-major → row-major
    dets = np.linalg.det(out[:, :3, :3])
    if np.any(np.abs(dets) < 1e-12):
        raise reader.fail(f"inverse bind matrix {int(np.argmax(np.abs(dets) < 1e-12))} is singular")
    return out


@dataclass
class _MeshData:
    vertices: NDArray[np.float64]
    normals: NDArray[np.float64] | None
    faces: NDArray[np.int64]
    joints: NDArray[np.int64]  # skin-joint indices (into skin.joints), -1 unused
    weights: NDArray[np.float64]


def _triangles(mode: int, idx: NDArray[np.int64], where: str, reader: _Reader) -> NDArray:
    if mode == 4:
        if len(idx) % 3:
            raise reader.fail(f"{where}: {len(idx)} indices is not a multiple of 3")
        return idx.reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    k = np.arange(len(idx) - 2)
    if mode == 5:  # strip: flip every other triangle to keep the winding
        a = np.where(k % 2 == 0, idx[k], idx[k + 1])
        b = np.where(k % 2 == 0, idx[k + 1], idx[k])
        return np.stack((a, b, idx[k + 2]), axis=1)
    return np.stack((np.full_like(k, idx[0]), idx[k + 1], idx[k + 2]), axis=1)  # fan


def _read_mesh(reader: _Reader, mesh_nodes: list[int], n_skin_joints: int) -> _MeshData:
    doc = reader.doc
    verts, norms, faces, joints, weights = [], [], [], [], []
    have_normals = True
    base = 0
    for node in mesh_nodes:
        mi = doc.nodes[node].mesh
        if not 0 <= mi < len(doc.meshes or []):
            raise reader.fail(f"node {node}: mesh {mi} does not exist")
        for pi, prim in enumerate(doc.meshes[mi].primitives or []):
            where = f"mesh {mi} primitive {pi}"
            mode = 4 if prim.mode is None else prim.mode
            if mode not in (4, 5, 6):
                continue  # points and lines have no surface
            attrs = prim.attributes
            pos = reader.accessor(getattr(attrs, "POSITION", None), f"{where} POSITION")
            if pos.shape[1] != 3:
                raise reader.fail(f"{where}: POSITION must be VEC3")
            V = len(pos)
            if prim.indices is None:
                idx = np.arange(V, dtype=np.int64)
            else:
                idx = reader.accessor(prim.indices, f"{where} indices", as_float=False).ravel()
            if len(idx) and (idx.min() < 0 or idx.max() >= V):
                raise reader.fail(f"{where}: vertex index {int(idx.max())} >= {V} vertices")
            tri = _triangles(mode, idx, where, reader)
            js, ws = [], []
            present = vars(attrs) if hasattr(attrs, "__dict__") else {}
            sets = sorted(
                int(key[7:])
                for key, val in present.items()
                if key.startswith("JOINTS_") and key[7:].isdigit() and val is not None
            )
            for k in sets:
                wk = present.get(f"WEIGHTS_{k}")
                if wk is None:
                    raise reader.fail(f"{where}: JOINTS_{k} without WEIGHTS_{k}")
                ja = reader.accessor(present[f"JOINTS_{k}"], f"{where} JOINTS_{k}", as_float=False)
                wa = reader.accessor(wk, f"{where} WEIGHTS_{k}")
                if ja.shape != (V, 4) or wa.shape != (V, 4):
                    raise reader.fail(
                        f"{where}: JOINTS_{k}/WEIGHTS_{k} have shapes {ja.shape}/{wa.shape}, "
                        f"expected ({V}, 4)"
                    )
                js.append(ja)
                ws.append(wa)
            if not js:
                raise reader.fail(f"{where}: skinned primitive has no JOINTS_0/WEIGHTS_0")
            J = np.concatenate(js, axis=1)
            W = np.concatenate(ws, axis=1)
            if np.any(W < 0):
                v = int(np.argmax(np.any(W < 0, axis=1)))
                raise reader.fail(f"{where}: vertex {v} has a negative skin weight")
            live = W > 0
            if np.any(live & ((J < 0) | (J >= n_skin_joints))):
                v = int(np.argmax(np.any(live & ((J < 0) | (J >= n_skin_joints)), axis=1)))
                raise reader.fail(
                    f"{where}: vertex {v} uses joint index "
                    f"{int(J[v][live[v]].max())}, the skin has {n_skin_joints} joints"
                )
            J = np.where(live, J, -1)
            nrm = getattr(attrs, "NORMAL", None)
            if nrm is not None and have_normals:
                nv = reader.accessor(nrm, f"{where} NORMAL")
                if nv.shape == (V, 3):
                    norms.append(nv)
                else:
                    have_normals = False
            else:
                have_normals = False
            verts.append(pos)
            faces.append(tri + base)
            joints.append(J)
            weights.append(W)
            base += V
    if not verts:
        raise reader.fail("the skinned mesh has no triangle primitives")
    K = max(j.shape[1] for j in joints)

    def pad(a: NDArray, fill: float) -> NDArray:
        return np.pad(a, ((0, 0), (0, K - a.shape[1])), constant_values=fill)

    return _MeshData(
        vertices=np.concatenate(verts),
        normals=np.concatenate(norms) if have_normals and norms else None,
        faces=np.concatenate(faces).astype(np.int64),
        joints=np.concatenate([pad(j, -1) for j in joints]).astype(np.int64),
        weights=np.concatenate([pad(w, 0.0) for w in weights]),
    )


# ---------------------------------------------------------------------- reader


def read_gltf(
    path: str | os.PathLike[str],
    *,
    scale: float | None = None,
    fps: float = 30.0,
    clips: Sequence[str] | None = None,
    up: str = "Y",
) -> SkinnedAsset:
    """Read a skinned, rigged, animated glTF 2.0 / GLB file.

    Parameters
    ----------
    path : ``.glb``, or ``.gltf`` with external or data-URI buffers.
    scale : metres per file unit (default 1.0: glTF is metres by spec; never guessed).
    fps : sampling rate of the clips, Hz.
    clips : names of the animations to sample (default all; see :func:`list_clips`).
    up : the file's up axis, ``"Y"`` (the glTF convention) or ``"Z"``.

    Returns
    -------
    SkinnedAsset
        Skeleton at the bind pose (Z-up, m), rest mesh (trimesh, world frame), skin
        joints/weights (V, K) with rows summing to 1, inverse bind matrices (J, 4, 4) in
        act-phys's world, and one Motion per clip on the same Skeleton object.

    Raises
    ------
    FormatError
        Not glTF, no skin or skinned mesh, missing or out-of-range accessors and indices,
        non-uniform or mirroring node scales. Bad arguments raise InputError.
    """
    p = Path(path)
    try:
        s = 1.0 if scale is None else float(scale)
        fps = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"scale and fps must be numbers, got {scale!r} and {fps!r}") from None
    if not np.isfinite(s) or s <= 0:
        raise InputError(f"scale must be positive and finite, got {scale}")
    if not np.isfinite(fps) or fps <= 0:
        raise InputError(f"fps must be positive and finite, got {fps}")
    up_axis = str(up).upper()
    if up_axis not in ("Y", "Z"):
        raise InputError(f"up must be 'Y' or 'Z', got {up!r}")
    if clips is not None and (isinstance(clips, str) or not all(isinstance(c, str) for c in clips)):
        raise InputError(f"clips must be a sequence of clip names, got {clips!r}")
    with _malformed_as_format_error(p):
        return _read(p, s, fps, None if clips is None else list(clips), up_axis)


#: What Python raises on JSON of the wrong shape (a string where a number belongs, an
#: index past a list's end) deep inside the reader; reported as a FormatError.
_MALFORMED = (TypeError, ValueError, KeyError, IndexError, AttributeError, OverflowError)


@contextlib.contextmanager
def _malformed_as_format_error(path: Path) -> Iterator[None]:
    try:
        yield
    except (SkeletonError, MotionError) as e:
        # The file's numbers made an invalid skeleton or clip (e.g. overflowing to inf).
        raise FormatError(str(e), path=path) from e
    except _MALFORMED as e:
        raise FormatError(f"malformed glTF ({type(e).__name__}: {e})", path=path) from e


def _read(p: Path, s: float, fps: float, clips: list[str] | None, up_axis: str) -> SkinnedAsset:
    C = Y_UP_TO_Z_UP if up_axis == "Y" else np.eye(3)
    doc = _load_document(p)
    reader = _Reader(doc, p)
    mesh_nodes, skin_index = _pick_mesh_nodes(doc, p)
    skin = doc.skins[skin_index]
    skin_joints = list(skin.joints or [])
    nodes = doc.nodes or []
    if not skin_joints:
        raise reader.fail(f"skin {skin_index} has no joints")
    for j in skin_joints:
        if not 0 <= j < len(nodes):
            raise reader.fail(f"skin {skin_index}: joint node {j} does not exist")
    if len(set(skin_joints)) != len(skin_joints):
        raise reader.fail(f"skin {skin_index} lists a joint node twice")
    parent = _parents(doc, p)
    rig = _build_rig(doc, skin_joints, parent, p)
    rest = {n: _node_rest(doc, n, p) for n in rig.order}
    nJ = len(skin_joints)

    # -------- bind pose → skeleton (the IBMs define it; see the module docstring)
    ibm = _read_ibms(reader, skin, nJ)
    bind = np.empty((len(rig.nodes), 4, 4))
    bind[:nJ] = np.linalg.inv(ibm)
    if len(rig.nodes) > nJ:
        extra = rig.nodes[-1]
        # An added common-ancestor root has no IBM: it binds at its node rest pose.
        bind[nJ] = np.eye(4) if extra == _SYNTHETIC else _world_matrices(rig, rest, 1, {})[extra][0]
    for j in range(len(rig.nodes)):
        L = bind[j, :3, :3]
        if np.linalg.det(L) <= 0:
            raise reader.fail(f"joint {rig.names[j]!r}: bind transform mirrors (det <= 0)")
    Rb, pb = _rigid(_to_world(bind, C, s))
    order = _topological(rig.parents)
    rig = _reorder(rig, order)
    Rb, pb, bind = Rb[order], pb[order], bind[order]
    Rl, tl = _local_from_world(Rb[None], pb[None], rig.parents)
    skeleton = Skeleton(
        names=tuple(rig.names),
        parents=np.asarray(rig.parents, dtype=np.int64),
        offsets=tl[0],
        rest_rotations=matrix_to_quat(Rl[0]),
        source=SourceInfo(
            format="gltf", path=str(p), up=up_axis, scale=s, unit=unit_name(s), scale_guessed=False
        ),
    )
    R_rest, p_rest = skeleton.rest_transforms()
    inverse_bind = np.zeros((skeleton.num_joints, 4, 4))
    inverse_bind[:, :3, :3] = np.swapaxes(R_rest, 1, 2)
    inverse_bind[:, :3, 3] = -np.einsum("jba,jb->ja", R_rest, p_rest)
    inverse_bind[:, 3, 3] = 1.0

    # -------- mesh and weights
    mesh = _read_mesh(reader, mesh_nodes, nJ)
    skin_to_joint = np.empty(nJ, dtype=np.int64)
    new_index = {old: new for new, old in enumerate(order)}
    for k in range(nJ):
        skin_to_joint[k] = new_index[k]
    sj = np.where(mesh.joints >= 0, skin_to_joint[np.maximum(mesh.joints, 0)], -1)
    sw = mesh.weights.copy()
    total = sw.sum(axis=1)
    orphan = total <= 0
    if np.any(orphan):
        fallback = _fallback_joint(rig, mesh_nodes[0], parent)
        sj[orphan] = -1
        sj[orphan, 0] = fallback
        sw[orphan] = 0.0
        sw[orphan, 0] = 1.0
        total = sw.sum(axis=1)
    sw = sw / total[:, None]
    vertices = s * (mesh.vertices @ C.T)
    normals = None if mesh.normals is None else mesh.normals @ C.T
    tm = trimesh.Trimesh(vertices=vertices, faces=mesh.faces, vertex_normals=normals, process=False)

    # -------- clips
    names = _animation_names(doc.animations or [])
    wanted = names if clips is None else list(clips)
    missing = [c for c in wanted if c not in names]
    if missing:
        raise InputError(f"{p}: no clip(s) {missing}; clips: {names}")
    needed = set(rig.order)
    motions: dict[str, Motion] = {}
    for ai, name in enumerate(names):
        if name not in wanted:
            continue
        chans = _read_animation(reader, doc.animations[ai], name, needed)
        motions[name] = _sample_clip(rig, rest, chans, fps, C, s, skeleton, name, bind)
    motions = {n: motions[n] for n in wanted}
    return SkinnedAsset(
        skeleton=skeleton,
        mesh=tm,
        skin_joints=sj,
        skin_weights=sw,
        inverse_bind=inverse_bind,
        clips=motions,
        source_path=str(p),
    )


def _topological(parents: list[int]) -> list[int]:
    """Root-first depth-first order (input order among siblings) of a one-root tree."""
    children: list[list[int]] = [[] for _ in parents]
    roots: list[int] = []
    for j, q in enumerate(parents):
        (roots if q == -1 else children[q]).append(j)
    order: list[int] = []
    stack = list(reversed(roots))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def _reorder(rig: _Rig, order: list[int]) -> _Rig:
    new_index = {old: new for new, old in enumerate(order)}
    return _Rig(
        nodes=[rig.nodes[o] for o in order],
        parents=[-1 if rig.parents[o] == -1 else new_index[rig.parents[o]] for o in order],
        names=[rig.names[o] for o in order],
        order=rig.order,
        node_parent=rig.node_parent,
    )


def _fallback_joint(rig: _Rig, mesh_node: int, parent: list[int]) -> int:
    """The mesh node's nearest joint ancestor (skeleton index), else the root (0)."""
    index = {n: j for j, n in enumerate(rig.nodes) if n != _SYNTHETIC}
    for n in _chain(parent, mesh_node):
        if n in index:
            return index[n]
    return 0


def _sample_clip(
    rig: _Rig,
    rest: dict[int, _NodeRest],
    chans: list[_Channel],
    fps: float,
    C: NDArray[np.float64],
    s: float,
    skeleton: Skeleton,
    name: str,
    bind: NDArray[np.float64],
) -> Motion:
    if chans:
        t0 = min(float(c.times[0]) for c in chans)
        t1 = max(float(c.times[-1]) for c in chans)
    else:
        t0 = t1 = 0.0
    # float32 key times: allow 1e-3 frame of round-off before dropping the last frame.
    n = int(np.floor((t1 - t0) * fps + 1e-3)) + 1
    if n > _MAX_FRAMES:
        raise FormatError(
            f"animation {name!r} spans {t1 - t0:.6g} s: {n} frames at {fps:g} fps exceeds "
            f"{_MAX_FRAMES}",
            path=skeleton.source.path,
        )
    t = t0 + np.arange(n) / fps
    values = {
        (c.node, c.path): sample_sampler(
            c.times, c.values, c.interpolation, t, rotation=c.path == "rotation"
        )
        for c in chans
    }
    G = _joint_world(rig, _world_matrices(rig, rest, n, values), n)
    L = G[..., :3, :3]
    R_gltf = _polar(L)
    # The mesh moves rigidly with each joint: exact while the joint's stretch P (its
    # world scale, L = R·P) equals its bind stretch; warn when it drifts from that.
    P = np.swapaxes(R_gltf, -1, -2) @ L
    P_bind_inv = np.linalg.inv(_stretch(bind[:, :3, :3]))
    drift = float(np.abs(P @ P_bind_inv[None] - np.eye(3)).max()) if n else 0.0
    if drift > SCALE_TOL:
        warnings.warn(
            f"clip {name!r}: joint scale changes by up to {drift:.3g} relative to the bind "
            "pose; joint positions follow it, the mesh bound to those joints is not scaled",
            stacklevel=4,
        )
    # Into act-phys's world (see _to_world): rotate by C, translate in metres.
    R = C @ R_gltf
    pos = s * (G[..., :3, 3] @ C.T)
    Rl, tl = _local_from_world(R, pos, rig.parents)
    q = _continuous(matrix_to_quat(Rl))
    trans = None
    if _moves_offsets(rig, rest, chans, s, skeleton.scale):
        trans = tl.copy()
        trans[:, 0] = skeleton.offsets[0]
    return Motion(skeleton, fps, pos[:, 0], q, trans, name)


def _moves_offsets(
    rig: _Rig, rest: dict[int, _NodeRest], chans: list[_Channel], s: float, scale: float
) -> bool:
    """Whether a clip changes any joint's offset from its parent joint: a translation
    channel below the root joint leaving its node's rest value by more than
    ``TRANSLATION_TOL × scale`` (m), or any scale channel leaving its rest value.

    Translation channels on the root joint and its ancestors only move the root.
    Without such a channel the skeleton's (bind-pose) offsets are used as they are; they
    match the nodes' rest translations to float32 round-off (see
    :func:`node_rest_vs_bind`).
    """
    root = rig.nodes[0]
    root_chain = set() if root == _SYNTHETIC else set(_chain(rig.node_parent, root))
    unit: dict[int, float] = {}
    for c in chans:
        # A scale anywhere up the chain (root and its ancestors too) scales the offsets.
        if c.path not in ("translation", "scale") or (
            c.path == "translation" and c.node in root_chain
        ):
            continue
        r = rest[c.node]
        if c.interpolation == "CUBICSPLINE":
            keys, tangents = c.values[1::3], np.concatenate((c.values[0::3], c.values[2::3]))
        else:
            keys, tangents = c.values, np.zeros((0, 3))
        if c.path == "scale":
            if np.abs(keys / r.s - 1.0).max() > 1e-9 or np.abs(tangents).max(initial=0) > 0:
                return True
            continue
        if c.node not in unit:
            # Metres per glTF unit in the node's parent frame (ancestors' uniform scale).
            par = rig.node_parent[c.node]
            f = 1.0
            while par != -1:
                f *= float(np.cbrt(np.prod(rest[par].s)))
                par = rig.node_parent[par]
            unit[c.node] = s * f
        dev = max(np.abs(keys - r.t).max(), np.abs(tangents).max(initial=0.0))
        if dev * unit[c.node] > TRANSLATION_TOL * scale:
            return True
    return False
