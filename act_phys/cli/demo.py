"""``act-phys demo``: every capability, end to end, on the bundled example data.

It writes into one folder (``act_phys_demo/`` by default) what a user would produce
with the individual commands, and prints what it did. Each step calls the same library
functions the commands use.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DEMO_CLIPS", "register", "run_demo"]

#: (asset or motion file in examples/data, clip, frame slice) the demo works on.
DEMO_CLIPS = (
    ("fox-animations.glb", "Walk", slice(None)),
    ("cmu_01_01.bvh", None, slice(1, 721, 4)),  # 6 s at 30 fps, first T-pose frame dropped
)


#: (source file, clip, frame slice, robot MJCF under examples/robots, map under
#: examples/maps) the demo retargets and simulates.
DEMO_ROBOTS = (
    ("cmu_01_01.bvh", None, slice(1, 721, 4), "unitree_g1/g1.xml", "cmu_to_g1.toml"),
    ("fox-animations.glb", "Walk", slice(None), "unitree_go1/go1.xml", "fox_to_go1.toml"),
)


def examples_dir(name: str = "data") -> Path:
    """A bundled ``examples/<name>`` folder (a source checkout or an editable install)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "examples" / name
        if cand.is_dir():
            return cand
    from act_phys.errors import InputError

    raise InputError(f"examples/{name} not found: run the demo from a source checkout")


def data_dir() -> Path:
    """The bundled examples/data folder."""
    return examples_dir("data")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run every capability on the bundled data",
        description="Inspect, synthesise tracks, build MuJoCo bodies, render, and check the "
        "bundled fox walk and CMU capture; results go to the output folder.",
    )
    p.add_argument("-o", "--output", type=Path, default=Path("act_phys_demo"))
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--no-render", action="store_true", help="skip the pictures")
    p.set_defaults(func=run)


class _Steps:
    """Prints a banner per step and records how long each took."""

    def __init__(self) -> None:
        self.log: list[dict[str, Any]] = []

    @contextmanager
    def __call__(self, title: str) -> Iterator[None]:
        print(f"\n== {title}")
        t0 = time.perf_counter()
        yield
        dt = time.perf_counter() - t0
        print(f"   ({dt:.1f} s)")
        self.log.append({"step": title, "seconds": round(dt, 2)})


def _demo_clip(
    out: Path,
    path: Path,
    clip: str | None,
    frames: slice,
    step: _Steps,
    render: bool,
    size: tuple[int, int],
) -> dict[str, Any]:
    import act_phys
    import mjcf
    from act_phys.checks import check
    from act_phys.cli.inspect import inspect_file
    from act_phys.synthetic_tracks import save_synthetic, synthesize_tracks

    key = f"{path.stem.replace('-animations', '')}_{(clip or 'clip').lower()}"
    res: dict[str, Any] = {"key": key}

    with step(f"{key}: inspect {path.name}"):
        info = inspect_file(path, clip)
        print(
            f"   {info['format']}, {info['joints']} joints, {info['frames']} frames at "
            f"{info['fps']:g} fps, rest height {info['height_m']:.2f} m, units {info['unit']}"
        )
    res["inspect"] = {k: info[k] for k in ("format", "joints", "frames", "fps", "height_m")}

    asset = act_phys.load_asset(path) if path.suffix == ".glb" else None
    motion = asset.clip(clip) if asset is not None else act_phys.load(path)
    motion = motion[frames]
    if motion.fps > 30.5:
        motion = motion.resample(30.0)

    if asset is not None:
        with step(f"{key}: synthetic 3D tracks (ACT protocol)"):
            syn = synthesize_tracks(asset, motion, n=256, noise_mm=5.0, distractors=16, seed=0)
            p = save_synthetic(out / f"{key}_tracks.npz", syn, meta={"clip": motion.name})
            print(
                f"   {syn.tracks.num_tracks} tracks (16 distractors), 5 mm noise, mean "
                f"visibility {syn.tracks.mean_visibility():.2f} -> {p.name}"
            )

    with step(f"{key}: MuJoCo body (mjcf.build)"):
        built = mjcf.build_for_motion(motion, asset)
        folder = mjcf.write_model_folder(built, out / f"{key}_model")
        mdl = built.model
        print(
            f"   {mdl.nbody - 1} bodies, {mdl.ngeom} geoms, nq={mdl.nq}, "
            f"{built.info.get('total_mass_kg', float('nan')):.1f} kg -> {folder.name}/"
        )
    qpos = built.joint_map.to_qpos(motion)

    if render:
        with step(f"{key}: render a contact sheet"):
            from act_phys.render import contact_sheet, render_frames, sheet_indices, write_png

            idx = sheet_indices(len(qpos), 6)
            imgs = render_frames(
                mdl, qpos, width=size[0], height=size[1], frames=idx, fps=motion.fps
            )
            sheet = contact_sheet(imgs, 3, labels=[f"frame {i}" for i in idx])
            p = write_png(sheet, out / f"{key}_sheet.png")
            print(f"   6 frames, contact bodies in orange -> {p.name}")

    with step(f"{key}: physical plausibility checks"):
        report = check(mdl, qpos, motion.fps, floor="auto")
        report.to_json(out / f"{key}_report.json")
        print("   " + report.table().replace("\n", "\n   "))
    res["check"] = {k: report.summary.get(k) for k in _HEADLINE}
    return res


