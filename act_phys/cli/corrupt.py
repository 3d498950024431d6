"""``act-phys corrupt PATH``: inject one known artifact into a motion, with labels.

Inputs
    ``PATH`` is a motion (BVH, glTF/GLB clip, AnyTop features, act-phys NPZ motion) or a
    plain ``.npz`` holding a ``qpos`` array (T, nq) (and optionally ``fps``) on the model
    given by ``--model`` (a folder from ``act-phys build`` or any MJCF file, e.g. a
    robot). Without ``--model`` a model is built with the mjcf defaults, as ``act-phys
    check`` builds it (for a glTF asset from its mesh, with joint limits inferred from all
    its clips; otherwise limits from the motion itself, so the clean motion is inside).

Output
    ``-o OUT`` the corrupted motion: ``.bvh`` or ``.npz`` (an act-phys motion) for a
    motion input, ``.npz`` with ``qpos`` and ``fps`` for a qpos input; ``--labels
    OUT.json`` the ground truth (:class:`act_phys.corrupt.Labels`). Both are written
    atomically and neither may be the input file.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from act_phys.cli._inputs import motion_inputs
from act_phys.errors import InputError

__all__ = ["parse_frames", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    from act_phys.corrupt import ARTIFACTS

    p = sub.add_parser(
        "corrupt",
        help="inject a known artifact (skate, penetrate, float, limit, selfpen, jitter)",
        description="Corrupt a motion with one artifact of known size over known frames "
        "and write the frame-level labels, to test checks and pipelines.",
    )
    p.add_argument("path", type=Path, help="motion file, or an .npz with a qpos array")
    p.add_argument("--clip", help="glTF animation name (default: the first)")
    p.add_argument(
        "--model",
        type=Path,
        help="model folder from 'act-phys build' or an MJCF file (default: build one)",
    )
    p.add_argument("--artifact", required=True, choices=ARTIFACTS)
    p.add_argument(
        "--magnitude",
        required=True,
        type=float,
        help="size in SI units: m (skate drag, penetrate/float height, selfpen depth, "
        "root jitter) or rad (limit excess, joint jitter)",
    )
    p.add_argument("--frames", type=parse_frames, metavar="A:B", help="frame range [A, B)")
    p.add_argument("--body", help="body (or skeleton joint) to act on")
    p.add_argument("--joint", help="joint for limit / jitter")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ramp", type=int, default=3, help="ramp in/out, frames (default 3)")
    p.add_argument("--floor", default=None, help="floor height in m, or 'auto' (default: z = 0)")
    p.add_argument("--fps", type=float, help="frame rate of a qpos .npz without 'fps'")
    p.add_argument("-o", "--output", required=True, type=Path, help="OUT.bvh or OUT.npz")
    p.add_argument("--labels", required=True, type=Path, metavar="OUT.json")
    p.set_defaults(func=run)


def parse_frames(text: str) -> tuple[int, int]:
    """``"A:B"`` → (A, B); either side may be negative (from the end)."""
    parts = str(text).split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        return int(parts[0]), int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames must be A:B (integers), got {text!r}") from None


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve()
    except OSError:
        return False


def _floor(text: str | None, model: Any, qpos: np.ndarray, fps: float) -> float:
    """The floor height: 0, a number, or the check's robust estimate ('auto')."""
    if text is None:
        return 0.0
    if text != "auto":
        try:
            return float(text)
        except ValueError:
            raise InputError(f"--floor must be a height in m or 'auto', got {text!r}") from None
    from act_phys.checks import CheckContext, CheckOptions
    from act_phys.checks.contact import lowest_geometry, physical_bodies, resolve_contact_bodies
    from act_phys.checks.ground import estimate_floor

    ctx = CheckContext(model, qpos, fps)
    bodies, _ = resolve_contact_bodies(model, None)
    if bodies.size == 0:
        bodies = physical_bodies(model)
    if bodies.size == 0:
        return 0.0
    h_c = CheckOptions().absolute("contact_height", ctx.scale)
    return estimate_floor(lowest_geometry(ctx, bodies).height, h_c)


def run(args: argparse.Namespace) -> int:
    from act_phys._atomic import atomic_path
    from act_phys.corrupt import inject

    out: Path = args.output
    for what, p in (("output", out), ("labels", args.labels)):
        if _same(p, args.path):
            raise InputError(f"the {what} file {p} is the input; act-phys never overwrites it")
    if _same(out, args.labels):
        raise InputError("the output and the labels must be different files")
    if args.labels.suffix.lower() != ".json":
        raise InputError(f"labels must be a .json file, got {args.labels}")
    kw = motion_inputs(args.path, clip=args.clip, model_path=args.model, fps=args.fps)
    kw.pop("asset")
    motion = kw["motion"]
    suffix = out.suffix.lower()
    if motion is None and suffix != ".npz":
        raise InputError(f"a qpos input is written as .npz (qpos, fps), got {out}")
    if motion is not None and suffix not in (".bvh", ".npz"):
        raise InputError(f"the corrupted motion is written as .bvh or .npz, got {out}")
    floor = _floor(args.floor, kw["model"], kw["qpos"], kw["fps"])
    result = inject(
        kw["model"],
        kw["qpos"],
        kw["fps"],
        args.artifact,
        magnitude=args.magnitude,
        frames=args.frames,
        body=args.body,
        joint=args.joint,
        seed=args.seed,
        joint_map=kw["joint_map"],
        ramp=args.ramp,
        floor=floor,
    )
    labels = result.labels
    if motion is None:
        with atomic_path(out) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, qpos=result.qpos, fps=np.float64(kw["fps"]))
    else:
        from act_phys.io import save

        corrupted = kw["joint_map"].to_motion(result.qpos, motion.fps, name=motion.name)
        with atomic_path(out) as tmp:
            save(corrupted, tmp)
    labels.to_json(args.labels)
    n = int(labels.mask.sum())
    print(
        f"{labels.artifact}: {args.magnitude:g} {labels.unit} over frames "
        f"{labels.frames[0]}:{labels.frames[1]}; {n} labelled frames, max "
        f"{labels.series_name} {float(labels.series.max()):.6g}; bodies "
        f"{', '.join(labels.bodies) or '-'}; joints {', '.join(labels.joints[:6]) or '-'}"
        f"{' ...' if len(labels.joints) > 6 else ''}"
    )
    print(f"wrote {out} and {args.labels}")
    return 0
