"""Speed of the check families, next to the floor measured in the same run.

Usage::

    python benchmarks/bench_checks.py [--frames 3000] [--repeat 3]

The clip: every animation of the bundled fox (49 joints, 50 bodies), built with the
mjcf defaults, concatenated and tiled to ``--frames`` frames. The floor is a bare Python
loop over the same frames of ``mj_kinematics`` + ``mj_collision`` on the same model (for
the geometric families) and of ``mj_inverse`` with qpos/qvel/qacc set (for dynamics).
Each family's frames/s includes the shared per-frame pass (kinematics + collision +
copying the body frames and penetrating contacts out) it needs — run on a copy of the
model whose world-welded geoms (the floor plane) do not collide, since ground contact is
measured analytically, while the floor loop runs on the model as built. "geometric
(1-4)" is the pass plus the four geometric families, as ``act_phys.check`` runs them.
One core: BLAS/OpenMP threads are pinned to 1. Each item is timed once per round, the
floor beside it, and the best of ``--repeat`` rounds is kept.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from _machine import machine  # noqa: E402

import act_phys  # noqa: E402
from act_phys.checks import contact, ground, joint_limits, self_penetration  # noqa: E402
from act_phys.checks.base import CheckContext, CheckOptions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def fox_clip(frames: int) -> tuple[mujoco.MjModel, np.ndarray, float]:
    import mjcf

    asset = act_phys.load_asset(ROOT / "examples" / "data" / "fox-animations.glb")
    built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    q = np.concatenate([built.joint_map.to_qpos(m) for m in asset.clips.values()])
    reps = int(np.ceil(frames / len(q)))
    return built.model, np.tile(q, (reps, 1))[:frames], float(asset.clip("Walk").fps)


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def floor_geometric(model: mujoco.MjModel, qpos: np.ndarray) -> None:
    d = mujoco.MjData(model)
    for t in range(qpos.shape[0]):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, d)
        mujoco.mj_collision(model, d)


def floor_dynamics(model: mujoco.MjModel, qpos, qvel, qacc) -> None:
    d = mujoco.MjData(model)
    for t in range(qpos.shape[0]):
        d.qpos[:] = qpos[t]
        d.qvel[:] = qvel[t]
        d.qacc[:] = qacc[t]
        mujoco.mj_inverse(model, d)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    model, qpos, fps = fox_clip(args.frames)
    T = qpos.shape[0]
    opt = CheckOptions()
    print(f"machine: {machine()}; BLAS/OpenMP pinned to 1 thread")
    print(
        f"python {platform.python_version()}, mujoco {mujoco.__version__}, numpy {np.__version__}"
    )
    print(
        f"clip: fox, all clips tiled to {T} frames; model nbody={model.nbody} "
        f"ngeom={model.ngeom} njnt={model.njnt} nq={model.nq}"
    )
    bodies, _ = contact.resolve_contact_bodies(model)

    ctx0 = CheckContext(model, qpos, fps)
    qvel, qacc = ctx0.qvel, ctx0.qacc

    def fresh() -> CheckContext:
        return CheckContext(model, qpos, fps)

    fam = {
        "1 contact": (True, lambda c: contact.run(c, bodies=bodies, options=opt)),
        "2 ground": (True, lambda c: ground.run(c, options=opt)),
        "3 self-penetration": (True, lambda c: self_penetration.run(c, options=opt)),
        "4 joint limits": (False, lambda c: joint_limits.run(c, options=opt)),
    }

    def geometric() -> None:
        c = fresh()
        for _, f in fam.values():
            f(c)

    try:
        from act_phys.checks import dynamics
    except ImportError:
        dynamics = None

    def dyn() -> None:
        c = fresh()
        low = contact.lowest_geometry(c, bodies)
        on = low.height - c.floor_height <= opt.absolute("contact_height", c.scale)
        dynamics.run(
            c, contact_bodies=[int(b) for b in bodies], in_contact=on, contact_points=low.point
        )

    # The machine is shared: every round times the floor and each item back to back,
    # and the best of the rounds is kept for each.
    items = {
        "floor": lambda: floor_geometric(model, qpos),
        "floor_dyn": lambda: floor_dynamics(model, qpos, qvel, qacc),
        "pass": lambda: fresh()._kinematics,
        "geometric": geometric,
        "all": lambda: act_phys.check(model, qpos, fps),
    }
    if dynamics is not None:
        items["dynamics"] = dyn
    t = dict.fromkeys(items, np.inf)
    t_fam = dict.fromkeys(fam, np.inf)
    for _ in range(args.repeat):
        for k, f in items.items():
            t[k] = min(t[k], best(f, 1))
        for k, (_, f) in fam.items():
            c = fresh()
            c._kinematics  # noqa: B018 - the pass is timed on its own
            t0 = time.perf_counter()
            f(c)
            t_fam[k] = min(t_fam[k], time.perf_counter() - t0)
    t_floor, t_floor_dyn, t_pass = t["floor"], t["floor_dyn"], t["pass"]
    rows: list[tuple[str, float, float | None]] = []
    for k, (needs_pass, _) in fam.items():
        total = t_fam[k] + (t_pass if needs_pass else 0.0)
        rows.append((k + (" (incl. pass)" if needs_pass else ""), total, t_floor))
    rows.append(("geometric 1-4 (one pass)", t["geometric"], t_floor))
    if "dynamics" in t:
        rows.append(("5 dynamics (incl. pass, qvel/qacc)", t["dynamics"], t_floor_dyn))
    rows.append(("act_phys.check, all families", t["all"], t_floor + t_floor_dyn))

    print()
    print(f"{'what':<38} {'frames/s':>10} {'floor fr/s':>11} {'x floor':>8}")
    print(f"{'floor: kinematics + collision loop':<38} {T / t_floor:>10.0f}")
    print(f"{'floor: mj_inverse loop':<38} {T / t_floor_dyn:>10.0f}")
    print(
        f"{'shared pass (kin + coll + copies)':<38} {T / t_pass:>10.0f} {T / t_floor:>11.0f} "
        f"{t_pass / t_floor:>8.2f}"
    )
    for name, t, fl in rows:
        ratio = f"{t / fl:>8.2f}" if fl else ""
        flr = f"{T / fl:>11.0f}" if fl else ""
        print(f"{name:<38} {T / t:>10.0f} {flr} {ratio}")
    print()
    print("family alone (vectorised part after the pass):")
    for k, t in t_fam.items():
        print(f"  {k:<36} {T / t:>10.0f} frames/s  ({1e6 * t / T:.2f} us/frame)")


if __name__ == "__main__":
    main()
