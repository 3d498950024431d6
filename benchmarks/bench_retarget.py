"""Retargeting onto robots: act-phys against a per-frame IK baseline and GMR.

Run: ``python benchmarks/bench_retarget.py [--repeat 3] [--no-sim]``.

Cases
    CMU 01_01 without its first (T-pose) frame, every 4th frame (30 fps, 688 frames) onto
    the Unitree G1 — the clip and robot of GMR's numbers in ``../shared/BASELINES.md`` —
    and the fox and horse ``Walk`` clips (Mesh2Motion, in place; 4 cycles) onto the
    Go1. Maps come from ``propose_mapping`` (``--auto-map``): no hand conversion of the
    source files, no hand-written map.
Methods
    ``per-frame IK``: the baseline with the same map and scale — damped least squares per
    frame on the scaled keypoint targets, the robot's joint limits exact (what GMR does,
    with our map). ``IK + contacts``: the same IK on act-phys's contact-processed targets
    (foot locks from the source's contacts, feet stood on the floor and flat while both
    their points are down, swing clearance). ``act-phys``: those targets solved by the trajectory
    optimiser (contacts, floor, joint limits, velocity limits, self-collision,
    smoothness) — ``to_robot``'s default.
Measures
    keypoint error: mean distance of the mapped robot points to the *source's* scaled
    keypoints (before any contact processing), mm. Foot skating (mm/frame of in-contact
    slide), floor penetration, self-collision frames (penetration > 1 mm) and depth and
    joint-limit violations: ``act_phys.check`` with the map's feet as contact bodies.
    Lowest robot point: per frame, the lowest collision geometry above the floor (median
    and max, mm) and the frames with no foot within 2 cm of the floor, as in
    BASELINES.md. Jerk: mean |third difference| of the joint angles × fps³ (rad/s³).
    frames/s: frames over the wall time of ``to_robot`` (best of ``--repeat``; the map
    proposal, ~0.1 s, excluded). Simulation: ``retarget.simulate`` (PD + inverse dynamics,
    the root unactuated, no residual force) on the robot with a floor: fell or not (and
    when) and the mean joint and body-position tracking errors.

Measured (AMD EPYC, 2 cores shared with other jobs, load ≈ 2; ``--repeat 3``; the
optimiser's modules as they stood in the tree at the time):

| CMU 01_01 → G1 (688 frames) | per-frame IK | IK + contacts | act-phys | GMR |
|---|---|---|---|---|
| keypoint error, mm | 13.0 | 15.2 | 17.3 | - |
| skating, mm/frame | 4.42 | 3.52 | 3.09 | - |
| penetration max, mm | 18.3 | 26.1 | 2.9 | 0 |
| joint-limit frames | 0 | 0 | 0 | 0 |
| self-collision frames (> 1 mm) | 200 (88 mm) | 196 (88 mm) | 0 (0.1 mm) | 267 (94 mm) |
| no foot within 2 cm (the clip jumps) | 99 | 95 | 104 | 683 |
| lowest point median / max, mm | -4 / 164 | -2 / 164 | 0 / 152 | 64 / 277 |
| jerk, rad/s³ | 609 | 678 | 247 | 759 |
| frames/s | 550 | 574 | 95 | 20.6 |
| simulation (PD + ID, no residual) | fell 0.9 s | fell 0.9 s | fell 2.0 s | - |

fox Walk ×4 → Go1 (120 frames): skating 12.2 / 2.44 / 1.74 mm/frame, jerk 513 / 484 /
416, penetration 6.8 / 7.0 / 0.0 mm, 0 limit and self-collision frames, act-phys 248
frames/s; all three fall in simulation (1.1–1.4 s). horse Walk ×4 → Go1: skating
10.2 / 2.4 / 2.6, jerk 426 / 625 / 371, penetration 5.4 / 5.3 / 0.0, 270 frames/s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

import act_phys
from act_phys.motion import Motion
from retarget.automap import propose_mapping
from retarget.kinematics import MujocoKinematics
from retarget.scale import collision_geoms, geom_lowest_z
from retarget.to_robot import RetargetOptions, prepare, to_robot

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "examples" / "data"
ROBOTS = ROOT / "examples" / "robots"

METHODS = {
    "per-frame IK": RetargetOptions(
        solver="ik", foot_lock=False, flat_foot_weight=0.0, swing_clearance_rel=0.0
    ),
    "IK + contacts": RetargetOptions(solver="ik"),
    "act-phys": RetargetOptions(),
}

GMR = {
    "keypoint error mm": "-",
    "skating mm/frame": "-",
    "penetration max mm": "0",
    "joint-limit frames": "0",
    "self-collision frames": "267/688",
    "self-collision max mm": "94",
    "no foot within 2 cm": "683/688",
    "lowest point median/max mm": "64 / 277",
    "jerk rad/s^3": "759",
    "frames/s": "20.6",
    "sim": "-",
}


def _cases() -> list[tuple[str, Motion, Path]]:
    cmu = act_phys.load(DATA / "cmu_01_01.bvh").slice(1, None, 4)
    out = [("CMU 01_01 -> G1", cmu, ROBOTS / "unitree_g1" / "g1.xml")]
    for animal in ("fox", "horse"):
        walk = act_phys.load_asset(DATA / f"{animal}-animations.glb").clip("Walk")
        out.append(
            (
                f"{animal} Walk x4 -> Go1",
                Motion.concatenate([walk] * 4),
                ROBOTS / "unitree_go1" / "go1.xml",
            )
        )
    return out


def _lowest(
    model: mujoco.MjModel, qpos: np.ndarray, feet: list[int]
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the lowest collision geometry (m) and the lowest foot geometry (m)."""
    d = mujoco.MjData(model)
    g = collision_geoms(model)
    foot_g = g[np.isin(model.geom_bodyid[g], feet)]
    low, foot = np.empty(len(qpos)), np.empty(len(qpos))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        low[t] = geom_lowest_z(model, d, g).min()
        foot[t] = geom_lowest_z(model, d, foot_g).min()
    return low, foot