def _demo_robot(
    out: Path,
    entry: tuple[str, str | None, slice, str, str],
    step: _Steps,
    render: bool,
    size: tuple[int, int],
) -> dict[str, Any]:
    import act_phys
    from act_phys.checks import check
    from retarget import RetargetOptions, SimulateOptions, load_mapping, simulate, to_robot
    from retarget.robots import load_robot

    file_name, clip, frames, robot_file, map_file = entry
    robot_path = examples_dir("robots") / robot_file
    robot = load_robot(robot_path)  # with a floor: robot MJCFs come without ground
    motion = act_phys.load(data_dir() / file_name, clip=clip)[frames]
    if motion.fps > 30.5:
        motion = motion.resample(30.0)
    key = f"{Path(file_name).stem.replace('-animations', '')}_to_{robot_path.stem}"
    res: dict[str, Any] = {"key": key}

    with step(f"{key}: retarget onto {robot_path.name} with examples/maps/{map_file}"):
        mapping = load_mapping(examples_dir("maps") / map_file)
        rm = to_robot(motion, robot, mapping, RetargetOptions(progress=True))
        rm.save_npz(out / f"{key}.npz")
        rm.save_csv(out / f"{key}.csv")
        report = check(robot, rm.qpos, rm.fps, contact_bodies=list(rm.foot_names) or None)
        report.to_json(out / f"{key}_report.json")
        s = report.summary
        fps = rm.num_frames / rm.info["seconds"]["total"]
        print(
            f"   {rm.num_frames} frames at {fps:.0f} frames/s; keypoint error "
            f"{np.nanmean(rm.keypoint_error) * 1e3:.1f} mm; skating "
            f"{s['foot_skating_mm']:.1f} mm; penetration {s['penetration_max_mm']:.1f} mm; "
            f"self-collision {s['self_penetration_frames_pct']:.1f} % of frames; joint limits "
            f"{s['joint_limit_max_deg']:.2f} deg; jerk {s['jerk']:.0f} rad/s^3 "
            f"-> {key}.npz, {key}.csv"
        )
    res["retarget"] = {k: s.get(k) for k in _HEADLINE}
    res["retarget"]["frames_per_s"] = fps

    with step(f"{key}: simulate the robot tracking it (PD + inverse dynamics)"):
        roll = simulate(robot, rm.qpos, rm.fps, SimulateOptions(check=False, progress=True))
        roll.save(out / f"{key}_rollout.npz")
        rs = roll.summary
        fell = f"fell at frame {roll.fall_frame}" if roll.fell else "stayed up"
        print(f"   {fell} ({roll.fall_reason or 'no fall'}) -> {key}_rollout.npz")
    res["simulate"] = {
        "fell": bool(roll.fell),
        "fall_frame": roll.fall_frame,
        **{k: rs.get(k) for k in ("joint_error_rad_mean", "body_error_m_mean") if k in rs},
    }

    if render:
        with step(f"{key}: render the robot"):
            from act_phys.render import contact_sheet, render_frames, sheet_indices, write_png

            idx = sheet_indices(rm.num_frames, 6)
            imgs = render_frames(
                robot,
                rm.qpos,
                width=size[0],
                height=size[1],
                frames=idx,
                fps=rm.fps,
                highlight_bodies=list(rm.foot_names),
            )
            p = write_png(
                contact_sheet(imgs, 3, labels=[f"frame {i}" for i in idx]),
                out / f"{key}_sheet.png",
            )
            print(f"   -> {p.name}")
    return res


