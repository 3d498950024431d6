"""Speed and outcome of retarget.simulate on robots and skeletons.

Run: ``python benchmarks/bench_simulate.py``. For each case: model size, reference
frames and rate, simulation steps per frame, simulated frames per second (the rollout
loop alone, without the checks), real-time factor, and what happened: fall frame (or
"-"), mean joint error, mean body-position error, peak effort / budget, residual use.
Then a stability table: G1 and Go1 standing still for 2 s at the models' 2 ms step
with the stable PD (implicitfast) or explicit PD (Euler), with and without the
stabilising armature: fell, root-height peak-to-peak after the first 0.3 s (a standing
robot should not bounce) and max body-position error.
Single process, one core. Takes about a minute.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

import mjcf
from act_phys.io import load, load_asset
from retarget.simulate import SimulateOptions, add_floor, lower_to_floor, simulate

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT / "examples" / "robots"
DATA = ROOT / "examples" / "data"


def robot(path: Path) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(path))
    add_floor(spec)
    return spec.compile()


def g1_arm_swing(seconds: float = 10.0, fps: float = 30.0):
    """G1 standing at qpos0 while swinging both arms ±0.6 rad at 0.5 Hz."""
    m = robot(ROBOTS / "unitree_g1" / "g1.xml")
    T = int(seconds * fps)
    q = np.repeat(lower_to_floor(m, m.qpos0), T, axis=0)
    t = np.arange(T) / fps
    for side, sign in (("left", 1.0), ("right", -1.0)):
        j = m.joint(f"{side}_shoulder_pitch_joint").id
        q[:, m.jnt_qposadr[j]] = sign * 0.6 * np.sin(2 * np.pi * 0.5 * t)
    return m, q, fps


def go1_stand(seconds: float = 10.0, fps: float = 30.0):
    m = robot(ROBOTS / "unitree_go1" / "go1.xml")
    q = m.qpos0.copy()
    q[7:19] = [0.0, 0.9, -1.8] * 4
    return m, np.repeat(lower_to_floor(m, q), int(seconds * fps), axis=0), fps


def skeleton_clip(path: Path, clip: str | None, frames: slice):
    if path.suffix == ".glb":
        asset = load_asset(path)
        motion = asset.clip(clip)
        built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    else:
        motion = load(path)
        built = mjcf.build(motion.skeleton, None, (motion,), mjcf.BuildOptions(limits="none"))
    q = built.joint_map.to_qpos(motion)[frames]
    return built.model, q, motion.fps, motion.skeleton.num_joints


def main() -> None:
    cases = []
    m, q, fps = g1_arm_swing()
    cases.append(("G1 stand + arm swing", m, q, fps, m.njnt, {}))
    m, q, fps = go1_stand()
    cases.append(("Go1 stand", m, q, fps, m.njnt, {}))
    m, q, fps, J = skeleton_clip(DATA / "cmu_01_01.bvh", None, slice(1, 601))
    cases.append(("CMU 01_01 (frames 1-600)", m, q, fps, J, {}))
    cases.append(("CMU 01_01, residual 0.1", m, q, fps, J, {"residual_force": 0.1}))
    for name, clip in (("fox", "Idle"), ("fox", "Walk"), ("horse", "Walk")):
        m, q, fps, J = skeleton_clip(DATA / f"{name}-animations.glb", clip, slice(None))
        reps = max(1, round(300 / len(q)))  # loop short clips to ~300 frames
        q = np.concatenate([q] * reps)
        cases.append((f"{name} {clip} x{reps}", m, q, fps, J, {}))

    print(f"machine: {machine()}")
    print(f"mujoco {mujoco.__version__}")
    head = (
        f"{'case':<28} {'joints':>6} {'nv':>4} {'frames':>6} {'fps':>5} {'steps/f':>7} "
        f"{'sim f/s':>8} {'x real':>6} {'setup s':>7} {'fell@':>6} {'jerr rad':>8} "
        f"{'berr mm':>8} {'peak τ/B':>8} {'resid':>6}"
    )
    print(head)
    print("-" * len(head))
    for name, m, q, fps, J, kw in cases:
        t0 = time.perf_counter()
        r = simulate(m, q, fps, SimulateOptions(check=False, **kw))
        total = time.perf_counter() - t0
        s = r.summary
        fell = "-" if not r.fell else str(r.fall_frame)
        print(
            f"{name:<28} {J:>6} {m.nv:>4} {len(q):>6} {fps:>5g} {r.substeps:>7} "
            f"{s['frames_per_s']:>8.0f} {s['frames_per_s'] / fps:>6.1f} "
            f"{total - r.wall_time:>7.2f} {fell:>6} {s['joint_error_rad_mean']:>8.4f} "
            f"{1000 * s['body_error_m_mean']:>8.1f} {s['effort_peak_ratio_max']:>8.2f} "
            f"{s['residual_force_ratio_mean']:>6.3f}"
        )

    print()
    print("stability, standing still 2 s at 2 ms steps")
    head = (
        f"{'robot':<6} {'integrator':<13} {'armature':<9} {'fell':>5} {'z ptp mm':>9} "
        f"{'berr mm':>8}"
    )
    print(head)
    print("-" * len(head))
    g1 = robot(ROBOTS / "unitree_g1" / "g1.xml")
    go1, q_go1, _ = go1_stand(2.0)
    for name, m, q in (
        ("G1", g1, np.repeat(lower_to_floor(g1, g1.qpos0), 60, axis=0)),
        ("Go1", go1, q_go1),
    ):
        for integrator in ("implicitfast", "euler"):
            for ratio in (100.0, None):
                opts = SimulateOptions(check=False, integrator=integrator, armature_ratio=ratio)
                r = simulate(m, q, 30.0, opts)
                ptp = 1000 * float(np.ptp(r.qpos[9:, 2]))
                print(
                    f"{name:<6} {integrator:<13} {'100' if ratio else 'none':<9} "
                    f"{r.fell!s:>5} {ptp:>9.1f} {1000 * r.body_error.max():>8.1f}"
                )


if __name__ == "__main__":
    main()