def _simulate(path: Path, qpos: np.ndarray, fps: float) -> str:
    from retarget.simulate import SimulateOptions, add_floor, simulate

    spec = mujoco.MjSpec.from_file(str(path))
    add_floor(spec)
    m = spec.compile()
    r = simulate(m, qpos, fps, SimulateOptions(check=False))
    s = r.summary
    state = f"fell at {s['fall_time_s']:.1f} s" if s["fell"] else "stayed up"
    return (
        f"{state}; joints {s['joint_error_rad_mean']:.3f} rad, "
        f"bodies {1000 * s['body_error_m_mean']:.0f} mm"
    )


def _measure(
    name: str, motion: Motion, path: Path, options: RetargetOptions, repeat: int, sim: bool
) -> dict[str, Any]:
    model = mujoco.MjModel.from_xml_path(str(path))
    mapping = propose_mapping(motion.skeleton, model)
    best = np.inf
    rm = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        rm = to_robot(motion, model, mapping, options)
        best = min(best, time.perf_counter() - t0)
    assert rm is not None
    T = rm.num_frames
    # Fidelity to the source: distance to the scaled keypoints before contact processing.
    pr = prepare(motion, model, mapping, options)
    kin = MujocoKinematics(model, pr.points, threads=1)
    P = pr.n_keypoints
    err = np.linalg.norm(kin.positions(rm.qpos)[:, :P] - pr.raw_targets, axis=-1)
    kin.close()
    feet = list(rm.foot_names)
    rep = act_phys.check(model, rm.qpos, rm.fps, contact_bodies=feet)
    s = rep.summary
    jl_frames = round(s["joint_limit_frames_pct"] * T / 100)
    sp_frames = round(s["self_penetration_frames_pct"] * T / 100)
    low, foot = _lowest(model, rm.qpos, [model.body(f).id for f in feet])
    jerk = float(np.abs(np.diff(rm.dof_pos, 3, axis=0)).mean() * rm.fps**3)
    return {
        "keypoint error mm": f"{1000 * err.mean():.1f}",
        "skating mm/frame": f"{s['foot_skating_mm']:.2f}",
        "penetration max mm": f"{s['penetration_max_mm']:.1f}",
        "joint-limit frames": f"{jl_frames}",
        "self-collision frames": f"{sp_frames}/{T}",
        "self-collision max mm": f"{s['self_penetration_max_mm']:.1f}",
        "no foot within 2 cm": f"{int(np.sum(foot > 0.02))}/{T}",
        "lowest point median/max mm": f"{1000 * np.median(low):.0f} / {1000 * low.max():.0f}",
        "jerk rad/s^3": f"{jerk:.0f}",
        "frames/s": f"{T / best:.0f}",
        "sim": _simulate(path, rm.qpos, rm.fps) if sim else "-",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timing runs per method (best kept)")
    ap.add_argument("--no-sim", action="store_true", help="skip the simulations")
    args = ap.parse_args()
    print(f"# bench_retarget — {machine()}")
    print(f"# frames/s: best of {args.repeat} runs of to_robot; machine shared, see uptime")
    for label, motion, path in _cases():
        rows = {
            m: _measure(label, motion, path, o, args.repeat, not args.no_sim)
            for m, o in METHODS.items()
        }
        if label.startswith("CMU"):
            rows["GMR (BASELINES.md)"] = GMR
        cols = list(rows)
        keys = list(next(iter(rows.values())))
        w0 = max(len(k) for k in keys)
        widths = [max(len(c), *(len(rows[c][k]) for k in keys)) for c in cols]
        print(f"\n## {label} ({motion.num_frames} frames at {motion.fps:g} fps)\n")
        print(
            "| "
            + "metric".ljust(w0)
            + " | "
            + " | ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True))
            + " |"
        )
        print("|" + "-" * (w0 + 2) + "|" + "|".join("-" * (w + 2) for w in widths) + "|")
        for k in keys:
            cells = " | ".join(rows[c][k].ljust(w) for c, w in zip(cols, widths, strict=True))
            print(f"| {k.ljust(w0)} | {cells} |")


if __name__ == "__main__":
    main()