#: Metrics the refine step compares before and after.
_REFINE_METRICS = (
    "penetration_max_mm",
    "foot_skating_mm",
    "floating_mm",
    "self_penetration_max_mm",
    "joint_limit_max_deg",
    "jitter_mm",
    "jerk",
)


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _demo_refine(out: Path, step: _Steps) -> dict[str, Any]:
    """Corrupt the CMU capture with known artifacts, then repair it with refine."""
    import act_phys
    import mjcf
    from act_phys.corrupt import inject
    from act_phys.report import plot_comparison
    from retarget.refine import RefineOptions, refine

    motion = act_phys.load(data_dir() / "cmu_01_01.bvh")[1:721:4].resample(30.0)
    built = mjcf.build_for_motion(motion)
    jm = built.joint_map
    key = "cmu_01_01_refine"
    with step(f"{key}: inject 4 cm of ground penetration (frames 40-100) and 2 cm jitter"):
        q = jm.to_qpos(motion)
        pen = inject(built.model, q, motion.fps, "penetrate", magnitude=0.04, frames=(40, 100))
        jit = inject(built.model, pen.qpos, motion.fps, "jitter", magnitude=0.02, frames=(120, 170))
        act_phys.save(jm.to_motion(jit.qpos, motion.fps, name="corrupted"), out / f"{key}_in.bvh")
        print(f"   -> {key}_in.bvh")
    with step(f"{key}: refine (trajectory optimisation with contact constraints)"):
        res = refine(
            built.model,
            jit.qpos,
            motion.fps,
            joint_map=jm,
            options=RefineOptions(progress=True),
        )
        act_phys.save(jm.to_motion(res.qpos, motion.fps, name="refined"), out / f"{key}_out.bvh")
        res.report_after.to_json(out / f"{key}_report.json")
        plot_comparison(
            {"corrupted": res.report_before, "refined": res.report_after},
            out / f"{key}_plot.png",
            title="refine: the checks' per-frame series before and after",
        )
        before, after = res.report_before.summary, res.report_after.summary
        print(f"   {'metric':<26} {'corrupted':>10} {'refined':>10}")
        for k in _REFINE_METRICS:
            b, a = before.get(k), after.get(k)
            print(f"   {k:<26} {_num(b):>10} {_num(a):>10}")
        secs = res.solver.get("seconds", {})
        print(
            f"   solver {res.solver.get('status')}; "
            f"-> {key}_out.bvh, {key}_report.json, {key}_plot.png"
        )
    return {
        "before": {k: before.get(k) for k in _REFINE_METRICS},
        "after": {k: after.get(k) for k in _REFINE_METRICS},
        "solver_status": res.solver.get("status"),
        "solver_seconds": secs,
    }


#: Summary metrics the demo keeps per clip.
_HEADLINE = (
    "foot_skating_mm",
    "penetration_max_mm",
    "floating_mm",
    "self_penetration_max_mm",
    "joint_limit_max_deg",
    "residual_force_ratio_mean",
    "jerk",
)


def run_demo(
    out: Path, *, width: int = 480, height: int = 360, render: bool = True
) -> dict[str, Any]:
    """Run the demo into folder ``out``; returns a summary dict (also ``summary.json``)."""
    from act_phys._atomic import atomic_path

    data = data_dir()
    out.mkdir(parents=True, exist_ok=True)
    step = _Steps()
    summary: dict[str, Any] = {"output": str(out), "clips": {}}
    for file_name, clip, frames in DEMO_CLIPS:
        res = _demo_clip(out, data / file_name, clip, frames, step, render, (width, height))
        summary["clips"][res.pop("key")] = res
    summary["refine"] = _demo_refine(out, step)
    summary["robots"] = {}
    for entry in DEMO_ROBOTS:
        res = _demo_robot(out, entry, step, render, (width, height))
        summary["robots"][res.pop("key")] = res
    summary["steps"] = step.log
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=float))
    print(f"\nwrote {out}/ (summary.json lists every result)")
    return summary


def run(args: argparse.Namespace) -> int:
    run_demo(args.output, width=args.width, height=args.height, render=not args.no_render)
    return 0
