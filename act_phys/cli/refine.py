"""``act-phys refine PATH``: repair a motion on its MuJoCo body and keep it on its tracks.

Inputs
    ``PATH`` is a motion (BVH, glTF/GLB clip, AnyTop features, act-phys NPZ motion) or a
    plain ``.npz`` holding a ``qpos`` array (T, nq) (and optionally ``fps``) on the model
    given by ``--model`` (a folder from ``act-phys build`` or any MJCF file). Without
    ``--model`` a model is built with the mjcf defaults (``mjcf.build_for_motion``: for
    a glTF asset from its mesh with limits inferred from all its clips). ``--tracks`` is
    a tracks NPZ with its skin prior (``act-phys tracks``); without it the motion is
    repaired with closeness and smoothness only.

Output
    ``-o OUT``: the refined motion, ``.bvh`` or ``.npz`` (an act-phys motion) for a motion
    input, ``.npz`` with ``qpos`` and ``fps`` for a qpos input; ``--json REPORT.json``:
    the objective terms, constraint violations, solver statistics and the checks'
    summaries before and after; ``--plot OUT.png``: the checks' per-frame series before
    and after (:func:`act_phys.report.plot_comparison`). Files are written atomically;
    the input is never overwritten. A table of the main metrics before and after goes
    to stdout, a progress bar over the windows to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from act_phys.cli._inputs import motion_inputs
from act_phys.errors import InputError

__all__ = ["register", "run"]

#: Metrics of the before/after table: (summary key, label).
TABLE = (
    ("foot_skating_mm", "foot skating, mm/frame"),
    ("penetration_max_mm", "penetration max, mm"),
    ("floating_mm", "floating, mm"),
    ("self_penetration_max_mm", "self-penetration max, mm"),
    ("joint_limit_max_deg", "joint-limit excess max, deg"),
    ("track_error_mm", "track error, mm"),
    ("jerk", "jerk, rad/s^3"),
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "refine",
        help="repair skating, penetration, joint limits and self-penetration, keep the tracks",
        description="Trajectory optimisation of a motion on its MuJoCo body: planted feet, "
        "nothing below the floor, joint limits, no self-penetration, on its tracks.",
    )
    p.add_argument("path", type=Path, help="motion file, or an .npz with a qpos array")
    p.add_argument("--clip", help="glTF animation name (default: the first)")
    p.add_argument(
        "--model",
        type=Path,
        help="model folder from 'act-phys build' or an MJCF file (default: build one)",
    )
    p.add_argument("--tracks", type=Path, help="tracks + skin prior NPZ")
    p.add_argument("-o", "--output", type=Path, required=True, help="OUT.bvh or OUT.npz")
    p.add_argument("--json", type=Path, metavar="REPORT.json", help="write the report")
    p.add_argument(
        "--plot",
        type=Path,
        metavar="OUT.png",
        help="plot the checks' per-frame series before and after",
    )
    p.add_argument("--window", type=int, default=64, help="window length, frames (0: one piece)")
    p.add_argument("--overlap", type=int, default=16, help="window overlap, frames")
    p.add_argument(
        "--workers",
        type=int,
        help="chains of windows solved at once in threads (default: one per core, at most 2)",
    )
    p.add_argument("--floor", default=None, help="floor height in m, or 'auto' (default: z = 0)")
    p.add_argument("--fps", type=float, help="frame rate of a qpos .npz without 'fps'")
    p.add_argument(
        "--contact-bodies",
        nargs="+",
        metavar="BODY",
        help="bodies that touch the ground (default: contact sites / foot names)",
    )
    p.add_argument("--no-contacts", action="store_true", help="no contact schedule")
    p.add_argument(
        "--hold-slides",
        action="store_true",
        help="hold every contact phase still, also those the tracks show sliding or, "
        "without tracks, those of a character lying on the floor (a snake's belly)",
    )
    p.add_argument("--no-self-collision", action="store_true", help="skip self-collision")
    p.add_argument("--iterations", type=int, help="Gauss–Newton iterations per window")
    p.add_argument(
        "--least-squares",
        action="store_true",
        help="least-squares closeness (RefineOptions.least_squares), the default before "
        "the nearly-L1 one: further from the ground truth on 39 of the benchmark's 40 rows",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


#: A constraint violated by more than this after refine (m or rad) is named in the
#: summary: a solve that stalls returns its last iterate, and says so only there.
VIOLATION_SHOWN = 1e-4


def _same(a: Path | None, b: Path) -> bool:
    if a is None:
        return False
    try:
        return os.path.realpath(a) == os.path.realpath(b)
    except OSError:
        return False


def _floor(text: str | None) -> float | str:
    if text is None:
        return 0.0
    if text == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise InputError(f"--floor must be a height in m or 'auto', got {text!r}") from None


def _table(result: Any) -> str:
    b = result.report_before.summary if result.report_before is not None else {}
    a = result.report_after.summary if result.report_after is not None else {}
    lines = [f"{'metric':32s} {'before':>10s} {'after':>10s}"]
    for key, label in TABLE:
        vb, va = b.get(key), a.get(key)
        if vb is None and va is None:
            continue
        fb = "-" if vb is None else f"{vb:10.3f}"
        fa = "-" if va is None else f"{va:10.3f}"
        lines.append(f"{label:32s} {fb:>10s} {fa:>10s}")
    s = result.solver
    lines.append(
        f"solver: {s['status']}, {s['iterations']} iterations over {int(s.get('windows', 1))} "
        f"window(s), {s['solve_s']:.2f} s ({s['frames_per_s']:.1f} frames/s)"
        + (
            "; redone without the smoothness target, which left a constraint violated"
            if s.get("smooth_relative_dropped")
            else ""
        )
    )
    left = {k: v for k, v in result.violation_after.items() if v > VIOLATION_SHOWN}
    if left:
        lines.append(
            "constraints left violated (largest, m or rad): "
            + ", ".join(f"{k} {v:.4g}" for k, v in sorted(left.items(), key=lambda kv: -kv[1]))
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from act_phys._atomic import atomic_path
    from retarget.optimize import SolverOptions
    from retarget.refine import RefineOptions, refine

    out: Path = args.output
    if _same(out, args.path):
        raise InputError(f"the output {out} is the input; act-phys never overwrites it")
    if args.json is not None and (_same(args.json, args.path) or _same(args.json, out)):
        raise InputError("the report must be a file of its own (not the input or the output)")
    if args.plot is not None:
        if any(_same(args.plot, x) for x in (args.path, out, args.json) if x is not None):
            raise InputError("the plot must be a file of its own (not the input or an output)")
        if args.plot.suffix.lower() not in (".png", ".pdf", ".svg"):
            raise InputError(f"--plot must end in .png, .pdf or .svg, got {args.plot}")
    if out.suffix.lower() not in (".bvh", ".npz"):
        raise InputError(f"-o must end in .bvh or .npz, got {out}")
    if args.window < 0 or (args.window and args.window < 8):
        raise InputError(f"--window must be 0 (one piece) or >= 8 frames, got {args.window}")
    kw = motion_inputs(args.path, clip=args.clip, model_path=args.model, fps=args.fps)
    kw.pop("asset")
    if kw["motion"] is None and out.suffix.lower() == ".bvh":
        raise InputError("a qpos input is written as a qpos .npz; use -o OUT.npz")
    tracks = skin = None
    if args.tracks is not None:
        from act_phys.io.npz import read_tracks_npz

        tracks, skin = read_tracks_npz(args.tracks)
        if skin is None:
            raise InputError(f"{args.tracks} has no skin prior; refine needs it to use the tracks")
    solver = (
        SolverOptions()
        if args.iterations is None
        else SolverOptions(max_iterations=args.iterations)
    )
    make = RefineOptions.least_squares if args.least_squares else RefineOptions
    opt = make(
        floor=_floor(args.floor),
        contacts=not args.no_contacts,
        # Every phase held: neither the tracks' nor the input's slides are kept.
        **({"slide_from_tracks": False, "slide_lying_rel": None} if args.hold_slides else {}),
        self_collision=not args.no_self_collision,
        window=args.window or None,
        overlap=args.overlap,
        workers=args.workers,
        solver=solver,
        progress=not args.quiet,
    )
    contacts = None
    if args.contact_bodies:
        from retarget.constraints import ContactSchedule

        contacts = ContactSchedule.detect(
            kw["model"],
            kw["qpos"],
            kw["fps"],
            bodies=list(args.contact_bodies),
            floor=0.0 if opt.floor == "auto" else float(opt.floor),  # type: ignore[arg-type]
            options=opt.contact,
        )
    result = refine(
        kw["model"],
        kw["qpos"],
        kw["fps"],
        tracks=tracks,
        skin=skin,
        contacts=contacts,
        joint_map=kw["joint_map"],
        options=opt,
    )
    if kw["motion"] is not None:
        from act_phys.io import save

        m = kw["joint_map"].to_motion(result.qpos, kw["fps"], name=kw["motion"].name)
        save(m, out)
    else:
        with atomic_path(out) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, qpos=result.qpos, fps=np.float64(kw["fps"]))
    print(_table(result))
    print(f"wrote {out}")
    if args.json is not None:
        doc = result.to_dict()
        doc["source"] = {
            "path": str(args.path),
            "clip": args.clip,
            "tracks": str(args.tracks or ""),
        }
        doc["options"] = opt.to_dict()
        with atomic_path(args.json) as tmp:
            with open(tmp, "w") as f:
                json.dump(doc, f, indent=2, default=_jsonable)
        print(f"wrote {args.json}")
    if args.plot is not None:
        from act_phys.report import plot_comparison

        # The options above keep reports on, so both exist.
        assert result.report_before is not None and result.report_after is not None
        plot_comparison(
            {"input": result.report_before, "refined": result.report_after},
            args.plot,
            title=f"act-phys refine {args.path.name}",
        )
        print(f"wrote {args.plot}")
    return 0


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)
