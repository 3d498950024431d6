"""Readers and writers, one module per format, and the dispatch by file extension.

| extension          | module                 | reads                         | writes |
|--------------------|------------------------|-------------------------------|--------|
| ``.bvh``           | :mod:`act_phys.io.bvh` | Motion                        | Motion |
| ``.glb``/``.gltf`` | :mod:`act_phys.io.gltf`| SkinnedAsset, its clips       | —      |
| ``.npy`` + cond    | :mod:`act_phys.io.anytop` | ACT/AnyTop 13-d features   | features |
| ``.npz``           | :mod:`act_phys.io.npz` | Motion, Tracks, SkinPrior     | same   |
| arrays             | :mod:`act_phys.io.positions` | joint positions → Motion | —      |
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from act_phys.errors import FormatError

if TYPE_CHECKING:
    from act_phys.asset import SkinnedAsset
    from act_phys.motion import Motion

__all__ = ["detect_format", "load", "load_asset", "save"]

_FORMATS = {
    ".bvh": "bvh",
    ".glb": "gltf",
    ".gltf": "gltf",
    ".npz": "npz",
    ".npy": "anytop",
}


def detect_format(path: str | os.PathLike[str]) -> str:
    """Format name for ``path`` by extension: bvh, gltf, npz or anytop."""
    p = Path(path)
    fmt = _FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise FormatError(f"unknown file type {p.suffix!r}; known: {sorted(_FORMATS)}", path=p)
    return fmt


def _exists(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such file", path=p)
    return p


def load(
    path: str | os.PathLike[str],
    *,
    clip: str | None = None,
    scale: float | None = None,
    fps: float | None = None,
    **options: Any,
) -> Motion:
    """Load a motion from any supported file.

    Parameters
    ----------
    path : BVH, glTF/GLB (with ``clip``; the first clip when omitted), AnyTop/ACT
        features ``.npy`` (its ``cond`` found beside it or passed as ``cond=``), or an
        act-phys NPZ motion.
    clip : animation name inside a glTF file.
    scale : source units → metres; guessed from the rest height when omitted.
    fps : sampling rate for glTF animations (default 30), ignored elsewhere.
    """
    p = _exists(path)
    fmt = detect_format(p)
    if fmt == "bvh":
        from act_phys.io.bvh import read_bvh

        return read_bvh(p, scale=scale, **options)
    if fmt == "gltf":
        # Sample only the clip asked for: an asset can hold dozens.
        if clip is not None and "clips" not in options:
            options["clips"] = [clip]
        asset = load_asset(p, scale=scale, fps=fps, **options)
        return asset.clip(clip)
    if fmt == "anytop":
        from act_phys.io.anytop import read_anytop

        # Feature units are metres unless told (AnyTop's own scale has no unit);
        # AnyTop's frame rate is 20 unless told.
        if scale is not None:
            options.setdefault("scale", scale)
        if fps is not None:
            options.setdefault("fps", fps)
        return read_anytop(p, **options)
    from act_phys.io.npz import read_motion_npz

    return read_motion_npz(p)


def load_asset(
    path: str | os.PathLike[str],
    *,
    scale: float | None = None,
    fps: float | None = None,
    **options: Any,
) -> SkinnedAsset:
    """Load a skinned glTF/GLB asset: skeleton, rest mesh, skin weights and clips."""
    p = _exists(path)
    if detect_format(p) != "gltf":
        raise FormatError("a skinned asset must be a .glb or .gltf file", path=p)
    from act_phys.io.gltf import read_gltf

    return read_gltf(p, scale=scale, fps=30.0 if fps is None else fps, **options)


def save(motion: Motion, path: str | os.PathLike[str], **options: Any) -> Path:
    """Write ``motion`` by extension (``.bvh``, ``.npz``, or ``.npy`` AnyTop features with
    their ``cond.npy`` beside); returns the path written."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".bvh":
        from act_phys.io.bvh import write_bvh

        write_bvh(motion, p, **options)
    elif suffix == ".npz":
        from act_phys.io.npz import write_motion_npz

        write_motion_npz(motion, p, **options)
    elif suffix == ".npy":
        from act_phys.io.anytop import write_anytop

        write_anytop(motion, p, **options)
    else:
        raise FormatError(f"cannot write {suffix!r}; use .bvh, .npz or .npy", path=p)
    return p
