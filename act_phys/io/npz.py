"""act-phys's native NPZ files for :class:`Motion`, :class:`Tracks` and :class:`SkinPrior`.

A plain ``numpy.savez`` archive, read with ``allow_pickle=False``: every value is a
numeric, boolean or unicode array, so the files are safe to open and readable from any
language with an NPY reader. Values are stored exactly (float64, int64), so a write →
read round trip reproduces the objects bit for bit.

Every file carries

=====================  ======  ===============================================
key                    dtype   meaning
=====================  ======  ===============================================
``act_phys_kind``      str     ``"motion"``, ``"tracks"``, ``"skin_prior"`` or
                               ``"tracks+skin"``
``act_phys_version``   int64   format version, currently 1
=====================  ======  ===============================================

**motion** (world Z-up, metres, wxyz quaternions; :class:`act_phys.motion.Motion`):

=================================  ============  ====================================
``skeleton_names``                 str (J,)      joint names, root first
``skeleton_parents``               int64 (J,)    parent index, -1 for the root
``skeleton_offsets``               float (J, 3)  rest offsets in the parent frame, m
``skeleton_rest_rotations``        float (J, 4)  optional: rest local rotations, wxyz
``skeleton_rotation_orders``       str (J,)      optional: per-joint Euler order
``skeleton_end_site_names``        str (E,)      end-site names
``skeleton_end_site_parents``      int64 (E,)    end-site parent joint
``skeleton_end_site_offsets``      float (E, 3)  end-site offsets in the parent frame, m
``source_format``, ``source_path``,
``source_up``, ``source_unit``     str ()        :class:`SourceInfo` strings
``source_scale``                   float ()      source units → metres applied
``source_scale_guessed``           bool ()       whether that scale was guessed
``fps``                            float ()      frames per second
``name``                           str ()        clip name
``root_pos``                       float (T, 3)  root world position, m
``rotations``                      float (T,J,4) local rotations, wxyz
``translations``                   float (T,J,3) optional: per-frame local translations
=================================  ============  ====================================

**tracks** (:class:`act_phys.tracks.Tracks`):

=========================  ============  ============================================
``tracks_positions``       float (T,K,3) world positions, m (NaN where unobserved)
``tracks_visibility``      float (T, K)  visibility in [0, 1]
``tracks_valid``           bool (K,)     usable tracks
``tracks_fps``             float ()      frames per second
``tracks_names``           str (K,)      optional: track labels
=========================  ============  ============================================

**skin_prior** (:class:`act_phys.tracks.SkinPrior`):

=========================  ==============  ==========================================
``skin_joints``            int64 (K, Ks)   joint indices, -1 padding
``skin_weights``           float (K, Ks)   weights, rows summing to 1
``skin_num_joints``        int64 ()        J of the skeleton the indices refer to
``skin_anchors``           float (K,Ks,3)  optional: rest anchors in joint frames, m
=========================  ==============  ==========================================

**tracks+skin** holds both tables. Any file may carry further arrays under
``extra_<name>`` (ground truth of synthetic tracks, provenance); readers ignore them
and :func:`read_npz_extras` returns them.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import ActPhysError, FormatError, InputError
from act_phys.motion import Motion
from act_phys.skeleton import EndSite, Skeleton, SourceInfo
from act_phys.tracks import SkinPrior, Tracks

__all__ = [
    "KINDS",
    "VERSION",
    "read_motion_npz",
    "read_npz",
    "read_npz_extras",
    "read_skin_prior_npz",
    "read_tracks_npz",
    "write_motion_npz",
    "write_skin_prior_npz",
    "write_tracks_npz",
]

VERSION = 1
KINDS = ("motion", "tracks", "skin_prior", "tracks+skin")
_EXTRA = "extra_"

PathLike = str | os.PathLike[str]


# ---------------------------------------------------------------------------- helpers


def _str_array(values: Any, what: str) -> NDArray[np.str_]:
    """A unicode array (0-d for a str) of ``values``; refuses NUL characters."""
    flat = [values] if isinstance(values, str) else list(values)
    for s in flat:
        # NumPy unicode arrays drop trailing NULs: refuse rather than lose them.
        if "\x00" in str(s):
            raise InputError(f"{what} {s!r} contains a NUL character, which NPZ cannot store")
    if isinstance(values, str):
        return np.array(values, dtype=np.str_)
    if not flat:
        # An empty list would give a float array; keep a unicode dtype.
        return np.zeros(0, dtype="<U1")
    return np.array([str(s) for s in flat], dtype=np.str_)


def _write(path: PathLike, arrays: Mapping[str, NDArray], extras: Mapping[str, Any] | None):
    out = dict(arrays)
    for name, value in (extras or {}).items():
        key = _EXTRA + str(name)
        arr = np.asarray(value)
        if arr.dtype == object:
            raise InputError(f"extra {name!r} is not a numeric, boolean or string array")
        if arr.dtype.kind == "U" and any("\x00" in str(v) for v in arr.reshape(-1)):
            raise InputError(f"extra {name!r} contains a NUL character, which NPZ cannot store")
        out[key] = arr
    target = Path(path)
    if target.suffix.lower() != ".npz":
        raise InputError(f"{target}: act-phys NPZ files must end in .npz")
    with atomic_path(target) as tmp:
        # Write through an open file: np.savez appends ".npz" to names lacking it.
        with open(tmp, "wb") as fh:
            np.savez(fh, **out)  # type: ignore[arg-type]
    return target


class _Archive:
    """An opened NPZ that names the file and the key in every error."""

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FormatError("no such file", path=self.path)
        try:
            self._npz = np.load(self.path, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise FormatError(f"not an NPZ archive ({exc})", path=self.path) from None
        if not isinstance(self._npz, np.lib.npyio.NpzFile):
            raise FormatError("a single .npy array, not an NPZ archive", path=self.path)
        self.keys = tuple(self._npz.files)

    def __enter__(self) -> _Archive:
        return self

    def __exit__(self, *exc: object) -> None:
        self._npz.close()

    def has(self, key: str) -> bool:
        return key in self.keys

    def get(
        self,
        key: str,
        *,
        kind: str | None = None,
        ndim: int | None = None,
        optional: bool = False,
    ) -> NDArray | None:
        """The array ``key``, checked for dtype kind (``"f"``, ``"i"``, ``"b"``, ``"U"``)."""
        if key not in self.keys:
            if optional:
                return None
            raise FormatError(
                f"missing key {key!r}; the file has {sorted(self.keys)}", path=self.path
            )
        try:
            arr = self._npz[key]
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise FormatError(f"key {key!r} cannot be read ({exc})", path=self.path) from None
        if kind is not None:
            ok = {
                "f": arr.dtype.kind in "fiu",
                "i": arr.dtype.kind in "iu",
                "b": arr.dtype.kind == "b",
                "U": arr.dtype.kind == "U",
            }[kind]
            if not ok:
                want = {"f": "float", "i": "integer", "b": "boolean", "U": "string"}[kind]
                raise FormatError(
                    f"key {key!r} has dtype {arr.dtype}; expected {want}", path=self.path
                )
        if ndim is not None and arr.ndim != ndim:
            raise FormatError(
                f"key {key!r} has shape {arr.shape}; expected {ndim} dimensions",
                path=self.path,
            )
        return arr

    def scalar(self, key: str, kind: str) -> Any:
        return self.get(key, kind=kind, ndim=0)[()]  # type: ignore[index]

    def header(self) -> str:
        """The file's kind, after checking the version."""
        if not self.has("act_phys_kind"):
            raise FormatError(
                "not an act-phys NPZ (missing key 'act_phys_kind'); the file has "
                f"{sorted(self.keys)}; third-party point tracks are read by "
                "act_phys.io.tracks.read_tracks",
                path=self.path,
            )
        kind = str(self.scalar("act_phys_kind", "U"))
        version = int(self.scalar("act_phys_version", "i"))
        if version != VERSION:
            raise FormatError(
                f"key 'act_phys_version' is {version}; this act-phys reads version {VERSION}",
                path=self.path,
            )
        if kind not in KINDS:
            raise FormatError(
                f"key 'act_phys_kind' is {kind!r}; expected one of {list(KINDS)}", path=self.path
            )
        return kind

    def build(self, what: str, fn: Any, *args: Any) -> Any:
        """Construct an object, turning its validation error into a FormatError."""
        try:
            return fn(*args)
        except ActPhysError as exc:
            raise FormatError(f"invalid {what}: {exc}", path=self.path) from None


