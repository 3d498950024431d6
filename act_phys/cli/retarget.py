"""``act-phys retarget PATH --robot ROBOT.xml --map MAP.toml -o OUT.npz``: motion onto a robot.

Inputs
    ``PATH`` is a motion file (BVH, glTF/GLB clip with ``--clip``, AnyTop features,
    act-phys NPZ motion). ``--robot`` is any MuJoCo MJCF. ``--map`` is a mapping TOML
    (:mod:`retarget.mapping`); with ``--auto-map`` a map is proposed from names and tree
    structure (:func:`retarget.automap.propose_mapping`), written to the ``--map`` path
    (default ``OUT.map.toml``) for editing, and used. An existing map file is only
    overwritten with ``--force``. ``--frames A:B`` and ``--step N`` pick frames first
    (many BVH files start with a T-pose frame; ``--step 4`` turns 120 fps into 30 fps).

Output
    ``-o OUT.npz`` (fps, root_pos, root_quat wxyz with ``quat_order``, dof_pos,
    joint_names, …) or ``-o OUT.csv`` (one row per frame: root xyz, root quat xyzw,
    joint values; no header unless ``--csv-header``), written atomically
    (:class:`retarget.robot_motion.RobotMotion`). ``--json REPORT.json``: the
    retargeting's info (scale, contacts, solver, timings, unreachable frames), the
    per-frame keypoint errors and ``act_phys.check``'s report on the robot motion.
    Exit 0 whatever the scores (2 on bad input).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from act_phys.errors import FormatError, InputError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "retarget",
        help="retarget a motion onto a robot MJCF (mapping TOML or --auto-map)",
        description="Retarget a skeleton motion onto a robot MJCF: keypoint map, leg-first "
        "scale with per-limb factors, foot contacts from the source, joint limits. "
        "Writes an npz (fps, root_pos, root_quat wxyz, dof_pos, joint_names) or a CSV "
        "(root xyz, root quat xyzw, joints per row).",
    )
    p.add_argument("path", type=Path, help="motion file (BVH, glTF/GLB, AnyTop, NPZ motion)")
    p.add_argument("--clip", help="glTF animation name (default: the first)")
    p.add_argument("--robot", type=Path, required=True, metavar="ROBOT.xml", help="robot MJCF")
    p.add_argument("--map", type=Path, metavar="MAP.toml", help="mapping file to read (or write)")
    p.add_argument(
        "--auto-map",
        action="store_true",
        help="propose a map from names and structure, write it (--map, default OUT.map.toml) "
        "for editing, and use it",
    )
    p.add_argument("--force", action="store_true", help="let --auto-map overwrite --map")
    p.add_argument("--frames", metavar="A:B", help="retarget frames A to B (Python slice)")
    p.add_argument("--step", type=int, default=1, metavar="N", help="keep every N-th frame")
    p.add_argument("--fps", type=float, help="resample the source to this frame rate first")
    p.add_argument("--solver", default="auto", help="'auto' (optimiser when installed), or 'ik'")
    p.add_argument(
        "--in-place",
        default="auto",
        choices=("auto", "keep", "advance"),
        help="treadmill clips: give them forward motion (default: auto-detect)",
    )
    p.add_argument(
        "--no-foot-lock", action="store_true", help="do not pin the feet in contact phases"
    )
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.npz|OUT.csv")
    p.add_argument("--csv-header", action="store_true", help="CSV: add a '#' column header")
    p.add_argument("--json", type=Path, metavar="REPORT.json", help="write the report as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _frames(text: str | None) -> slice:
    if text is None:
        return slice(None)
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        a = int(parts[0]) if parts[0].strip() else None
        b = int(parts[1]) if parts[1].strip() else None
    except ValueError:
        raise InputError(f"--frames must be A:B (e.g. 1:600), got {text!r}") from None
    return slice(a, b)


def load_robot(path: Path) -> Any:
    """Compile a robot MJCF (through MjSpec, a floor added when it has none)."""
    from retarget.robots import load_robot as _load

    return _load(path)


def run(args: argparse.Namespace) -> int:
    import act_phys
    from retarget.automap import propose_mapping
    from retarget.mapping import load_mapping
    from retarget.to_robot import RetargetOptions, to_robot

    out: Path = args.output
    if out.suffix.lower() not in (".npz", ".csv"):
        raise InputError(f"-o must end in .npz or .csv, got {out.name!r}")
    if args.step < 1:
        raise InputError(f"--step must be >= 1, got {args.step}")
    if not args.path.is_file():
        raise FormatError("no such file", path=args.path)
    motion = act_phys.load(args.path, clip=args.clip)
    sl = _frames(args.frames)
    if sl != slice(None) or args.step > 1:
        if len(range(motion.num_frames)[sl][:: args.step]) == 0:
            raise InputError(f"--frames {args.frames} selects no frame of {motion.num_frames}")
        motion = motion.slice(sl.start, sl.stop, args.step)
    model = load_robot(args.robot)

    if args.auto_map:
        map_path = args.map if args.map is not None else out.with_suffix(".map.toml")
        if map_path.exists() and not args.force:
            raise InputError(
                f"{map_path} exists: edit and pass it with --map (without --auto-map), "
                "or add --force to overwrite it"
            )
        mapping = propose_mapping(motion.skeleton, model)
        mapping.save(map_path)
        print(f"wrote proposed map {map_path} (edit it and rerun with --map)", file=sys.stderr)
    elif args.map is not None:
        mapping = load_mapping(args.map)
        map_path = args.map
    else:
        raise InputError("give a mapping (--map MAP.toml) or --auto-map")

    options = RetargetOptions(
        solver=args.solver,
        fps=args.fps,
        in_place=args.in_place,
        foot_lock=not args.no_foot_lock,
        progress=not args.no_progress,
    )
    rm = to_robot(motion, model, mapping, options)
    if out.suffix.lower() == ".npz":
        rm.save_npz(out)
    else:
        rm.save_csv(out, header=args.csv_header)

    report = act_phys.check(
        model,
        rm.qpos,
        rm.fps,
        contact_bodies=list(rm.foot_names) or None,
        source={"path": str(args.path), "clip": args.clip, "robot": str(args.robot)},
    )
    s = report.summary
    err = rm.keypoint_error
    assert err is not None  # to_robot always measures it
    unreachable = rm.info.get("unreachable_frames", [])
    lines = [
        f"{rm.num_frames} frames at {rm.fps:g} fps onto {args.robot.name} -> {out}",
        f"  keypoint error: mean {np.nanmean(err) * 1e3:.1f} mm, max {np.nanmax(err) * 1e3:.1f} mm"
        f"; unreachable frames: {len(unreachable)}",
        f"  foot skating {s['foot_skating_mm']:.1f} mm, "
        f"penetration {s['penetration_max_mm']:.1f} mm"
        f", self-penetration {s['self_penetration_max_mm']:.1f} mm "
        f"({s['self_penetration_frames_pct']:.1f} % frames), joint limits "
        f"{s['joint_limit_max_deg']:.2f} deg, jerk {s['jerk']:.0f} rad/s^3",
        f"  scale {rm.info['scale']['uniform']:.4g} ({rm.info['scale']['alignment']}), "
        f"in place: {rm.info.get('in_place')}, solver {rm.info['solver']}, "
        f"{rm.num_frames / rm.info['seconds']['total']:.0f} frames/s",
    ]
    print("\n".join(lines))
    if args.json is not None:
        from act_phys._atomic import atomic_path

        doc = {
            "source": {"path": str(args.path), "clip": args.clip, "frames": rm.num_frames},
            "robot": str(args.robot),
            "map": str(map_path),
            "output": str(out),
            "retarget": rm.info,
            "keypoint_names": list(rm.keypoint_names),
            "keypoint_error_m": np.round(err, 6).tolist(),
            "contacts": {n: rm.contacts[:, i].tolist() for i, n in enumerate(rm.foot_names)}
            if rm.contacts is not None
            else {},
            "check": report.to_dict(series=False),
        }
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(doc, indent=1, default=_json_default), encoding="utf-8")
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"cannot write {type(o).__name__} to JSON")
