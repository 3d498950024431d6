"""Kinematics and IK throughput: MuJoCo vs CasADi (SX map, compiled), and DLS vs mink IK.

Run: ``python benchmarks/bench_kinematics.py [--fresh] [--no-o3] [--frames 200]``.

Models: the bundled fox built by ``mjcf.build`` (49 skeleton joints: free root, ball
joints, slides from its Walk clip) and the Unitree G1 (free root + 29 hinges). Points:
every body origin, site and capsule end of each model.

Columns are µs per frame for positions + full Jacobians (``jacobians``) and for
positions alone, for a whole trajectory at once and for one frame per call (the IK's
pattern); setup is the symbolic build, or the gcc build of the cached library (``--fresh``
rebuilds it in a temporary cache). The break-even is how many frames a compiled library
must evaluate before its compile time is repaid against the SX virtual machine.
IK: the per-frame recovery of a known smooth trajectory from its own points (the
fox's Walk clip, a G1 sine sweep inside its limits), rest pose at the true root as the
first guess, warm starts after; same problem, same tolerance, for both backends.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

ROOT = Path(__file__).resolve().parents[1]
CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE


def all_points(m):
    from retarget.kinematics import PointSet

    sites = list(range(m.nsite))
    caps = [g for g in range(m.ngeom) if m.geom_type[g] == CAPSULE]
    return (
        PointSet.from_bodies(m, list(range(1, m.nbody)))
        + PointSet.from_sites(m, sites)
        + PointSet.from_geoms_capsule_ends(m, caps)
    )


def fox():
    import mjcf
    from act_phys.io import load_asset

    asset = load_asset(ROOT / "examples" / "data" / "fox-animations.glb")
    walk = asset.clip("Walk")
    built = mjcf.build(asset.skeleton, asset=asset, motions=[walk])
    q = built.joint_map.to_qpos(walk)
    return built.model, q


def g1(T):
    from retarget.ik import JointLimitProjector
    from retarget.kinematics import MujocoKinematics, PointSet

    path = ROOT / "examples" / "robots" / "unitree_g1" / "g1.xml"
    m = mujoco.MjSpec.from_file(str(path)).compile()
    rng = np.random.default_rng(0)
    k = MujocoKinematics(m, PointSet.from_bodies(m, [1]))
    base = m.qpos0.copy()
    base[2] = 0.8
    sweep = np.outer(np.sin(np.linspace(0, 6, T)), rng.normal(size=m.nv) * 0.4)
    return m, JointLimitProjector(m).project(k.integrate(np.tile(base, (T, 1)), sweep))


def tile(q, T):
    return np.concatenate([q] * (T // len(q) + 1))[:T]


def best(f, repeats=3):
    t = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        t = min(t, time.perf_counter() - t0)
    return t


def per_frame(kin, q, T1=50):
    """(jac µs/frame batched, pos µs/frame batched, jac µs one frame per call)."""
    kin.jacobians(q[:2])
    jac = best(lambda: kin.jacobians(q)) / len(q) * 1e6
    pos = best(lambda: kin.positions(q)) / len(q) * 1e6

    def singles():
        for t in range(T1):
            kin.jacobians(q[t])

    one = best(singles) / T1 * 1e6
    return jac, pos, one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--fresh", action="store_true", help="compile into a temporary cache")
    ap.add_argument("--no-o3", action="store_true", help="skip the (slow) -O3 builds")
    ap.add_argument("--no-mink", action="store_true")
    args = ap.parse_args()
    if args.fresh:
        os.environ["ACT_PHYS_CACHE"] = tempfile.mkdtemp(prefix="act_phys_bench_")

    from retarget.casadi_kinematics import CasadiKinematics
    from retarget.ik import solve_ik
    from retarget.kinematics import MujocoKinematics

    T = args.frames
    print(f"machine: {machine()}")
    print(f"frames per batch: {T}; µs per frame (best of 3)\n")
    rows, ik_rows = [], []
    for name, (m, q) in (("fox (mjcf.build)", fox()), ("unitree G1", g1(T))):
        pts = all_points(m)
        qT = tile(q, T)
        desc = f"{name}: nq={m.nq} nv={m.nv} bodies={m.nbody} points={len(pts)}"
        print(desc)
        variants = [
            ("mujoco 1 thread", MujocoKinematics, {"threads": 1}),
            ("mujoco 2 threads", MujocoKinematics, {"threads": 2}),
            ("casadi SX map(2)", CasadiKinematics, {"compile": False}),
        ]
        for fl in [("-O1",)] + ([] if args.no_o3 else [("-O3",)]):
            opts = {"compile": True, "cflags": fl}
            variants.append((f"casadi gcc {fl[0]}", CasadiKinematics, opts))
        sx_jac = None
        for label, cls, kwargs in variants:
            t0 = time.perf_counter()
            kin = cls(m, pts, **kwargs)
            setup = time.perf_counter() - t0
            jac, pos, one = per_frame(kin, qT)
            note = ""
            if isinstance(kin, CasadiKinematics):
                s = kin.setup_seconds
                if "compile" in s:
                    note = f"gcc {s['compile']:.1f} s"
                elif kin.compiled:
                    note = "cached library"
                else:
                    note = f"{kin.n_ops} SX ops"
                if not kin.compiled:
                    sx_jac = jac
                elif sx_jac is not None and "compile" in s and sx_jac > jac:
                    note += f", break-even {s['compile'] / ((sx_jac - jac) * 1e-6):,.0f} frames"
            rows.append((name, label, setup, jac, pos, one, note))
        # IK on the same problem with both backends: all points, and body origins only
        # (the size of a keypoint retargeting problem).
        from retarget.kinematics import PointSet

        init = m.qpos0.copy()
        init[:7] = qT[0, :7]
        origins = PointSet.from_bodies(m, list(range(1, m.nbody)))
        for label, ik_pts in (("all points", pts), ("body origins", origins)):
            targets = MujocoKinematics(m, ik_pts).positions(qT)
            for backend in ("dls", "mink"):
                if backend == "mink" and args.no_mink:
                    continue
                n = T if backend == "dls" else min(T, 60)
                try:
                    r = solve_ik(m, targets[:n], ik_pts, qpos_init=init, backend=backend, iters=100)
                except Exception as e:  # mink missing
                    print(f"  {backend}: skipped ({e})")
                    continue
                ik_rows.append(
                    (
                        f"{name}, {len(ik_pts)} {label}",
                        backend,
                        n,
                        r.frames_per_second,
                        float(np.nanmax(r.error)),
                        float(np.median(r.error)),
                        float(r.iterations.mean()),
                        float(r.converged.mean()),
                    )
                )

    print()
    print(
        f"{'model':<18} {'kinematics':<18} {'setup s':>8} {'jac µs/f':>9} {'pos µs/f':>9}"
        f" {'jac 1-frame µs':>15}  note"
    )
    for name, label, setup, jac, pos, one, note in rows:
        print(f"{name:<18} {label:<18} {setup:>8.2f} {jac:>9.1f} {pos:>9.1f} {one:>15.1f}  {note}")
    print()
    print(
        f"{'IK problem':<36} {'backend':<8} {'frames':>6} {'frames/s':>9} {'max err m':>10}"
        f" {'median m':>9} {'iters':>6} {'converged':>9}"
    )
    for name, backend, n, fps, emax, emed, its, conv in ik_rows:
        print(
            f"{name:<36} {backend:<8} {n:>6} {fps:>9.1f} {emax:>10.1e} {emed:>9.1e}"
            f" {its:>6.1f} {conv:>9.0%}"
        )


if __name__ == "__main__":
    main()