def _header(kind: str) -> dict[str, NDArray]:
    return {
        "act_phys_kind": np.array(kind, dtype=np.str_),
        "act_phys_version": np.array(VERSION, dtype=np.int64),
    }


# ---------------------------------------------------------------------------- motion


def _motion_arrays(motion: Motion) -> dict[str, NDArray]:
    sk = motion.skeleton
    src = sk.source
    out: dict[str, NDArray] = {
        "skeleton_names": _str_array(list(sk.names), "joint name"),
        "skeleton_parents": np.asarray(sk.parents, dtype=np.int64),
        "skeleton_offsets": np.asarray(sk.offsets, dtype=np.float64),
        "skeleton_end_site_names": _str_array([s.name for s in sk.end_sites], "end site"),
        "skeleton_end_site_parents": np.array([s.parent for s in sk.end_sites], np.int64),
        "skeleton_end_site_offsets": np.array(
            [s.offset for s in sk.end_sites], dtype=np.float64
        ).reshape(-1, 3),
        "source_format": _str_array(src.format, "source format"),
        "source_path": _str_array(src.path, "source path"),
        "source_up": _str_array(src.up, "source up"),
        "source_unit": _str_array(src.unit, "source unit"),
        "source_scale": np.array(src.scale, dtype=np.float64),
        "source_scale_guessed": np.array(bool(src.scale_guessed)),
        "fps": np.array(motion.fps, dtype=np.float64),
        "name": _str_array(motion.name, "clip name"),
        "root_pos": np.asarray(motion.root_pos, dtype=np.float64),
        "rotations": np.asarray(motion.rotations, dtype=np.float64),
    }
    if sk.rest_rotations is not None:
        out["skeleton_rest_rotations"] = np.asarray(sk.rest_rotations, dtype=np.float64)
    if sk.rotation_orders is not None:
        out["skeleton_rotation_orders"] = _str_array(list(sk.rotation_orders), "order")
    if motion.translations is not None:
        out["translations"] = np.asarray(motion.translations, dtype=np.float64)
    return out


