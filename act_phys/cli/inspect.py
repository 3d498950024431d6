"""``act-phys inspect PATH``: what a motion or asset file holds."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["inspect_file", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "inspect",
        help="summarise a motion or asset file",
        description="Print format, joints, end sites, frames, fps, duration, clips, rest "
        "height in metres, the unit guess and the up axis.",
    )
    p.add_argument("path", type=Path)
    p.add_argument("--clip", help="glTF animation to describe (default: the first)")
    p.add_argument("--scale", type=float, help="source units to metres (default: guessed)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead")
    p.set_defaults(func=run)


def inspect_file(path: Path, clip: str | None = None, scale: float | None = None) -> dict[str, Any]:
    """Summary dict of ``path`` (the keys ``act-phys inspect --json`` prints)."""
    from act_phys.io import detect_format, load, load_asset

    fmt = detect_format(path)
    info: dict[str, Any] = {"path": str(path), "format": fmt}
    clips: list[dict[str, Any]] = []
    if fmt == "gltf":
        asset = load_asset(path, scale=scale)
        motion = asset.clip(clip) if asset.clips else None
        clips = [
            {"name": n, "frames": m.num_frames, "fps": m.fps, "duration_s": m.duration}
            for n, m in asset.clips.items()
        ]
        info["vertices"] = len(asset.mesh.vertices)
        info["faces"] = len(asset.mesh.faces)
        skeleton = asset.skeleton
    else:
        motion = load(path, scale=scale)
        skeleton = motion.skeleton
    src = skeleton.source
    info.update(
        {
            "joints": skeleton.num_joints,
            "joint_names": list(skeleton.names),
            "end_sites": len(skeleton.end_sites),
            "clip": None if motion is None else motion.name,
            "frames": 0 if motion is None else motion.num_frames,
            "fps": None if motion is None else motion.fps,
            "duration_s": None if motion is None else motion.duration,
            "clips": clips,
            "height_m": skeleton.height,
            "scale_m": skeleton.scale,
            "leg_length_m": skeleton.leg_length,
            "legs": len(skeleton.legs),
            "unit": src.unit,
            "unit_scale": src.scale,
            "unit_guessed": src.scale_guessed,
            "up": src.up,
            "has_translations": motion is not None and motion.translations is not None,
        }
    )
    return info


def run(args: argparse.Namespace) -> int:
    info = inspect_file(args.path, args.clip, args.scale)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    rows = [
        ("file", info["path"]),
        ("format", info["format"]),
        ("joints", f"{info['joints']} (+{info['end_sites']} end sites)"),
        ("legs", info["legs"]),
        ("rest height", f"{info['height_m']:.3f} m"),
        ("scale", f"{info['scale_m']:.3f} m"),
        (
            "units",
            f"{info['unit']} (x{info['unit_scale']:g} to metres"
            + (", guessed)" if info["unit_guessed"] else ")"),
        ),
        ("up axis (source)", info["up"]),
    ]
    if info["frames"]:
        rows += [
            ("clip", info["clip"] or "-"),
            ("frames", info["frames"]),
            ("fps", f"{info['fps']:g}"),
            ("duration", f"{info['duration_s']:.2f} s"),
        ]
    if "vertices" in info:
        rows.append(("mesh", f"{info['vertices']} vertices, {info['faces']} faces"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    if info["clips"]:
        print("clips:")
        for c in info["clips"]:
            print(f"  {c['name']:<24} {c['frames']:>5} frames  {c['duration_s']:6.2f} s")
    return 0
