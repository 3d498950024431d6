"""``act-phys build PATH -o DIR``: turn a skeleton (and its skinned mesh) into a MuJoCo model.

For a glTF/GLB asset the body is fitted to the asset's mesh and every clip (or only
``--clip``) is a reference motion for joint limits, contact detection and slide
joints; for a BVH (or NPZ motion) the file's motion is the reference. ``DIR`` receives
``model.xml`` (+ ``assets/`` meshes with ``--geometry hull``), ``joint_map.json`` and
``build_info.json``, all at once or not at all.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["register", "run", "summary_rows"]


def _csv(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "build",
        help="build a MuJoCo model (MJCF folder) from a skeleton or skinned asset",
        description="Build a MuJoCo articulated body from a BVH, glTF/GLB or NPZ file and "
        "write DIR/model.xml, DIR/joint_map.json and DIR/build_info.json.",
    )
    p.add_argument("path", type=Path, help="BVH, glTF/GLB or act-phys NPZ motion")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR")
    p.add_argument("--clip", help="glTF: use only this clip as reference (default: all)")
    p.add_argument("--scale", type=float, help="source units to metres (default: guessed)")
    p.add_argument("--joint-type", choices=("ball", "hinge3"), default="ball")
    p.add_argument("--geometry", choices=("capsule", "hull"), default="capsule")
    p.add_argument("--limits", default="auto", metavar="auto|none|FILE.toml", help="joint ranges")
    p.add_argument("--total-mass", type=float, metavar="KG", help="rescale to this mass")
    p.add_argument("--density", type=float, default=1000.0, metavar="KG_M3")
    p.add_argument(
        "--contact-bodies", type=_csv, metavar="A,B", help="contact bodies (default: detected)"
    )
    p.add_argument("--actuators", action="store_true", help="add position actuators")
    p.add_argument(
        "--translations",
        choices=("auto", "none"),
        default="auto",
        help="slide joints where the reference motions translate joints",
    )
    p.add_argument("--no-floor", action="store_true", help="leave out the floor plane")
    p.add_argument("--json", action="store_true", help="print the build report as JSON")
    p.set_defaults(func=run)


def _inputs(args: argparse.Namespace) -> tuple[Any, Any, list[Any]]:
    """(skeleton, asset or None, reference motions)."""
    from act_phys.errors import InputError
    from act_phys.io import detect_format, load, load_asset

    fmt = detect_format(args.path)
    if fmt == "gltf":
        asset = load_asset(args.path, scale=args.scale)
        refs = [asset.clip(args.clip)] if args.clip is not None else list(asset.clips.values())
        return asset.skeleton, asset, refs
    if args.clip is not None:
        raise InputError(f"--clip names a glTF animation; {args.path} is a {fmt} file")
    motion = load(args.path, scale=args.scale)
    return motion.skeleton, None, [motion]


def summary_rows(info: dict[str, Any], out: Path, meshes: int) -> list[tuple[str, str]]:
    """The table ``act-phys build`` prints."""
    cb = [c["body"] for c in info["contact_bodies"]]
    ex = info["excluded_pairs"]
    shown = ", ".join(cb[:8]) + (f", ... (+{len(cb) - 8})" if len(cb) > 8 else "")
    rows = [
        ("model", f"{out / 'model.xml'}" + (f" (+ {meshes} mesh assets)" if meshes else "")),
        ("joint map", str(out / "joint_map.json")),
        (
            "bodies",
            f"{info['num_bodies']} ({info['joint_type']} joints"
            + (f", slides on {', '.join(info['slide_joints'])}" if info["slide_joints"] else "")
            + f"), nq={info['nq']}, nv={info['nv']}",
        ),
        ("geoms", f"{info['num_geoms']} {info['geometry']}s, radii from {info['radii_source']}"),
        (
            "mass",
            f"{info['total_mass_kg']:.4g} kg (density {info['density_kg_m3']:.4g} kg/m³, "
            f"{len(info['massless_bodies'])} bodies without geometry)",
        ),
        ("contact bodies", f"{len(cb)}: {shown}" if cb else "none"),
        (
            "excluded pairs",
            f"{ex['rest_overlap']} overlapping at rest (+ {ex['parent_child']} parent-child, "
            "MuJoCo's default)",
        ),
        ("limits", f"{info['limits']['limited_joints']} joints ({info['limits']['source']})"),
        ("actuators", str(info["actuators"])),
        ("scale", f"{info['scale_m']:.3f} m"),
    ]
    return rows


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    import mjcf
    from mjcf.options import BuildOptions

    options = BuildOptions(
        joint_type=args.joint_type,
        geometry=args.geometry,
        limits=args.limits,
        density=args.density,
        total_mass=args.total_mass,
        contact_bodies=args.contact_bodies,
        actuators=args.actuators,
        translations=args.translations,
        floor=not args.no_floor,
    )
    with tqdm(total=3, desc="build", unit="step", leave=False) as bar:
        bar.set_postfix_str(f"reading {args.path.name}")
        skeleton, asset, refs = _inputs(args)
        bar.update()
        bar.set_postfix_str(f"building {skeleton.num_joints} bodies")
        built = mjcf.build(skeleton, asset, refs, options)
        bar.update()
        bar.set_postfix_str(f"writing {args.output}")
        out = mjcf.write_model_folder(built, args.output)
        bar.update()
    if args.json:
        print(json.dumps(built.info, indent=2, default=str))
        return 0
    rows = summary_rows(built.info, out, len(built.meshes))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    return 0
