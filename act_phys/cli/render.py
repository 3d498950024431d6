"""``act-phys render PATH -o OUT.mp4|OUT.gif|OUT.png``: look at a motion on its MuJoCo body.

Without ``--model`` the body is built with :func:`mjcf.build` defaults (for a glTF
asset: its skinned mesh, with every clip as a reference motion); with ``--model DIR``
it is ``DIR/model.xml`` with ``DIR/joint_map.json`` as written by ``act-phys build``.
A ``.png`` is one frame (``--frame N``, default the middle one) or, with ``--sheet K``,
a contact sheet of K evenly spaced frames.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="render a motion on its MuJoCo body (mp4, gif, png, contact sheet)",
        description="Render a motion off-screen on its MuJoCo body with a camera that "
        "follows the character, the floor and the contact bodies coloured (orange). "
        "Uses EGL when MUJOCO_GL is unset (works on a CPU-only machine with Mesa).",
    )
    p.add_argument("path", type=Path, help="motion or asset file (.glb/.gltf, .bvh, .npz, .npy)")
    p.add_argument("--clip", help="glTF animation to render (default: the first)")
    p.add_argument(
        "--model",
        type=Path,
        metavar="DIR",
        help="model folder from `act-phys build` (model.xml + joint_map.json); "
        "default: build one with default options",
    )
    p.add_argument("-o", "--output", type=Path, required=True, help="OUT.mp4, OUT.gif or OUT.png")
    p.add_argument("--frame", type=int, help="frame to render into a .png (default: middle)")
    p.add_argument("--sheet", type=int, metavar="K", help="PNG contact sheet of K frames")
    p.add_argument("--width", type=int, default=640, help="pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="pixels (default 480)")
    p.add_argument("--fps", type=float, help="video frame rate (default: motion fps / stride)")
    p.add_argument("--stride", type=int, default=1, help="render every S-th frame of a video")
    p.add_argument(
        "--camera", default="track", help="'track' (follows the character) or a model camera"
    )
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> str:
    from act_phys.errors import InputError
    from act_phys.render import check_output_path

    kind = check_output_path(args.output, sheet=args.sheet is not None)
    if args.stride < 1:
        raise InputError(f"--stride must be >= 1, got {args.stride}")
    if args.sheet is not None and args.sheet < 1:
        raise InputError(f"--sheet must be >= 1, got {args.sheet}")
    if args.fps is not None and not (math.isfinite(args.fps) and args.fps > 0):
        raise InputError(f"--fps must be positive, got {args.fps}")
    if args.frame is not None and (kind != "png" or args.sheet is not None):
        raise InputError("--frame selects the frame of a single .png (without --sheet)")
    if kind == "png" and args.sheet is None and (args.stride != 1 or args.fps is not None):
        raise InputError("--stride and --fps apply to videos (.mp4, .gif)")
    if not (16 <= args.width <= 8192 and 16 <= args.height <= 8192):
        raise InputError(f"--width/--height must be 16..8192, got {args.width}x{args.height}")
    return kind


def _load(args: argparse.Namespace) -> tuple[Any, Any]:
    """(motion, asset or None)."""
    from act_phys.errors import InputError
    from act_phys.io import detect_format, load, load_asset

    fmt = detect_format(args.path)
    if fmt == "gltf":
        asset = load_asset(args.path)
        motion = asset.clip(args.clip)
        return motion, asset
    if args.clip is not None:
        raise InputError(f"--clip names a glTF animation; {args.path} is a {fmt} file")
    motion = load(args.path)
    return motion, None


def _model(args: argparse.Namespace, motion: Any, asset: Any) -> tuple[Any, Any, str]:
    """(MjModel, JointMap, description)."""
    if args.model is None:
        from mjcf import build_for_motion

        built = build_for_motion(motion, asset)
        return built.model, built.joint_map, "built with default options"
    from mjcf import load_model_folder

    model, jm = load_model_folder(args.model)
    return model, jm, f"loaded from {args.model}"


def run(args: argparse.Namespace) -> int:
    from act_phys.errors import InputError
    from act_phys.render import (
        contact_body_ids,
        contact_sheet,
        gl_backend,
        render_frames,
        sheet_indices,
        write_png,
        write_video,
    )

    kind = _check_args(args)
    motion, asset = _load(args)
    model, jm, how = _model(args, motion, asset)
    qpos = jm.to_qpos(motion)
    T = qpos.shape[0]
    common = {"width": args.width, "height": args.height, "camera": args.camera}
    _, backend = gl_backend()

    if kind == "png" and args.sheet is None:
        t = T // 2 if args.frame is None else args.frame
        if not 0 <= t < T:
            raise InputError(f"--frame {t} out of range: {motion.name!r} has frames 0..{T - 1}")
        img = render_frames(model, qpos, frames=[t], fps=motion.fps, **common)[0]
        write_png(img, args.output)
        shown = f"frame {t}"
    elif args.sheet is not None:
        idx = sheet_indices(T, args.sheet)
        frames = render_frames(model, qpos, frames=idx, fps=motion.fps, **common)
        labels = [f"frame {i}  {i / motion.fps:.2f} s" for i in idx]
        write_png(contact_sheet(frames, math.ceil(math.sqrt(len(idx))), labels=labels), args.output)
        shown = f"{len(idx)} frames {idx}"
    else:
        q = qpos[:: args.stride]
        src_fps = motion.fps / args.stride
        fps = args.fps if args.fps is not None else src_fps
        frames = render_frames(model, q, fps=src_fps, progress=True, **common)
        write_video(frames, args.output, fps)
        shown = f"{len(q)} frames at {fps:g} fps"
    contacts = [model.body(i).name for i in contact_body_ids(model)]
    print(
        f"wrote {args.output}: {motion.name or args.path.name!r}, {shown}, "
        f"{args.width}x{args.height}, model {how}, GL backend {backend}, "
        f"contact bodies (orange): {', '.join(contacts) if contacts else 'none'}"
    )
    return 0
