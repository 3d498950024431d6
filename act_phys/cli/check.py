"""``act-phys check PATH``: score a motion's physical plausibility on its MuJoCo body.

Inputs
    ``PATH`` is a motion (BVH, glTF/GLB clip, AnyTop features, act-phys NPZ motion) or a
    plain ``.npz`` holding a ``qpos`` array (T, nq) (and optionally ``fps``) on the model
    given by ``--model``. ``--model`` is a folder written by ``act-phys build``
    (``model.xml`` + ``joint_map.json``) or any MJCF file (a robot). Without ``--model``
    a model is built with the mjcf defaults: for a glTF asset from its skinned mesh, with
    joint limits inferred from all of the asset's clips; for other files with joint limits
    left free (inferring them from the very motion being checked would pass it trivially).

Output
    A table on stdout; ``--json OUT`` writes the full report (schema in
    :mod:`act_phys.report`) atomically; ``--plot OUT.png`` the per-frame series.
    ``--fail-on 'metric>value'`` (repeatable) makes the command a gate: exit 1 naming the
    failing metrics. Otherwise the exit status is 0 whatever the scores (2 on bad input).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from act_phys.cli._inputs import load_model, read_qpos_npz
from act_phys.errors import FormatError, InputError

__all__ = ["load_for_check", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="score foot skating, penetration, floating, self-penetration, joint limits, dynamics",
        description="Measure the physical plausibility of a motion on its MuJoCo body and "
        "print a table; --json writes the full report, --fail-on turns it into a gate.",
    )
    p.add_argument("path", type=Path, help="motion file, or an .npz with a qpos array")
    p.add_argument("--clip", help="glTF animation name (default: the first)")
    p.add_argument(
        "--model",
        type=Path,
        help="model folder from 'act-phys build' or an MJCF file (default: build one)",
    )
    p.add_argument("--tracks", type=Path, help="tracks (+ skin prior) NPZ for track fidelity")
    p.add_argument("--gt", type=Path, help="ground-truth motion for MPJPE")
    p.add_argument("--preset", default="default", choices=("default", "gmd", "physdiff"))
    p.add_argument("--floor", default=None, help="floor height in m, or 'auto' (default: z = 0)")
    p.add_argument(
        "--contact-bodies",
        nargs="+",
        metavar="BODY",
        help="bodies that touch the ground (default: the model's contact sites / foot names)",
    )
    p.add_argument("--fps", type=float, help="frame rate of a qpos .npz without 'fps'")
    p.add_argument("--json", type=Path, metavar="OUT.json", help="write the full report")
    p.add_argument(
        "--no-series",
        action="store_true",
        help="leave the per-frame series out of the JSON (summary, thresholds, details only)",
    )
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="plot the per-frame series")
    p.add_argument(
        "--fail-on",
        action="append",
        default=[],
        metavar="EXPR",
        help="exit 1 when EXPR holds, e.g. 'penetration_max_mm>20' (repeatable)",
    )
    p.set_defaults(func=run)


def _floor(text: str | None) -> float | str | None:
    if text is None or text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise InputError(f"--floor must be a height in m or 'auto', got {text!r}") from None


def load_for_check(args: argparse.Namespace) -> dict[str, Any]:
    """Resolve the command's inputs to ``act_phys.check`` keyword arguments."""
    from act_phys.io import detect_format, load, load_asset

    path: Path = args.path
    if not path.is_file():
        raise FormatError("no such file", path=path)
    source: dict[str, Any] = {"path": str(path)}
    qp = read_qpos_npz(path)
    motion = None
    if qp is not None:
        if args.model is None:
            raise InputError(f"{path} holds a qpos array: give the model it runs on (--model)")
        model, _ = load_model(args.model)
        qpos, fps = qp
        fps = args.fps if args.fps is not None else fps
        if fps is None:
            raise InputError(f"{path} has no 'fps' array: give --fps")
        source["model"] = str(args.model)
    else:
        asset = None
        if detect_format(path) == "gltf":
            asset = load_asset(path)
            motion = asset.clip(args.clip)
        else:
            motion = load(path, clip=args.clip)
        source["clip"] = motion.name
        fps = motion.fps
        if args.model is not None:
            model, jm = load_model(args.model)
            if jm is None:
                raise InputError(
                    f"{args.model} has no joint_map.json, so a motion file cannot be put on "
                    "it; pass a qpos .npz instead"
                )
            qpos = jm.to_qpos(motion)
            source["model"] = str(args.model)
        else:
            from mjcf import build_for_motion

            built = build_for_motion(motion, asset)
            model = built.model
            qpos = built.joint_map.to_qpos(motion)
            source["model"] = "built with mjcf defaults"
    tracks = skin = gt = None
    if args.tracks is not None:
        from act_phys.io.npz import read_tracks_npz

        tracks, skin = read_tracks_npz(args.tracks)
        source["tracks"] = str(args.tracks)
    if args.gt is not None:
        gt = load(args.gt)
        source["gt"] = str(args.gt)
    return {
        "model": model,
        "qpos": qpos,
        "fps": fps,
        "contact_bodies": args.contact_bodies,
        "tracks": tracks,
        "skin": skin,
        "gt": gt,
        "preset": args.preset,
        "floor": _floor(args.floor),
        "source": source,
        "motion": motion,
    }


def run(args: argparse.Namespace) -> int:
    from act_phys.checks import check
    from act_phys.report import parse_gate

    gates = [parse_gate(g) for g in args.fail_on]  # bad gates fail before any work
    kw = load_for_check(args)
    kw.pop("motion")
    report = check(**kw)
    failing = report.gate(gates)
    print(report.table())
    if args.json is not None:
        report.to_json(args.json, series=not args.no_series)
        print(f"wrote {args.json}")
    if args.plot is not None:
        report.plot(args.plot)
        print(f"wrote {args.plot}")
    if failing:
        print("FAIL: " + "; ".join(failing), file=sys.stderr)
        return 1
    return 0