def _read_motion(a: _Archive) -> Motion:
    names = a.get("skeleton_names", kind="U", ndim=1)
    site_names = a.get("skeleton_end_site_names", kind="U", ndim=1)
    site_parents = a.get("skeleton_end_site_parents", kind="i", ndim=1)
    site_offsets = a.get("skeleton_end_site_offsets", kind="f", ndim=2)
    if not len(site_names) == len(site_parents) == len(site_offsets):  # type: ignore[arg-type]
        raise FormatError(
            "keys 'skeleton_end_site_names', '_parents' and '_offsets' differ in length",
            path=a.path,
        )
    orders = a.get("skeleton_rotation_orders", kind="U", ndim=1, optional=True)
    source = SourceInfo(
        format=str(a.scalar("source_format", "U")),
        path=str(a.scalar("source_path", "U")),
        up=str(a.scalar("source_up", "U")),
        scale=float(a.scalar("source_scale", "f")),
        unit=str(a.scalar("source_unit", "U")),
        scale_guessed=bool(a.scalar("source_scale_guessed", "b")),
    )

    def make_skeleton() -> Skeleton:
        sites = tuple(
            EndSite(str(n), int(p), o)
            for n, p, o in zip(site_names, site_parents, site_offsets, strict=True)  # type: ignore[arg-type]
        )
        return Skeleton(
            names=tuple(str(n) for n in names),  # type: ignore[union-attr]
            parents=a.get("skeleton_parents", kind="i", ndim=1),  # type: ignore[arg-type]
            offsets=a.get("skeleton_offsets", kind="f"),  # type: ignore[arg-type]
            rest_rotations=a.get("skeleton_rest_rotations", kind="f", optional=True),
            end_sites=sites,
            rotation_orders=None if orders is None else tuple(str(o) for o in orders),
            source=source,
        )

    skeleton = a.build("skeleton", make_skeleton)
    _keep_exact(skeleton, "rest_rotations", a.get("skeleton_rest_rotations", optional=True))
    rotations = a.get("rotations", kind="f")
    motion = a.build(
        "motion",
        Motion,
        skeleton,
        float(a.scalar("fps", "f")),
        a.get("root_pos", kind="f"),
        rotations,
        a.get("translations", kind="f", optional=True),
        str(a.scalar("name", "U")),
    )
    _keep_exact(motion, "rotations", rotations)
    return motion


