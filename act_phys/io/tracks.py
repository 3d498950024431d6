"""Readers for the 3D point tracks that point trackers write.

Trackers (SpatialTracker, TAPIP3D, TAPVid-3D's ground truth, DELTA, scripts around
CoTracker with depth) save a NumPy archive holding a coordinate array of shape
``(T, N, 3)`` (or ``(N, T, 3)``, or with a leading batch axis of 1) and, optionally, a
per-point visibility or occlusion array of the same leading shape.
:func:`read_tracks` finds those arrays by their usual key names, decides the layout,
converts axes and units into act-phys's world (Z-up, metres) and returns a
:class:`~act_phys.tracks.Tracks`.

Recognised keys (case-insensitive, first match wins; override with ``positions_key=``
and ``visibility_key=``):

- coordinates: :data:`POSITION_KEYS`;
- visibility in [0, 1] or bool: :data:`VISIBILITY_KEYS`;
- occlusion (inverted into visibility): :data:`OCCLUSION_KEYS`;
- frame rate: :data:`FPS_KEYS`.

Layout. ``layout="TN"`` means ``(frames, points, 3)``, ``"NT"`` ``(points, frames,
3)``. Without it the reader measures which axis is time: consecutive samples along the
time axis of a track are close together, while consecutive points along the point axis
are spread over the body. The axis whose median step is at least twice smaller is
time; if neither axis wins (too few samples, static points) the reader refuses and asks
for ``layout=``. :func:`describe_tracks_file` reports what was found (keys, layout and
whether it was detected) without converting anything.

Axes (``up=``): ``"Z"`` (already Z-up), ``"Y"`` (Y-up, e.g. glTF or Unity exports;
rotated by :data:`act_phys.units.Y_UP_TO_Z_UP`), ``"camera"`` (OpenCV camera frame: x
right, y down, z forward; mapped by :data:`CAMERA_TO_Z_UP` to x right, y forward
(depth), z up, i.e. a world whose origin is the camera and whose horizon is the
image's), or any 3×3 rotation matrix. ``scale`` multiplies into metres after rotating.

Missing data. Non-finite coordinates become invisible (visibility 0); a track never
observed is marked invalid.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import ActPhysError, FormatError, InputError
from act_phys.tracks import Tracks
from act_phys.units import Y_UP_TO_Z_UP

__all__ = [
    "CAMERA_TO_Z_UP",
    "FPS_KEYS",
    "OCCLUSION_KEYS",
    "POSITION_KEYS",
    "VISIBILITY_KEYS",
    "describe_tracks_file",
    "detect_layout",
    "read_tracks",
]

#: OpenCV camera frame (x right, y down, z forward) → Z-up world (x right, y forward,
#: z up): (x, y, z) → (x, z, -y). A proper rotation (determinant +1).
CAMERA_TO_Z_UP: NDArray[np.float64] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
CAMERA_TO_Z_UP.setflags(write=False)

POSITION_KEYS = (
    "tracks_3d",
    "tracks_xyz",
    "pred_tracks_3d",
    "tracks",
    "pred_tracks",
    "coords",
    "coords_3d",
    "points_3d",
    "points",
    "positions",
    "trajs",
    "trajs_3d",
    "xyz",
)
VISIBILITY_KEYS = ("visibility", "visibs", "vis", "visible", "pred_visibility", "visibilities")
OCCLUSION_KEYS = ("occluded", "occlusion", "occ", "occs")
FPS_KEYS = ("fps", "frame_rate", "framerate")

PathLike = str | os.PathLike[str]


def _find(keys: tuple[str, ...], candidates: tuple[str, ...]) -> str | None:
    lower = {k.lower(): k for k in keys}
    for c in candidates:
        if c in lower:
            return lower[c]
    return None


def _describe(arrays: dict[str, NDArray]) -> str:
    return ", ".join(f"{k} {tuple(v.shape)}" for k, v in arrays.items()) or "no arrays"


def _load(path: Path) -> dict[str, NDArray]:
    try:
        obj = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise FormatError(
                "holds pickled Python objects, which act-phys does not load "
                "(allow_pickle=False); save plain arrays with numpy.savez",
                path=path,
            ) from None
        raise FormatError(f"not a NumPy file ({exc})", path=path) from None
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise FormatError(f"not a NumPy file ({exc})", path=path) from None
    if isinstance(obj, np.ndarray):
        return {"array": obj}
    try:
        with obj:
            return {k: obj[k] for k in obj.files}
    except ValueError as exc:
        raise FormatError(
            f"an array holds pickled Python objects ({exc}); act-phys loads plain arrays only",
            path=path,
        ) from None


def _step(a: NDArray, axis: int) -> float:
    """Median distance between neighbours along ``axis`` of an (A, B, 3) array."""
    d = np.linalg.norm(np.diff(a, axis=axis), axis=-1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else float("nan")


def detect_layout(coords: ArrayLike) -> str | None:
    """``"TN"`` or ``"NT"`` for an (A, B, 3) array by which axis moves less per step,
    or None when that is not decisive (a factor of 2)."""
    a = np.asarray(coords, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] < 2 or a.shape[1] < 2:
        return None
    s0, s1 = _step(a, 0), _step(a, 1)
    if not (np.isfinite(s0) and np.isfinite(s1)):
        return None
    if s0 * 2.0 <= s1:
        return "TN"
    if s1 * 2.0 <= s0:
        return "NT"
    return None


def _rotation(up: str | ArrayLike, path: Path) -> NDArray[np.float64]:
    if isinstance(up, str):
        key = up.strip().lower()
        if key == "z":
            return np.eye(3)
        if key == "y":
            return np.array(Y_UP_TO_Z_UP)
        if key in ("camera", "opencv"):
            return np.array(CAMERA_TO_Z_UP)
        raise InputError(f"{path}: up must be 'Z', 'Y', 'camera' or a 3x3 rotation, got {up!r}")
    C = np.asarray(up, dtype=np.float64)
    if C.shape != (3, 3) or not np.allclose(C @ C.T, np.eye(3), atol=1e-9):
        raise InputError(f"{path}: up must be a 3x3 rotation matrix")
    if np.linalg.det(C) < 0:
        raise InputError(f"{path}: up matrix is a reflection (determinant -1), not a rotation")
    return C


def _locate(
    p: Path,
    arrays: dict[str, NDArray],
    positions_key: str | None,
    visibility_key: str | None,
    layout: str | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, dict[str, object]]:
    """Coordinates (T, N, 3) and visibility (T, N) or None as stored, and what was found."""
    keys = tuple(arrays)
    # ----------------------------------------------------------- coordinates
    if positions_key is not None:
        if positions_key not in arrays:
            raise FormatError(f"no key {positions_key!r}; the file has {_describe(arrays)}", path=p)
        pkey = positions_key
    elif p.suffix.lower() == ".npy":
        pkey = "array"
    else:
        found_key = _find(keys, POSITION_KEYS)
        if found_key is None:
            raise FormatError(
                f"no 3D track coordinates found: expected one of {list(POSITION_KEYS)}; the "
                f"file has {_describe(arrays)} (pass positions_key=)",
                path=p,
            )
        pkey = found_key
    raw = arrays[pkey]
    if raw.dtype.kind not in "fiu":
        raise FormatError(f"key {pkey!r} has dtype {raw.dtype}; expected numbers", path=p)
    coords = np.asarray(raw, dtype=np.float64)
    if coords.ndim == 4 and coords.shape[0] == 1:
        coords = coords[0]
    if coords.ndim == 4:
        raise FormatError(
            f"key {pkey!r} has shape {coords.shape}: a batch of {coords.shape[0]} sequences; "
            "save one sequence per file",
            path=p,
        )
    if coords.ndim != 3 or coords.shape[-1] != 3:
        hint = " (2D image tracks: lift them to 3D first)" if coords.shape[-1:] == (2,) else ""
        raise FormatError(
            f"key {pkey!r} has shape {coords.shape}; expected (T, N, 3) or (N, T, 3){hint}",
            path=p,
        )
    # ----------------------------------------------------------- visibility
    vkey = visibility_key
    if vkey is not None and vkey not in arrays:
        raise FormatError(f"no key {vkey!r}; the file has {_describe(arrays)}", path=p)
    if vkey is None:
        vkey = _find(keys, VISIBILITY_KEYS) or _find(keys, OCCLUSION_KEYS)
    vis = None
    inverted = False
    if vkey is not None:
        v = arrays[vkey]
        if v.dtype.kind not in "fiub":
            raise FormatError(f"key {vkey!r} has dtype {v.dtype}; expected numbers", path=p)
        v = np.asarray(v, dtype=np.float64)
        if v.ndim == coords.ndim + 1 and v.shape[0] == 1:
            v = v[0]
        if v.ndim == 3 and v.shape[-1] == 1:
            v = v[..., 0]
        if v.shape != coords.shape[:2]:
            raise FormatError(
                f"key {vkey!r} has shape {v.shape}; expected {coords.shape[:2]} to match "
                f"{pkey!r} {coords.shape}",
                path=p,
            )
        inverted = vkey.lower() in OCCLUSION_KEYS
        vis = 1.0 - v if inverted else v
    # ----------------------------------------------------------- layout
    detected = layout is None
    if layout is None:
        layout = detect_layout(coords)
        if layout is None:
            raise InputError(
                f"{p}: cannot tell frames from points in {pkey!r} {coords.shape}; "
                "pass layout='TN' (frames, points, 3) or layout='NT'"
            )
    layout = layout.upper()
    if layout not in ("TN", "NT"):
        raise InputError(f"layout must be 'TN' or 'NT', got {layout!r}")
    if layout == "NT":
        coords = coords.transpose(1, 0, 2)
        if vis is not None:
            vis = vis.T
    info: dict[str, object] = {
        "path": str(p),
        "keys": {k: tuple(a.shape) for k, a in arrays.items()},
        "positions_key": pkey,
        "visibility_key": vkey,
        "occlusion_inverted": inverted,
        "layout": layout,
        "layout_detected": detected,
        "fps_key": _find(keys, FPS_KEYS),
        "frames": int(coords.shape[0]),
        "points": int(coords.shape[1]),
    }
    return coords, vis, info


def describe_tracks_file(
    path: PathLike,
    *,
    layout: str | None = None,
    positions_key: str | None = None,
    visibility_key: str | None = None,
) -> dict[str, object]:
    """What :func:`read_tracks` finds in ``path``: the keys and shapes, the coordinate and
    visibility keys used, whether occlusion was inverted, the layout and whether it was
    detected, the fps key, and the frame and point counts."""
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such file", path=p)
    arrays = _load(p)
    return _locate(p, arrays, positions_key, visibility_key, layout)[2]


def read_tracks(
    path: PathLike,
    *,
    fps: float | None = None,
    up: str | ArrayLike = "Z",
    scale: float = 1.0,
    visibility_threshold: float | None = None,
    layout: str | None = None,
    positions_key: str | None = None,
    visibility_key: str | None = None,
) -> Tracks:
    """Read 3D point tracks from an ``.npz`` or ``.npy`` file.

    Parameters
    ----------
    path : ``.npz`` archive with coordinates (and optional visibility/occlusion and
        fps), or ``.npy`` coordinate array. An act-phys tracks NPZ is read natively
        (it is already Z-up metres, so ``up``/``scale`` must stay at their defaults).
    fps : frames per second; required unless the file stores it (a given value wins).
    up : source axes, ``"Z"``, ``"Y"``, ``"camera"`` (OpenCV) or a 3×3 rotation taking
        source coordinates to Z-up.
    scale : source units → metres (e.g. 0.001 for millimetres).
    visibility_threshold : binarise visibility (after inverting an occlusion array):
        ``visibility >= threshold`` becomes 1, else 0. Needed for scores outside [0, 1]
        such as logits.
    layout : ``"TN"`` (frames, points, 3) or ``"NT"``; detected when omitted.
    positions_key, visibility_key : array names to use instead of the known keys. A
        visibility key from :data:`OCCLUSION_KEYS` is inverted.

    Returns
    -------
    Tracks with positions (T, N, 3) in metres, Z-up.
    """
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such file", path=p)
    arrays = _load(p)
    if "act_phys_kind" in arrays:
        if not (isinstance(up, str) and up.upper() == "Z") or scale != 1:
            raise InputError(f"{p}: act-phys NPZ tracks are already Z-up metres; drop up/scale")
        from act_phys.io.npz import read_tracks_npz

        tracks = read_tracks_npz(p)[0]
        return tracks if fps is None else tracks.replace(fps=fps)
    coords, vis, info = _locate(p, arrays, positions_key, visibility_key, layout)
    vkey = info["visibility_key"]
    # ----------------------------------------------------------- fps
    if fps is None:
        fkey = info["fps_key"]
        assert fkey is None or isinstance(fkey, str)
        if fkey is None:
            raise InputError(f"{p}: the file stores no frame rate; pass fps=")
        fv = np.asarray(arrays[fkey])
        if fv.size != 1 or fv.dtype.kind not in "fiu":
            raise FormatError(f"key {fkey!r} must be one number, got {fv.shape}", path=p)
        fps = float(fv.reshape(-1)[0])
    # ----------------------------------------------------------- conversion
    C = _rotation(up, p)
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"{p}: scale must be positive, got {scale}")
    positions = scale * np.einsum("ab,tkb->tka", C, coords)
    T, N = positions.shape[:2]
    if vis is None:
        vis = np.ones((T, N))
    if visibility_threshold is not None:
        vis = (vis >= visibility_threshold).astype(np.float64)
    finite_vis = np.isfinite(vis)
    lo, hi = np.nanmin(vis, initial=0.0), np.nanmax(vis, initial=1.0)
    if lo < 0 or hi > 1:
        raise FormatError(
            f"key {vkey!r} has values in [{lo:g}, {hi:g}], outside [0, 1]; pass "
            "visibility_threshold= to binarise scores or logits",
            path=p,
        )
    vis = np.where(finite_vis, vis, 0.0)
    vis = np.where(np.isfinite(positions).all(axis=2), vis, 0.0)
    valid = np.asarray((vis > 0).any(axis=0))
    try:
        return Tracks(positions, vis, valid, fps)
    except ActPhysError as exc:
        raise FormatError(f"invalid tracks: {exc}", path=p) from None
