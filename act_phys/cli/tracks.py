"""``act-phys tracks ASSET.glb``: synthetic 3D point tracks by the ACT benchmark protocol."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from act_phys.errors import InputError

__all__ = ["parse_camera", "parse_frames", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tracks",
        help="synthesise 3D point tracks and their skin prior from a skinned asset",
        description="Sample surface points of a skinned glTF asset, animate them along a "
        "clip by linear-blend skinning, add noise, camera visibility (self-occlusion by ray "
        "casting), dropout and distractors, and write tracks + skin prior + ground truth "
        "as an act-phys NPZ.",
    )
    p.add_argument("asset", type=Path, help="skinned .glb/.gltf file")
    p.add_argument("--clip", help="animation name (default: the first)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output .npz")
    p.add_argument("--n", type=int, default=512, help="surface tracks (default 512)")
    p.add_argument("--noise-mm", type=float, default=0.0, help="noise std per coordinate, mm")
    p.add_argument(
        "--camera",
        default="front",
        help="front, back, left, right, side, or a position x,y,z in metres (looking at "
        "the clip's bounding-box centre); 'none' disables occlusion",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dropout", type=float, default=0.0, help="fraction of frames lost per track")
    p.add_argument("--distractors", type=int, default=0, help="independent outlier tracks")
    p.add_argument("--fps", type=float, default=30.0, help="clip sampling rate (default 30)")
    p.add_argument("--scale", type=float, help="asset units to metres (default: guessed)")
    p.add_argument("--frames", help="frame range START:STOP of the clip (default: all)")
    p.add_argument(
        "--occlusion-stride", type=int, default=1, help="ray-cast every N frames (default 1)"
    )
    p.set_defaults(func=run)


def parse_frames(text: str | None, total: int) -> slice:
    """``"a:b"`` (either side optional) → slice; InputError otherwise."""
    if not text:
        return slice(None)
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a = int(parts[0]) if parts[0] else None
        b = int(parts[1]) if parts[1] else None
    except ValueError:
        raise InputError(f"--frames must be START:STOP, got {text!r}") from None
    s = slice(a, b)
    if len(range(total)[s]) == 0:
        raise InputError(f"--frames {text} selects no frame of a {total}-frame clip")
    return s


def parse_camera(text: str, lo: np.ndarray, hi: np.ndarray):
    """A view name, ``none`` (None) or ``x,y,z`` → Camera looking at the box centre."""
    from act_phys.synthetic_tracks import VIEWS, Camera

    key = text.strip().lower()
    if key == "none":
        return None
    if key in VIEWS:
        return Camera.fit(lo, hi, key)
    try:
        xyz = [float(v) for v in text.split(",")]
        if len(xyz) != 3:
            raise ValueError
    except ValueError:
        raise InputError(
            f"--camera must be one of {sorted(VIEWS)}, 'none' or x,y,z; got {text!r}"
        ) from None
    return Camera(np.array(xyz), 0.5 * (np.asarray(lo) + np.asarray(hi)))


def run(args: argparse.Namespace) -> int:
    from act_phys.io import load_asset
    from act_phys.synthetic_tracks import (
        VIEWS,
        DropoutSpec,
        save_synthetic,
        synthesize_tracks,
    )

    if args.output.suffix.lower() != ".npz":
        raise InputError(f"output must be an .npz file, got {args.output}")
    asset = load_asset(args.asset, scale=args.scale, fps=args.fps)
    motion = asset.clip(args.clip)
    motion = motion[parse_frames(args.frames, motion.num_frames)]
    key = args.camera.strip().lower()
    occlusion = key != "none"
    camera = key if key in VIEWS else None
    if occlusion and camera is None:
        # A camera position looks at the clip's animated bounding-box centre.
        v = np.concatenate(
            [asset.skin(motion.slice(t, t + 64)) for t in range(0, motion.num_frames, 64)],
            axis=0,
        ).reshape(-1, 3)
        camera = parse_camera(args.camera, v.min(axis=0), v.max(axis=0))
    result = synthesize_tracks(
        asset,
        motion,
        n=args.n,
        seed=args.seed,
        noise_mm=args.noise_mm,
        camera=camera,
        occlusion=occlusion,
        occlusion_stride=args.occlusion_stride,
        dropout=DropoutSpec(args.dropout) if args.dropout > 0 else None,
        distractors=args.distractors,
        progress=True,
    )
    meta = {
        "asset": str(args.asset),
        "clip": motion.name,
        "frames": args.frames or ":",
        "seed": args.seed,
        "noise_mm": args.noise_mm,
        "camera": args.camera,
        "dropout": args.dropout,
        "distractors": args.distractors,
        "occlusion_stride": args.occlusion_stride,
    }
    path = save_synthetic(args.output, result, meta=meta)
    tr = result.tracks
    print(f"wrote {path}")
    print(f"  asset       {args.asset} clip {motion.name!r}")
    print(f"  tracks      {tr.num_tracks} ({args.n} surface + {args.distractors} distractors)")
    print(f"  frames      {tr.num_frames} at {tr.fps:g} fps ({tr.duration:.2f} s)")
    print(f"  visibility  mean {tr.mean_visibility():.3f}")
    print(f"  noise       {args.noise_mm:g} mm per coordinate; dropout {args.dropout:g}")
    return 0
