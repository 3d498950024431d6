"""Geometry fidelity: do the clean ground-truth clips score near zero on their bodies?

Run by hand: ``python benchmarks/bench_geometry_fidelity.py [--assets fox,cmu]
[--clips Walk,Idle] [--json OUT.json]``. Every bundled asset is built with all its clips
as reference motions (``mjcf.build(sk, asset, clips)``), the CMU BVH with itself
(``mjcf.build(m.skeleton, None, (m,))``); then every clip is checked on its model.

Per asset (rest pose, :func:`mjcf.fidelity.coverage`): the share of mesh vertices inside
some geom (and within 1 % of scale of one), the share of the mesh's inside the geoms
cover, the share of the geoms' union volume outside the mesh and outside every hull
piece (the convex hull of each joint's dominated vertices); the excluded pairs.

Per clip: ``mesh`` — how far the skinned mesh's lowest vertex goes below z = 0 over the
clip (``asset.skin(clip)[..., 2].min()``, mm; the animation's own penetration); ground
penetration max / mean (mm) at z = 0 and with ``floor="auto"``; self-penetration max
(mm) and share of frames over the 1 mm tolerance. ``ok`` says whether the clip meets the
targets: self-penetration 0 and z = 0 penetration max <= mesh + 10 mm (the BVH has no
mesh, so its target is 10 mm, which its own capture misses: its left toe goes 19 mm
below z = 0 in one landing and the length-rule toe capsule adds its 23 mm radius).

Measured (AMD EPYC, 2 cores, MuJoCo 4.0.1), before (the bone-centred capsules, commit
4a1858a) → after, worst over every clip of each asset; "over mesh" is the z = 0
penetration max minus the skinned mesh's own; "vertices in" and "outside mesh" are the
rest-pose coverage measures:

=======  ====================  ======================  ===========  ============
asset    worst over mesh       self-pen. max (frames)  vertices in  outside mesh
=======  ====================  ======================  ===========  ============
fox      136.0 → 5.2 mm        296 mm (100 %) → 0      83 → 73 %    39 → 31 %
horse    91.1 → 6.6 mm         298 mm (100 %) → 0      87 → 76 %    46 → 27 %
bird     45.2 → 2.5 mm         229 mm (100 %) → 0      85 → 77 %    65 → 56 %
spider   247.2 → 3.7 mm        289 mm (79 %) → 0       83 → 67 %    66 → 36 %
snake    57.5 → 4.7 mm         56 mm (100 %) → 0       84 → 64 %    38 → 26 %
CMU      41.3 → 41.3 mm        10.6 mm (1 %) → 0       (no mesh)
=======  ====================  ======================  ===========  ============

Vertices within 1 % of scale of a geom: 90-98 % before, 83-90 % after; share of the
mesh's inside covered: 90-100 % before, 85-94 % after. The skin floor costs coverage:
a round capsule thinned or moved to stay above a flat sole or an oval belly lying on
the floor leaves skin beside it uncovered.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

import act_phys
import mjcf
from mjcf.fidelity import coverage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
ASSETS = ("fox", "horse", "bird", "spider", "snake", "cmu")
#: Allowed excess of the model's penetration over the mesh's own, mm.
TOLERANCE_MM = 10.0


def _load(name: str):
    if name == "cmu":
        m = act_phys.load(DATA / "cmu_01_01.bvh")
        return m.skeleton, None, {m.name or "01_01": m}
    a = act_phys.load_asset(DATA / f"{name}-animations.glb")
    return a.skeleton, a, dict(a.clips)


def _row(built, asset, clip) -> dict:
    q = built.joint_map.to_qpos(clip)
    z0 = act_phys.check(built.model, q, clip.fps)
    auto = act_phys.check(built.model, q, clip.fps, floor="auto")
    mesh = float("nan")
    if asset is not None:
        mesh = max(0.0, -float(asset.skin(clip)[..., 2].min())) * 1000.0
    worst = z0.families["self_penetration"].details["worst_pairs"]
    gworst = z0.families["ground"].details.get("worst_bodies", [])
    return {
        "frames": clip.num_frames,
        "mesh_below_mm": mesh,
        "pen_max_mm": z0["penetration_max_mm"],
        "pen_mean_mm": z0["penetration_mean_mm"],
        "auto_floor_mm": auto.floor["height_m"] * 1000.0,
        "auto_pen_max_mm": auto["penetration_max_mm"],
        "auto_pen_mean_mm": auto["penetration_mean_mm"],
        "self_max_mm": z0["self_penetration_max_mm"],
        "self_frames_pct": z0["self_penetration_frames_pct"],
        "worst_pair": "-".join(worst[0]["bodies"]) if worst else "",
        "worst_body": gworst[0]["body"] if gworst else "",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--assets", default=",".join(ASSETS))
    ap.add_argument("--clips", default="", help="comma-separated clip names (default all)")
    ap.add_argument("--json", default="", help="write the rows as JSON here")
    args = ap.parse_args()
    want = {c for c in args.clips.split(",") if c}
    print(f"machine: {machine()}; MuJoCo {mujoco.__version__}")
    print(
        "mm; pen = ground penetration at z = 0, auto = with floor='auto' (floor height in "
        "brackets); self = self-penetration max and % of frames > 1 mm; mesh = skinned "
        "mesh's own lowest point below z = 0\n"
    )
    out: dict = {}
    for name in args.assets.split(","):
        sk, asset, clips = _load(name)
        t0 = time.perf_counter()
        built = mjcf.build(sk, asset, tuple(clips.values()))
        t_build = time.perf_counter() - t0
        ex = built.info["excluded_pairs"]
        head = (
            f"== {name}: {sk.num_joints} joints, build {t_build:.1f} s, excluded pairs: "
            f"{ex['parent_child']} parent-child, {ex['rest_overlap']} rest"
        )
        if "reference_overlap" in ex:
            head += f", {ex['reference_overlap']} reference-motion"
        cov = None
        if asset is not None:
            cov = coverage(built.model, asset, lift=built.info["rest_lift_m"])
        print(head)
        if cov is not None:
            print(
                f"   rest-pose coverage: vertices inside {100 * cov.vertex_fraction:.1f} % "
                f"(within {1000 * cov.near_m:.0f} mm: {100 * cov.vertex_fraction_near:.1f} %), "
                f"mesh volume covered {100 * cov.mesh_volume_fraction:.1f} %; geom volume "
                f"outside the mesh {100 * cov.outside_mesh_fraction:.1f} %, outside the hull "
                f"pieces {100 * cov.outside_hull_fraction:.1f} %"
            )
        sf = built.info.get("skin_floor")
        if sf and sf["applied"]:
            print(
                f"   skin floor: {sf['changed_parts']} of {len(built.info['geoms'])} geoms changed"
            )
        print(
            f"{'clip':<14} {'T':>4} {'mesh':>6} {'pen max':>8} {'mean':>6} "
            f"{'auto max':>9} {'mean':>6} {'(floor)':>8} {'self max':>9} {'%fr':>5} {'ok':>3}  "
            "worst body / pair"
        )
        rows = {}
        for cname, clip in clips.items():
            if want and cname not in want:
                continue
            r = _row(built, asset, clip)
            own = 0.0 if np.isnan(r["mesh_below_mm"]) else r["mesh_below_mm"]
            ok = r["self_max_mm"] == 0.0 and r["pen_max_mm"] <= own + TOLERANCE_MM
            r["ok"] = bool(ok)
            rows[cname] = r
            mesh = "-" if np.isnan(r["mesh_below_mm"]) else f"{r['mesh_below_mm']:.1f}"
            print(
                f"{cname[:14]:<14} {r['frames']:>4} {mesh:>6} {r['pen_max_mm']:>8.1f} "
                f"{r['pen_mean_mm']:>6.1f} {r['auto_pen_max_mm']:>9.1f} "
                f"{r['auto_pen_mean_mm']:>6.1f} {r['auto_floor_mm']:>8.1f} "
                f"{r['self_max_mm']:>9.1f} {r['self_frames_pct']:>5.0f} {'y' if ok else 'n':>3}  "
                f"{r['worst_body']} / {r['worst_pair']}"
            )
        out[name] = {
            "build_s": t_build,
            "excluded_pairs": {k: v for k, v in ex.items() if k != "pairs"},
            "coverage": None if cov is None else cov.to_dict(),
            "clips": rows,
        }
        print()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