def _keep_exact(obj: object, name: str, stored: NDArray | None) -> None:
    """Keep stored unit quaternions bit for bit.

    Skeleton and Motion renormalise quaternions on construction, and dividing a unit
    quaternion by its computed norm can move its last bit. Quaternions written from a
    Motion are unit already, so when the validated array differs from the stored one
    by rounding only, the stored array is kept: a write → read round trip is exact.
    """
    if stored is None:
        return
    current = getattr(obj, name)
    stored = np.asarray(stored, dtype=np.float64)
    if current is None or current.shape != stored.shape or current is stored:
        return
    if np.all(np.abs(current - stored) <= 4 * np.finfo(np.float64).eps):
        kept = np.array(stored)
        kept.setflags(write=False)
        # Frozen dataclass: the validated field is swapped for an equal-to-rounding copy.
        object.__setattr__(obj, name, kept)


def write_motion_npz(
    motion: Motion, path: PathLike, *, extras: Mapping[str, Any] | None = None
) -> Path:
    """Write ``motion`` (with its skeleton) as an act-phys NPZ; returns the path."""
    if not isinstance(motion, Motion):
        raise InputError(f"write_motion_npz expects a Motion, got {type(motion).__name__}")
    return _write(path, {**_header("motion"), **_motion_arrays(motion)}, extras)


def read_motion_npz(path: PathLike) -> Motion:
    """Read a motion written by :func:`write_motion_npz`."""
    with _Archive(path) as a:
        kind = a.header()
        if kind != "motion":
            raise FormatError(f"an act-phys {kind!r} file, not a motion", path=a.path)
        return _read_motion(a)


# ---------------------------------------------------------------------------- tracks


def _tracks_arrays(tracks: Tracks) -> dict[str, NDArray]:
    out = {
        "tracks_positions": np.asarray(tracks.positions, dtype=np.float64),
        "tracks_visibility": np.asarray(tracks.visibility, dtype=np.float64),
        "tracks_valid": np.asarray(tracks.valid, dtype=bool),
        "tracks_fps": np.array(tracks.fps, dtype=np.float64),
    }
    if tracks.names is not None:
        out["tracks_names"] = _str_array(list(tracks.names), "track name")
    return out


def _skin_arrays(skin: SkinPrior) -> dict[str, NDArray]:
    out = {
        "skin_joints": np.asarray(skin.joints, dtype=np.int64),
        "skin_weights": np.asarray(skin.weights, dtype=np.float64),
        "skin_num_joints": np.array(skin.num_joints, dtype=np.int64),
    }
    if skin.anchors is not None:
        out["skin_anchors"] = np.asarray(skin.anchors, dtype=np.float64)
    return out


def _read_tracks(a: _Archive) -> Tracks:
    names = a.get("tracks_names", kind="U", ndim=1, optional=True)
    return a.build(
        "tracks",
        Tracks,
        a.get("tracks_positions", kind="f"),
        a.get("tracks_visibility", kind="f"),
        a.get("tracks_valid", kind="b"),
        float(a.scalar("tracks_fps", "f")),
        None if names is None else tuple(str(n) for n in names),
    )


def _read_skin(a: _Archive) -> SkinPrior:
    return a.build(
        "skin prior",
        SkinPrior,
        a.get("skin_joints", kind="i"),
        a.get("skin_weights", kind="f"),
        int(a.scalar("skin_num_joints", "i")),
        a.get("skin_anchors", kind="f", optional=True),
    )


def write_tracks_npz(
    path: PathLike,
    tracks: Tracks,
    skin: SkinPrior | None = None,
    *,
    extras: Mapping[str, Any] | None = None,
) -> Path:
    """Write tracks, and their skin prior when given (kind ``"tracks+skin"``)."""
    if isinstance(path, Tracks):
        raise InputError("write_tracks_npz takes the path first: write_tracks_npz(path, tracks)")
    if not isinstance(tracks, Tracks):
        raise InputError(f"write_tracks_npz expects Tracks, got {type(tracks).__name__}")
    arrays = _tracks_arrays(tracks)
    kind = "tracks"
    if skin is not None:
        if skin.num_tracks != tracks.num_tracks:
            raise InputError(
                f"the skin prior has {skin.num_tracks} tracks, the tracks {tracks.num_tracks}"
            )
        arrays.update(_skin_arrays(skin))
        kind = "tracks+skin"
    return _write(path, {**_header(kind), **arrays}, extras)


def read_tracks_npz(path: PathLike) -> tuple[Tracks, SkinPrior | None]:
    """Read a ``"tracks"`` or ``"tracks+skin"`` file: the tracks and the prior (or None)."""
    with _Archive(path) as a:
        kind = a.header()
        if kind not in ("tracks", "tracks+skin"):
            raise FormatError(f"an act-phys {kind!r} file, not tracks", path=a.path)
        tracks = _read_tracks(a)
        skin = _read_skin(a) if kind == "tracks+skin" else None
        if skin is not None and skin.num_tracks != tracks.num_tracks:
            raise FormatError(
                f"key 'skin_joints' has {skin.num_tracks} tracks, 'tracks_positions' "
                f"{tracks.num_tracks}",
                path=a.path,
            )
        return tracks, skin


def write_skin_prior_npz(
    path: PathLike, skin: SkinPrior, *, extras: Mapping[str, Any] | None = None
) -> Path:
    """Write a skin prior alone (kind ``"skin_prior"``)."""
    if not isinstance(skin, SkinPrior):
        raise InputError(f"write_skin_prior_npz expects a SkinPrior, got {type(skin).__name__}")
    return _write(path, {**_header("skin_prior"), **_skin_arrays(skin)}, extras)


def read_skin_prior_npz(path: PathLike) -> SkinPrior:
    """The skin prior of a ``"skin_prior"`` or ``"tracks+skin"`` file."""
    with _Archive(path) as a:
        kind = a.header()
        if kind not in ("skin_prior", "tracks+skin"):
            raise FormatError(f"an act-phys {kind!r} file has no skin prior", path=a.path)
        return _read_skin(a)


# ---------------------------------------------------------------------------- generic


def read_npz(path: PathLike) -> Motion | Tracks | SkinPrior | tuple[Tracks, SkinPrior]:
    """Whatever an act-phys NPZ holds, by its ``act_phys_kind``.

    Returns a :class:`Motion`, :class:`Tracks`, :class:`SkinPrior`, or
    ``(Tracks, SkinPrior)`` for a ``"tracks+skin"`` file.
    """
    with _Archive(path) as a:
        kind = a.header()
        if kind == "motion":
            return _read_motion(a)
        if kind == "tracks":
            return _read_tracks(a)
        if kind == "skin_prior":
            return _read_skin(a)
        return _read_tracks(a), _read_skin(a)


def read_npz_extras(path: PathLike) -> dict[str, NDArray]:
    """The ``extra_<name>`` arrays of an act-phys NPZ, keyed by ``name``."""
    with _Archive(path) as a:
        a.header()
        return {k[len(_EXTRA) :]: a.get(k) for k in a.keys if k.startswith(_EXTRA)}  # type: ignore[misc]
